"""The run's clock, absolute-deadline pacing, and real-time scheduling knobs.

Time model. Every process keeps *run time* t = 0 at the run's origin t0, a
Unix time chosen by the channel once master and slave are up. A process maps
its own CLOCK_MONOTONIC onto the channel's wall clock once, at start-up, from
an NTP-style exchange with the channel's ``origin`` queryable (the reply with
the smallest round trip wins; its half round trip bounds the error), and then
paces on the monotonic clock only, so NTP slews during a run do not move
deadlines. On one host the offset is ~0; across two hosts it removes the
hosts' clock offset to within RTT/2 (well under 1 ms on a LAN), so x_d(t) and
f_h(t) agree on both sides and one-way delays are measured on one clock.
"""

from __future__ import annotations

import os
import threading
import time
from dataclasses import dataclass, field

import numpy as np


class RunClock:
    """t_run [s] = monotonic + base; ``offset`` [s] = reference clock - local wall clock."""

    def __init__(self, t0_unix: float, offset: float = 0.0) -> None:
        self.t0_unix = t0_unix
        self.offset = offset
        self.base = (time.time() - time.monotonic()) + offset - t0_unix

    def now(self) -> float:
        return time.monotonic() + self.base


RECENT = 1000  # ticks of lateness kept in memory (the full history goes to the trace file)


class Recent:
    """The last ``n`` values appended, in a ring buffer: bounded memory, and a summary reads
    them as one array (``np.asarray`` of a 1,000-long deque took 88 us, measured)."""

    def __init__(self, n: int = RECENT) -> None:
        self._a = np.empty(n)
        self._i = 0
        self._full = False

    def append(self, v: float) -> None:
        self._a[self._i] = v
        self._i += 1
        if self._i == len(self._a):
            self._i, self._full = 0, True

    def values(self) -> np.ndarray:
        """A copy of the values kept, (len,), oldest first."""
        if not self._full:
            return self._a[: self._i].copy()
        return np.concatenate((self._a[self._i :], self._a[: self._i]))

    def __len__(self) -> int:
        return len(self._a) if self._full else self._i


@dataclass
class TickStats:
    """The recent ticks' lateness and the overrun policy's counters (bounded memory)."""

    lateness_us: Recent = field(default_factory=Recent)
    overruns: int = 0  # ticks whose work ended after the next tick's deadline
    skipped: int = 0  # deadlines dropped by the overrun policy (plant held, no control)


class Ticker:
    """Absolute deadlines: tick k is due at k * dt on the run clock, never drifting.

    Sleeps until ``spin_s`` before the deadline, then spins (the kernel's sleep
    overshoots by ~80 us here). Overrun policy: a tick that starts more than
    one period late does *not* trigger a burst of catch-up control steps; the
    caller is told how many whole periods were missed, holds the last torque on
    the plant through them (what a real actuator does), and resumes control at
    the current period.
    """

    def __init__(self, clock: RunClock, dt: float, spin_s: float = 150e-6, stop: threading.Event | None = None) -> None:
        self.clock = clock
        self.stop = stop or threading.Event()
        self.dt = dt
        self.spin_s = spin_s
        self.stats = TickStats()
        self._woke = 0.0

    def first_tick(self) -> int:
        """The first tick that is not already in the past."""
        t = self.clock.now()
        return 0 if t <= 0 else int(t / self.dt) + 1

    def wait(self, k: int) -> tuple[float, int]:
        """Block until tick ``k`` is due; return (lateness [s], whole periods missed)."""
        target = k * self.dt
        now = self.clock.now
        d = target - now()
        # Event.wait, not time.sleep: a stop request must not wait out a long sleep
        # (the first deadline may be seconds away).
        if d > self.spin_s and self.stop.wait(d - self.spin_s):
            return 0.0, 0
        while now() < target:
            pass
        self._woke = woke = now()
        late = woke - target
        missed = int(late / self.dt)
        if missed:
            self.stats.skipped += missed
        self.stats.lateness_us.append(late * 1e6)
        return late, missed

    def done(self, k: int) -> float:
        """Call when tick ``k``'s work is finished: counts an overrun if it spilled over; the work [us]."""
        t = self.clock.now()
        work = (t - self._woke) * 1e6
        if t > (k + 1) * self.dt:
            self.stats.overruns += 1
        return work


def drop_realtime() -> None:
    """Back to SCHED_OTHER (before shutdown work, so saving files never starves a peer)."""
    try:
        if os.sched_getscheduler(0) == os.SCHED_FIFO:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except OSError:
        pass


def freeze_heap() -> str:
    """Move every object alive now out of the garbage collector's reach (``gc.freeze``).

    Call once, after start-up and before a 1 kHz loop: a full collection of the
    ~185k objects numba, Zenoh and Rerun leave behind takes tens of milliseconds on a
    2-core host, and CPython starts one on its own whenever enough new objects
    survive. Frozen objects are never scanned again; the loop's own garbage is
    still collected (young generations, well under 1 ms).
    """
    import gc

    gc.collect()
    gc.freeze()
    return f"garbage collector: {gc.get_freeze_count()} start-up objects frozen"


def keep_freed_memory(limit_bytes: int = 256 << 20) -> bool:
    """Make glibc's malloc keep freed blocks up to ``limit_bytes`` instead of handing
    them back to the kernel; False where that is not glibc.

    A simulated run allocates ~12 MB of logs and frees them at its end; by default
    each such block is its own ``mmap``, so the next run page-faults and zeroes it
    all again (3.4 ms against 0.9 ms kept, measured here). Only for processes that
    run many offline simulations (sweep workers): a real-time process keeps its
    allocations for its whole life anyway.
    """
    import ctypes

    try:
        libc = ctypes.CDLL("libc.so.6")
        m_trim_threshold, m_mmap_threshold = -1, -3
        kept = libc.mallopt(m_mmap_threshold, limit_bytes)
        return bool(kept) and bool(libc.mallopt(m_trim_threshold, 2 * limit_bytes))
    except (OSError, AttributeError):
        return False


def set_realtime(priority: int | None, cpu: int | None) -> list[str]:
    """Apply SCHED_FIFO ``priority`` and CPU affinity; return what was done (raises OSError)."""
    done = []
    if cpu is not None:
        try:
            os.sched_setaffinity(0, {cpu})
        except OSError as err:
            raise OSError(f"--cpu {cpu}: cannot pin to that CPU: {err.strerror}") from None
        done.append(f"pinned to cpu {cpu}")
    if priority is not None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        except (OSError, ValueError) as err:
            raise OSError(f"--rt-priority {priority}: SCHED_FIFO refused ({err}); needs root or CAP_SYS_NICE") from None
        done.append(f"SCHED_FIFO priority {priority}")
    return done
