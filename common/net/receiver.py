"""Receiver policy: newest packet by sequence number wins, the last good value is held.

Used unchanged by the offline simulator and the real-time processes. Every
offered packet is counted exactly once: accepted, or rejected by one reason
(a codec reason such as ``bad_checksum``, or ``wrong_kind``,
``foreign_run``, ``bad_seq``, ``from_future``, ``duplicate``, ``stale``).

A sender's sequence number is its tick index, so seq * dt must equal the send
time it carries (``bad_seq`` otherwise), and nothing may be sent more than
``max_ahead`` seconds after the receiver's own clock (``from_future``): a
hostile or broken packet with a huge sequence number is refused instead of
locking every later, genuine packet out as stale. A packet sent more than
``max_age`` seconds ago is ``stale`` at once and is not logged as a delay
sample (no link of this testbed delays by that much; a replayed old packet
must not pass for a measurement).
"""

from __future__ import annotations

import math
from collections import Counter

import numpy as np

from common.net.codec import CodecError, StateMsg, check_header, checked_fields, decode

MAX_AHEAD_S = 1.0  # default max_ahead [s]
MAX_AGE_S = 10.0  # default max_age [s]


class Receiver:
    """Keeps the newest valid packet of one kind from one run."""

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
        # The newest accepted packet as the sides' kernels read it, and its arrival [s], set in
        # one assignment so that a reader on another thread never pairs a packet with another's
        # arrival time: (``common.net.codec.fields`` of the packet (19,), arrival).
        self.newest: tuple[np.ndarray, float] | None = None
        self._data: bytes | None = None  # that packet, and its sequence number
        self._seq = -1
        self._msg: tuple[bytes, StateMsg] | None = None  # a packet and its ``decode``, made on first use
        self.received = 0
        self.accepted = 0
        self.rejected: Counter[str] = Counter()
        # (seq, one-way delay [s]) of every packet that passed the checksum and
        # belongs here, stale ones included: the channel's delay law is seen
        # in these, not in the accepted ones (newest-wins favours short delays).
        self.delay_log: list[tuple[int, float]] = []

    def offer(self, data: bytes, now: float) -> bool:
        """Consider one packet that arrived at ``now`` [s]; True if it became the latest."""
        self.received += 1
        try:
            kind, tag, seq, sent = check_header(data)
            if kind != self.kind:
                self.rejected["wrong_kind"] += 1
                return False
            if tag != self.run_tag:
                self.rejected["foreign_run"] += 1
                return False
            if not math.isfinite(sent):
                self.rejected["non_finite"] += 1
                return False
            if self.dt is not None and abs(seq * self.dt - sent) > 0.5 * self.dt:
                self.rejected["bad_seq"] += 1
                return False
            if sent > now + self.max_ahead:
                self.rejected["from_future"] += 1
                return False
            has = self._data is not None
            if sent < now - self.max_age and has:
                self.rejected["stale"] += 1
                return False
            if has and seq <= self._seq:  # superseded: its payload is never looked at
                self.delay_log.append((seq, now - sent))
                self.rejected["duplicate" if seq == self._seq else "stale"] += 1
                return False
            f = checked_fields(data)
            self.delay_log.append((seq, now - sent))
        except CodecError as err:
            self.rejected[err.reason] += 1
            return False
        self._data, self._seq, self._msg = data, seq, None
        self.newest = (f, now)
        self.accepted += 1
        return True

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
        return {
            "received": self.received,
            "accepted": self.accepted,
            "rejected": dict(sorted(self.rejected.items())),
        }
