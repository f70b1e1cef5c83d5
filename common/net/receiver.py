"""The receiver's policy: newest packet by sequence number wins, the last good value is held.

One policy, two drivers: ``Receiver`` applies it to the packets a real-time process
receives, and the offline simulator's compiled loop (``common.sim.lockstep``) to the
packets its channel plan delivers, both through the same kernels (``sift``, then
``take``). Every offered packet is counted exactly once: accepted, or rejected by one
reason of REJECTS (a codec reason such as ``bad_checksum``, or ``wrong_kind``,
``foreign_run``, ``bad_seq``, ``from_future``, ``duplicate``, ``stale``).

A sender's sequence number is its tick index, so seq * dt must equal the send time it
carries (``bad_seq`` otherwise), and nothing may be sent more than ``max_ahead``
seconds after the receiver's own clock (``from_future``): a hostile or broken packet
with a huge sequence number is refused instead of locking every later, genuine packet
out as stale. A packet sent more than ``max_age`` seconds ago is ``stale`` at once and
is not a delay sample (no link of this testbed delays by that much; a replayed old
packet must not pass for a measurement).
"""

from __future__ import annotations

import math
from collections import Counter

import numpy as np

from common.jit import kernel
from common.layout import Layout
from common.net.codec import CodecError, StateMsg, check_header, checked_fields, decode

MAX_AHEAD_S = 1.0  # default max_ahead [s]
MAX_AGE_S = 10.0  # default max_age [s]

# Every reason a packet is rejected for: the codec's (``common.net.codec``), then the policy's.
REJECTS = ("truncated", "oversized", "bad_magic", "bad_version", "bad_checksum", "bad_kind", "non_finite",
           "wrong_kind", "foreign_run", "bad_seq", "from_future", "stale", "duplicate")  # fmt: skip
REJECT = {r: i for i, r in enumerate(REJECTS)}
NON_FINITE, WRONG_KIND, FOREIGN_RUN, BAD_SEQ, FROM_FUTURE, STALE, DUPLICATE = (
    REJECT[r] for r in ("non_finite", "wrong_kind", "foreign_run", "bad_seq", "from_future", "stale", "duplicate")
)
NEWER = -1  # ``sift``'s verdict for a packet newer than the newest: it is taken once its payload is checked

# A receiver's state: its counters, whether it holds a packet, that packet's sequence number
# and arrival [s], and its rejections by reason (REJECTS).
RX = Layout(("received", 1), ("accepted", 1), ("has_latest", 1), ("latest", 1), ("arrival", 1),
            ("rejected", len(REJECTS)))  # fmt: skip
RECEIVED, ACCEPTED, HAS_LATEST, LATEST, ARRIVAL, REJECTED = RX.at(
    "received", "accepted", "has_latest", "latest", "arrival", "rejected")  # fmt: skip


@kernel(inline=True)
def sift(rx: np.ndarray, kind: int, tag: int, seq: float, sent: float, now: float, own_kind: int, own_tag: int,
         dt: float, max_ahead: float, max_age: float) -> tuple[int, bool]:  # fmt: skip
    """The policy for one packet whose header passed the codec, arriving at ``now`` [s]: its
    ``kind``, run ``tag``, sequence number and send time [s] against the receiver's own kind,
    tag and its sender's period ``dt`` [s] (0: no sequence check). Counts a rejection in
    ``rx``; returns (the reason's index, or NEWER; whether the packet is a delay sample:
    one of this run's, sent not long ago, superseded or newer)."""
    reason = NEWER
    if kind != own_kind:
        reason = WRONG_KIND
    elif tag != own_tag:
        reason = FOREIGN_RUN
    elif not math.isfinite(sent):
        reason = NON_FINITE
    elif dt > 0.0 and abs(seq * dt - sent) > 0.5 * dt:
        reason = BAD_SEQ
    elif sent > now + max_ahead:
        reason = FROM_FUTURE
    elif rx[HAS_LATEST] != 0.0:
        if sent < now - max_age:
            reason = STALE
        elif seq <= rx[LATEST]:  # superseded: its payload is never looked at
            rx[REJECTED + (DUPLICATE if seq == rx[LATEST] else STALE)] += 1
            return DUPLICATE if seq == rx[LATEST] else STALE, True
    if reason != NEWER:
        rx[REJECTED + reason] += 1
        return reason, False
    return NEWER, True


@kernel(inline=True)
def take(rx: np.ndarray, seq: float, now: float) -> None:
    """The packet ``sift`` found NEWER, its payload checked, becomes the newest (arrived at ``now`` [s])."""
    rx[HAS_LATEST], rx[LATEST], rx[ARRIVAL] = 1.0, seq, now
    rx[ACCEPTED] += 1


def rx_stats(rx: np.ndarray) -> dict[str, object]:
    """A receiver state's counters as plain JSON-able values."""
    rejected = {r: int(rx[REJECTED + i]) for i, r in enumerate(REJECTS) if rx[REJECTED + i]}
    return {"received": int(rx[RECEIVED]), "accepted": int(rx[ACCEPTED]), "rejected": dict(sorted(rejected.items()))}


# ``Receiver`` runs the policy's own source as Python (numba keeps it as ``py_func``): for one
# packet at a time that is cheaper than crossing into compiled code, and it needs nothing compiled
# before a process's first packet arrives. The compiled loop inlines the very same functions.
_sift, _take = getattr(sift, "py_func", sift), getattr(take, "py_func", take)


class Receiver:
    """Keeps the newest valid packet of one kind from one run (``sift``, ``take``)."""

    def __init__(
        self,
        kind: int,
        run_tag: int,
        dt: float | None = None,
        max_ahead: float = MAX_AHEAD_S,
        max_age: float = MAX_AGE_S,
    ) -> None:
        self.kind = kind
        self.run_tag = run_tag
        self.dt = dt
        self.max_ahead = max_ahead
        self.max_age = max_age
        self.state = np.zeros(RX.width)
        # The newest accepted packet as the sides' kernels read it, and its arrival [s], set in
        # one assignment so that a reader on another thread never pairs a packet with another's
        # arrival time: (``common.net.codec.fields`` of the packet (19,), arrival).
        self.newest: tuple[np.ndarray, float] | None = None
        self._data: bytes | None = None  # that packet
        self._msg: tuple[bytes, StateMsg] | None = None  # a packet and its ``decode``, made on first use
        # (seq, one-way delay [s]) of every packet that passed the checksum and
        # belongs here, stale ones included: the channel's delay law is seen
        # in these, not in the accepted ones (newest-wins favours short delays).
        self.delay_log: list[tuple[int, float]] = []

    def offer(self, data: bytes, now: float) -> bool:
        """Consider one packet that arrived at ``now`` [s]; True if it became the latest."""
        rx = self.state
        rx[RECEIVED] += 1
        try:
            kind, tag, seq, sent = check_header(data)
        except CodecError as err:
            rx[REJECTED + REJECT[err.reason]] += 1
            return False
        # seq as a float, as the compiled loop holds it: exact below 2**53, and a larger one
        # (only ever a hostile packet's) is refused as bad_seq or from_future first
        verdict, sample = _sift(rx, kind, tag, float(seq), sent, now, self.kind, self.run_tag, self.dt or 0.0,
                               self.max_ahead, self.max_age)  # fmt: skip
        if verdict != NEWER:
            if sample:
                self.delay_log.append((seq, now - sent))
            return False
        try:
            f = checked_fields(data)
        except CodecError as err:
            rx[REJECTED + REJECT[err.reason]] += 1
            return False
        self.delay_log.append((seq, now - sent))
        _take(rx, float(seq), now)
        self._data, self._msg = data, None
        self.newest = (f, now)
        return True

    @property
    def received(self) -> int:
        return int(self.state[RECEIVED])

    @property
    def accepted(self) -> int:
        return int(self.state[ACCEPTED])

    @property
    def rejected(self) -> Counter[str]:
        """Rejections by reason."""
        return Counter(rx_stats(self.state)["rejected"])  # type: ignore[arg-type]

    @property
    def latest(self) -> StateMsg | None:
        """The newest accepted packet, decoded (on first use: the sides read ``newest``)."""
        data, cached = self._data, self._msg
        if data is None:
            return None
        if cached is None or cached[0] is not data:
            cached = self._msg = (data, decode(data))
        return cached[1]

    @property
    def latest_arrival(self) -> float | None:
        """When ``latest`` arrived [s]."""
        newest = self.newest
        return None if newest is None else newest[1]

    @property
    def delays(self) -> list[float]:
        """One-way delays [s] of every valid packet, in arrival order."""
        return [d for _, d in self.delay_log]

    def stats(self) -> dict[str, object]:
        """Counters as plain JSON-able values."""
        return rx_stats(self.state)
