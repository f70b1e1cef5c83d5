"""One channel direction on simulated time: the impairment model plus an in-flight queue.

The offline simulator uses it as the channel; the channel process applies the
same ``LinkModel`` decisions against the wall clock instead.
"""

from __future__ import annotations

import heapq
from collections import Counter

import numpy as np

from common.net.link import LinkModel, LinkParams


class SimLink:
    """Packets in flight, released in delivery-time order (ties: send order)."""

    def __init__(self, params: LinkParams, rng: np.random.Generator, trace: np.ndarray | None = None) -> None:
        self.model = LinkModel(params, trace)
        self.rng = rng
        self._heap: list[tuple[float, int, bytes]] = []
        self._n = 0
        self.sent = 0
        self.delivered = 0
        self.duplicated = 0
        self.corrupted = 0
        self.dropped: Counter[str] = Counter()
        self.delays: list[float] = []  # applied delay of every original packet not dropped [s]
        self.send_times: list[float] = []  # when each of those was sent [s]

    def send(self, packet: bytes, now: float) -> None:
        """Hand a packet to the channel at ``now`` [s]."""
        self.sent += 1
        fate = self.model.fate(packet, now, self.rng)
        if fate.dropped is not None:
            self.dropped[fate.dropped] += 1
            return
        for d in fate.deliveries:
            if d.copy:
                self.duplicated += 1
            else:
                self.delays.append(d.delay)
                self.send_times.append(now)
                self.corrupted += d.corrupted
            heapq.heappush(self._heap, (d.due, self._n, d.data))
            self._n += 1

    def deliver(self, now: float) -> list[tuple[float, bytes]]:
        """Pop every packet due by ``now`` [s]: (delivery time, bytes), in order."""
        out = []
        heap = self._heap
        while heap and heap[0][0] <= now:
            at, _, pkt = heapq.heappop(heap)
            out.append((at, pkt))
        self.delivered += len(out)
        return out

    @property
    def in_flight(self) -> int:
        return len(self._heap)
