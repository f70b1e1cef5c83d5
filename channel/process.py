"""The channel process: the network between master and slave, on Zenoh.

It subscribes to ``teleop/<run>/{m2s,s2m}/raw``, draws each packet's fate
with the core's ``LinkModel`` (default |N(0.1 s, 0.01 s)| per packet and per
direction, each direction with its own generator seeded from ``--seed``
exactly as offline), and republishes survivors on ``.../delayed`` at their
delivery time. It does not decode packets: like a real network it forwards
bytes (it only peeks at the sequence number for its statistics). By default
it also hosts the Zenoh router that master and slave connect to, and the
run's time origin (``teleop/<run>/origin``).

Every packet's fate goes to ``OUT/channel.<dir>.trace`` (seq, arrival, applied
delay, drop cause, corrupted) and every release to
``OUT/channel.release_<dir>.trace``, in batches (``common.runtime.tracefile``); the
counters go to ``OUT/channel.status.json`` once a second, so a SIGKILL loses
at most the last batch.
"""

from __future__ import annotations

import argparse
import json
import math
import struct
import sys
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from channel.fates import ARRIVAL_COL, CAUSE_COL, CAUSES, DELAY_COL, DELIVERED, FATE_COLUMNS
from channel.scheduler import ReleaseLoop
from common.build import channel_rngs
from common.config import ConfigError, to_dict, update_link
from common.net.delays import special
from common.net.link import LinkModel, LinkParams
from common.runtime import origin, topics
from common.runtime.clock import RunClock, drop_realtime, freeze_heap, set_realtime
from common.runtime.configfile import checked_trace, delay_traces, load
from common.runtime.live_log import LiveLog
from common.runtime.process import EVENTS_IN_STATUS, add_common_args, publish_status, save_stats, serve
from common.runtime.stats import summary
from common.runtime.tracefile import Checkpoint, IOThread, TraceWriter, read_trace, trace_path
from common.runtime.zsession import open_session, publisher, zenoh_config
from common.sim.metrics import delay_stats

_SEQ = struct.Struct("<Q")
DIRECTIONS = ("m2s", "s2m")
PROBE_ROUNDS = 3  # origin queries (0.3 s each) before a channel whose sides are up fixes a new origin


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m channel", description="The delaying channel between master and slave, on Zenoh."
    )
    p.add_argument("--seed", type=int, default=1, help="seed of the delay draws (default: 1, as teleop sim)")
    p.add_argument(
        "--start-delay",
        type=float,
        default=0.5,
        metavar="S",
        help="origin = S seconds after master and slave are both up (default: 0.5)",
    )
    p.add_argument(
        "--adopt-timeout",
        type=float,
        default=1.0,
        metavar="S",
        help="at start, look this long for a running run's origin to adopt (default: 1)",
    )
    p.add_argument(
        "--spin-us",
        type=float,
        default=0.0,
        metavar="US",
        help="busy-wait this long before each release instead of sleeping (default: 0)",
    )
    p.add_argument("--rt-priority", type=int, default=None, metavar="N", help="SCHED_FIFO priority (needs root)")
    p.add_argument("--cpu", type=int, default=None, metavar="N", help="pin the process to CPU N")
    add_common_args(p, default_mode="router")
    return p  # fmt: skip


class Direction:
    """One direction's impairment state and counters (owned by the loop thread)."""

    def __init__(
        self, name: str, params: LinkParams, trace: np.ndarray | None, rng: np.random.Generator, out: Path,
        io: IOThread, log: LiveLog | None,
    ) -> None:  # fmt: skip
        self.name = name
        self.params = params
        self.model = LinkModel(params, trace)
        self.rng = rng
        self.changes = 0
        self.received = 0
        self.duplicated = 0
        self.corrupted = 0
        self.dropped: Counter[str] = Counter()
        self.log = log
        self.fates = TraceWriter(trace_path(out, "channel", name), FATE_COLUMNS, io=io,
                                 on_batch=self._fates_to_rerun if log else None)  # fmt: skip
        self.releases = TraceWriter(trace_path(out, "channel", f"release_{name}"), ("due_s", "error_s"), io=io,
                                    on_batch=self._releases_to_rerun if log else None)  # fmt: skip

    def _fates_to_rerun(self, block: np.ndarray) -> None:
        """A batch of fates (n, FATE_COLUMNS): each delivered packet's applied delay [s] at its arrival."""
        sent = block[:, CAUSE_COL] == DELIVERED  # a duplicate's copy has no fate record of its own
        if sent.any():
            self.log.rows(self.name, block[sent, ARRIVAL_COL], block[sent, DELAY_COL : DELAY_COL + 1])

    def _releases_to_rerun(self, block: np.ndarray) -> None:
        """A batch of releases (n, 2): each packet's release error [us] at its due time."""
        self.log.rows("release", block[:, 0], block[:, 1:2] * 1e6)

    def set_params(self, params: LinkParams, trace: np.ndarray | None) -> None:
        """Swap the parameters between two packets (one attribute store; the loop
        thread reads them once per packet); ``trace``: the recorded delays of a ``trace``
        law. The model keeps its state (the last delay, the Gilbert-Elliott state, the
        queue), as netem's change does."""
        if trace is not None:
            self.model.trace = trace
        self.model.params = params
        self.params = params
        self.changes += 1


class ChannelProcess:
    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        self.cfg = load(args.config, args.sets)
        special()  # loaded now: a link changed mid-run to a law that needs it must not stall the release loop
        self.run_id = topics.check_run_id(args.run_id)
        rng_m2s, rng_s2m = channel_rngs(args.seed)
        traces = delay_traces(self.cfg)
        self.io = IOThread()
        self.checkpoint = Checkpoint(args.out / "channel.status.json")
        self.log = LiveLog("channel", self.run_id, None if args.no_rerun else args.out / "channel.rrd",
                           None if args.no_rerun else args.rerun_url)  # fmt: skip
        log = self.log if self.log.enabled else None
        self.dirs = {
            d: Direction(d, getattr(self.cfg.channel, d), traces.get(d), rng, args.out, self.io, log)
            for d, rng in (("m2s", rng_m2s), ("s2m", rng_s2m))
        }
        self.stop = threading.Event()
        self.t0: float | None = args.t0
        self.clock = RunClock(args.t0) if args.t0 is not None else None
        self.present: set[str] = set()
        self.events: list[dict[str, Any]] = []
        self.loop: ReleaseLoop | None = None
        self._origin_due = False

    def now(self) -> float:
        """Run time [s]; before the origin exists, NaN (packets then are dropped, counted)."""
        c = self.clock
        return c.now() if c is not None else math.nan

    def note(self, text: str, level: str = "INFO") -> None:
        t = None if self.clock is None else self.clock.now()
        self.events.append({"t": t, "level": level, "text": text})
        print(f"[channel] {text}", file=sys.stderr, flush=True)
        self.log.event(t or 0.0, text, level)

    def on_link_query(self, query: zenoh.Query) -> None:
        """``teleop/<run>/channel/link``: no payload = get both directions' parameters;
        a JSON payload {"m2s": {...}, "s2m": {...}} (TOML-shaped, partial) = change them.

        Changes are validated whole before any is applied; the reply is the
        new parameters, or {"error": "channel.m2s.loss: ..."}.
        """
        try:
            changes = json.loads(query.payload.to_bytes()) if query.payload is not None else {}
            if not isinstance(changes, dict) or not set(changes) <= set(DIRECTIONS):
                raise ConfigError(f"expected a JSON object with keys among {list(DIRECTIONS)}")
            new = {d: update_link(self.dirs[d].params, changes[d], f"channel.{d}") for d in changes}
            traces = {d: checked_trace(p, f"channel.{d}") for d, p in new.items() if p.delay.model == "trace"}
            for d, params in new.items():
                diff = _changed(to_dict(self.dirs[d].params), to_dict(params))
                self.dirs[d].set_params(params, traces.get(d))
                self.note(f"link {d}: " + (", ".join(f"{k} = {v!r}" for k, v in diff.items()) or "unchanged"))
            reply: dict[str, Any] = {d: to_dict(self.dirs[d].params) for d in DIRECTIONS}
        except (ValueError, ConfigError) as err:  # JSON errors are ValueErrors too
            reply = {"error": str(err)}
        query.reply(query.key_expr, json.dumps(reply))

    def on_alive(self, sample: zenoh.Sample) -> None:
        who = str(sample.key_expr).rsplit("/", 1)[-1]
        if who not in ("master", "slave"):
            return
        if sample.kind == zenoh.SampleKind.DELETE:
            self.present.discard(who)
            self.note(f"{who} gone (liveliness)", "WARN")
            return
        self.present.add(who)
        self.note(f"{who} present (liveliness)")
        if self.t0 is None and self.present >= {"master", "slave"}:
            self._origin_due = True  # decided in the loop thread: it may have to ask the sides first

    def _decide_origin(self, session: zenoh.Session) -> None:
        """Both sides are up and there is no origin: adopt theirs if they have one, else fix it.

        A side's liveliness token can reach a restarted router before its origin queryable
        does (seen once the sides reconnected within 250 ms), so ask a few times before
        concluding that nobody has an origin; no packet is delivered before one exists anyway.
        """
        self._origin_due = False
        found = None
        for _ in range(PROBE_ROUNDS):
            found = origin.probe(session, self.run_id, timeout_s=0.3)
            if found is not None or self.stop.is_set():
                break
        if found is not None:
            self.clock = RunClock(found)
            self.t0 = found
            self.note(f"joined a running run: adopted its origin t0 = {found:.6f} (t = {self.clock.now():.3f} s)",
                      "WARN")  # fmt: skip
            return
        t0 = time.time() + self.args.start_delay
        self.clock = RunClock(t0)
        self.t0 = t0
        self.note(f"origin set: t0 = {t0:.6f} (in {self.args.start_delay:.3f} s)")

    def _adopt_origin(self, session: zenoh.Session) -> None:
        """A channel (re)started into a running run takes its origin from the sides still up."""
        try:
            t0, _, _ = origin.fetch(session, self.run_id, self.stop, timeout_s=self.args.adopt_timeout, samples=1)
        except (TimeoutError, origin.StoppedError):
            return
        self.clock = RunClock(t0)
        self.t0 = t0
        self.note(f"joined a running run: adopted its origin t0 = {t0:.6f} (t = {self.clock.now():.3f} s)", "WARN")

    def fate(self, direction: str, arrival: float, data: bytes) -> list[tuple[float, bytes]]:
        """Deliveries of one packet (the core's LinkModel), with their bookkeeping."""
        d = self.dirs[direction]
        d.received += 1
        seq = _SEQ.unpack_from(data, 8)[0] if len(data) >= 16 else -1
        if math.isnan(arrival):
            d.dropped["before_origin"] += 1
            d.fates.append((seq, math.nan, math.nan, CAUSES.index("before_origin"), 0))
            return []
        fate = d.model.fate(data, arrival, d.rng)
        if fate.dropped is not None:
            d.dropped[fate.dropped] += 1
            d.fates.append((seq, arrival, math.nan, CAUSES.index(fate.dropped), 0))
            return []
        out = []
        for dv in fate.deliveries:
            out.append((dv.due, dv.data))
            if dv.copy:
                d.duplicated += 1
                continue
            d.corrupted += dv.corrupted
            d.fates.append((seq, arrival, dv.delay, DELIVERED, int(dv.corrupted)))
        return out

    def run(self) -> int:
        args = self.args
        for d in set_realtime(args.rt_priority, args.cpu):
            self.note(d)
        log = self.log
        log.table("m2s", [("/delay/channel_m2s", 0, 1, ["channel: applied m2s delay"])])
        log.table("s2m", [("/delay/channel_s2m", 0, 1, ["channel: applied s2m delay"])])
        log.table("release", [("/timing/channel_release_error", 0, 1, ["channel release error"])])
        with open_session(zenoh_config(args), self.stop, args.connect_timeout) as session:
            pubs = {d: publisher(session, topics.data(self.run_id, d, "delayed")) for d in DIRECTIONS}
            status = session.declare_publisher(topics.status(self.run_id, "channel"))
            next_status = [0.0]

            def publish(d: str, data: bytes) -> None:
                pubs[d].put(data)

            def released(d: str, due: float, err: float) -> None:
                self.dirs[d].releases.append((due, err))

            def idle(now: float) -> None:
                if self._origin_due:
                    self._decide_origin(session)
                if now >= next_status[0]:
                    next_status[0] = now + 1.0
                    publish_status(status, self.io, self.checkpoint, self._status())

            def should_stop() -> bool:
                # Outlive the sides by up to 1 s so that their last packets are still delivered,
                # but not once both have gone: nobody is left to deliver to.
                t = self.now()
                over = args.duration is not None and t > args.duration
                return self.stop.is_set() or (over and (t > args.duration + 1.0 or not self.present))

            end = args.duration if args.duration is not None else float("inf")
            loop = ReleaseLoop(self.now, self.fate, publish, args.spin_us * 1e-6, released, idle, end)
            self.loop = loop
            subs = [
                session.declare_subscriber(topics.data(self.run_id, d, "raw"),
                                           lambda s, d=d: loop.offer(d, s.payload.to_bytes()))
                for d in DIRECTIONS
            ]  # fmt: skip
            if self.t0 is None:
                self._adopt_origin(session)
            origin_q = origin.serve(session, self.run_id, lambda: self.t0)
            link_q = session.declare_queryable(topics.link(self.run_id), self.on_link_query)
            alive_sub = session.liveliness().declare_subscriber(topics.alive(self.run_id), self.on_alive, history=True)
            token = session.liveliness().declare_token(topics.alive(self.run_id, "channel"))
            self.note(freeze_heap())
            try:
                loop.run(should_stop)
            finally:
                drop_realtime()
                for s in subs:
                    s.undeclare()
                token.undeclare()
                alive_sub.undeclare()
                origin_q.undeclare()
                link_q.undeclare()
        return 0

    def _status(self) -> dict[str, Any]:
        out: dict[str, Any] = {"name": "channel", "t0_unix": self.t0, "events": self.events[-EVENTS_IN_STATUS:]}
        loop = self.loop
        for name, d in self.dirs.items():
            out[name] = {"in": d.received, "dropped": dict(d.dropped), "duplicated": d.duplicated,
                         "corrupted": d.corrupted, "changes": d.changes,
                         "delivered": loop.released[name] if loop else 0}  # fmt: skip
        return out

    def results(self) -> dict[str, Any]:
        """Final stats: counters from memory, distributions from the trace files (flushed first)."""
        loop = self.loop
        dirs: dict[str, Any] = {}
        flight = loop.in_flight_by_direction() if loop else {"m2s": 0, "s2m": 0}
        errors = []
        for name, d in self.dirs.items():
            d.fates.sync()
            d.releases.sync()
            fates, rel = read_trace(d.fates.path), read_trace(d.releases.path)
            delays = np.asarray(fates["delay_s"])[np.asarray(fates["cause"]) == DELIVERED]
            errors.append(np.asarray(rel["error_s"]))
            dirs[name] = {
                "in": d.received,
                "delivered": loop.released[name] if loop else 0,
                "due_after_end": loop.after_end[name] if loop else 0,
                "in_flight_at_end": flight[name],
                "dropped": dict(sorted(d.dropped.items())),
                "duplicated": d.duplicated,
                "corrupted": d.corrupted,
                "changes": d.changes,
                "params": to_dict(d.params),
                "delay_s": delay_stats(delays, d.params.delay),
                "release_error_us": summary(errors[-1] * 1e6),
            }
        return {
            "name": "channel",
            "run_id": self.run_id,
            "seed": self.args.seed,
            "t0_unix": self.t0,
            "release_error_us": summary(np.concatenate(errors) * 1e6),
            "in_flight_at_end": loop.in_flight if loop else 0,
            "publish_errors": loop.publish_errors if loop else 0,
            "cpu_s": time.process_time(),
            "directions": dirs,
            "events": self.events,
            "io_errors": self.io.errors,
        }

    def close(self) -> None:
        for d in self.dirs.values():
            d.fates.close()
            d.releases.close()
        self.checkpoint.close()  # after the closes above: their sync ran any pending write
        self.log.close()

    def save(self) -> None:
        """Stats JSON (the traces are already on disk but for their last batch); every exit path."""
        save_stats(self.args.out / "channel.json", self.results, self.log)


def _changed(old: dict[str, Any], new: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Dotted keys whose value differs between two TOML-shaped dicts, with the new value."""
    out: dict[str, Any] = {}
    for k, v in new.items():
        if isinstance(v, dict):
            out |= _changed(old.get(k, {}), v, f"{prefix}{k}.")
        elif old.get(k) != v:
            out[f"{prefix}{k}"] = v
    return out


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    return serve("channel", lambda: ChannelProcess(args), args.switch_interval_us)
