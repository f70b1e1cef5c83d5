"""The run's time origin: served by the channel, fetched (with a clock offset) by master and slave.

The channel answers queries on ``teleop/<run>/origin`` with
``{"t0": <unix s or null>, "now": <its unix time>}``. It fixes t0 (now +
``start_delay``) as soon as both master and slave hold their liveliness
tokens, unless ``--t0`` fixed it already. A side process polls until t0 is
set, then takes a few more samples and keeps the one with the smallest round
trip: offset = now_channel - (t_send + t_recv) / 2.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable

import zenoh

from common.runtime import topics


class StoppedError(Exception):
    """The process was asked to stop while it waited for the origin."""


def serve(
    session: zenoh.Session, run: str, t0: Callable[[], float | None], now: Callable[[], float] = time.time
) -> zenoh.Queryable:
    """Declare the origin queryable; ``t0()`` gives the origin or None while unset.

    The channel serves it, and so does every side once it has the origin
    (``now`` then maps its clock onto the channel's), so that a restarted
    channel or side finds the running run's origin from whoever is still up.
    """

    def on_query(query: zenoh.Query) -> None:
        query.reply(query.key_expr, json.dumps({"t0": t0(), "now": now()}))

    return session.declare_queryable(topics.origin(run), on_query)


def fetch(session: zenoh.Session, run: str, stop: threading.Event, timeout_s: float = 60.0,
          samples: int = 5) -> tuple[float, float, float]:  # fmt: skip
    """Block until the channel has an origin; return (t0 [unix s], offset [s], rtt [s]).

    Raises TimeoutError when no channel answers with an origin in ``timeout_s``,
    StoppedError when ``stop`` is set first.
    """
    deadline = time.monotonic() + timeout_s
    best: tuple[float, float, float] | None = None
    got = 0
    while not stop.is_set() and time.monotonic() < deadline and got < samples:
        t1 = time.time()
        replies = list(session.get(topics.origin(run), timeout=1.0))
        t3 = time.time()
        for reply in replies:
            if reply.ok is None:
                continue
            try:
                doc = json.loads(reply.ok.payload.to_bytes())
                t0, now = doc["t0"], float(doc["now"])
            except (ValueError, KeyError, TypeError):
                continue  # a malformed reply is ignored, never trusted
            if t0 is None:
                break
            rtt = t3 - t1
            cand = (float(t0), now - 0.5 * (t1 + t3), rtt)
            if best is None or rtt < best[2]:
                best = cand
            got += 1
            break
        if got == 0:
            stop.wait(0.05)
    if best is None and stop.is_set():
        raise StoppedError()
    if best is None:
        raise TimeoutError(f"no channel served an origin on {topics.origin(run)} within {timeout_s:.0f} s")
    return best


def probe(session: zenoh.Session, run: str, timeout_s: float = 0.5) -> float | None:
    """One query round: the origin some running process already has, or None."""
    for reply in session.get(topics.origin(run), timeout=timeout_s):
        if reply.ok is None:
            continue
        try:
            t0 = json.loads(reply.ok.payload.to_bytes())["t0"]
        except (ValueError, KeyError, TypeError):
            continue
        if t0 is not None:
            return float(t0)
    return None
