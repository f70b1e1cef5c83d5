"""The channel's event loop: packets in from callbacks, out at their delivery times.

Subscriber callbacks only stamp the arrival time and ``put`` the packet on a
queue (~1 us): they never block on a decision, a lock held by the sender or
the network. One thread (the process's main thread) owns everything else:
it takes arrivals off the queue, asks ``fate`` for each packet's deliveries
(none, one, or two: a duplicate), keeps the in-flight packets in a heap, and publishes each at its due
time. It blocks on the queue with a timeout equal to the time left until the
earliest due packet (minus ``spin_s``, then busy-waits the rest), so a single
thread both wakes for new packets and releases on time. One thread means no
condition-variable ping-pong and no GIL contention between a release thread
and a logger (a two-thread version of this measured a ~1 ms release-error
p99 on a 2-core host). For every packet the release error, actual
minus scheduled release time, is recorded.
"""

from __future__ import annotations

import heapq
import queue
from collections.abc import Callable


class ReleaseLoop:
    """In-flight packets of both directions, released in due-time order."""

    def __init__(
        self,
        now: Callable[[], float],
        fate: Callable[[str, float, bytes], list[tuple[float, bytes]]],
        publish: Callable[[str, bytes], None],
        spin_s: float = 0.0,
        on_release: Callable[[str, float, float], None] | None = None,
        idle: Callable[[float], None] | None = None,
        end: float = float("inf"),
    ) -> None:
        self._now = now
        self._fate = fate
        self._publish = publish
        self._spin = spin_s
        self._on_release = on_release
        self._idle = idle
        self._end = end  # packets due after the run's end are held back, counted, never sent
        self.after_end: dict[str, int] = {"m2s": 0, "s2m": 0}
        self._in: queue.SimpleQueue = queue.SimpleQueue()
        self._heap: list[tuple[float, int, str, bytes]] = []
        self._n = 0
        self.released: dict[str, int] = {"m2s": 0, "s2m": 0}
        self.publish_errors = 0

    def offer(self, direction: str, data: bytes) -> None:
        """From a subscriber callback: stamp and enqueue, nothing else."""
        self._in.put((self._now(), direction, data))

    @property
    def in_flight(self) -> int:
        return len(self._heap)

    def in_flight_by_direction(self) -> dict[str, int]:
        out = {"m2s": 0, "s2m": 0}
        for _, _, d, _ in self._heap:
            out[d] += 1
        return out

    def run(self, should_stop: Callable[[], bool], max_wait: float = 0.05) -> None:
        """Serve until ``should_stop()``; it is checked at least every ``max_wait`` s."""
        now, heap, inq = self._now, self._heap, self._in
        while not should_stop():
            # 1. release everything due
            while heap and heap[0][0] - now() <= self._spin:
                due = heap[0][0]
                while now() < due:
                    pass
                _, _, d, data = heapq.heappop(heap)
                self._send(d, data, due)
            # 2. slack work (Rerun) only when nothing is due within a millisecond
            if self._idle is not None and (not heap or heap[0][0] - now() > 1e-3):
                self._idle(now())
            # 3. wait for an arrival or the next due time
            wait = max_wait if not heap else min(max_wait, heap[0][0] - now() - self._spin)
            try:
                item = inq.get(timeout=wait) if wait > 0 else inq.get_nowait()
            except queue.Empty:
                continue
            while item is not None:
                arrival, d, data = item
                for due, out in self._fate(d, arrival, data):  # none (dropped), one, or a duplicate too
                    heapq.heappush(heap, (due, self._n, d, out))
                    self._n += 1
                try:
                    item = inq.get_nowait()
                except queue.Empty:
                    item = None

    def _send(self, direction: str, data: bytes, due: float) -> None:
        if due > self._end:
            self.after_end[direction] += 1
            return
        err = self._now() - due  # the release instant is when the packet is handed to Zenoh
        try:
            self._publish(direction, data)
        except Exception:  # a closing session must not end the loop; counted instead
            self.publish_errors += 1
            return
        self.released[direction] += 1
        if self._on_release is not None:
            self._on_release(direction, due, err)
