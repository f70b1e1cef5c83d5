"""A channel direction's fates for a whole offline run, decided before it starts.

What the channel does to a packet depends on the link's parameters, its
generator and the send times, never on the packet's content (the corruption
flips a bit at a random position whatever the bytes are). Offline, a sender
publishes once per tick, so the fates of all ``n`` packets can be decided up
front with the same ``LinkModel`` and the same draws, in the same order, as
``common.sim.simlink.SimLink`` makes them packet by packet; the compiled lockstep
loop then only replays them. A memoryless link (the paper's |N(mean, std)|,
constant or uniform delays, no loss, duplication, corruption or rate limit)
is decided in one vectorized draw, which numpy makes bit-identical to the
per-packet draws (tested).

The codec's reason for a corrupted packet follows from where the bit was
flipped: the magic (bytes 0-1), the version (byte 2), else the checksum.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from common.jit import kernel, python_mode
from common.net.codec import SIZE
from common.net.delays import LAWS
from common.net.link import LinkModel, LinkParams

DROP_CAUSES = ("loss", "queue_full")  # Plan.dropped codes 1, 2
CORRUPT_REASONS = ("bad_magic", "bad_version", "bad_checksum")  # Plan.reason codes 1, 2, 3


class Plan(NamedTuple):
    """Deliveries in the order they leave the channel (due time, then push order, as
    ``SimLink``'s heap), and per-packet outcomes of the ``n`` packets sent at ticks 0..n-1."""

    due: np.ndarray  # (D,) [s] when each delivery leaves the channel
    src: np.ndarray  # (D,) int64 tick (= sequence number) of the packet delivered
    copy: np.ndarray  # (D,) bool: a duplicate made by the channel
    reason: np.ndarray  # (D,) int64: 0 intact, else 1 + index into CORRUPT_REASONS
    dropped: np.ndarray  # (n,) int64: 0 sent on, else 1 + index into DROP_CAUSES
    delay: np.ndarray  # (n,) [s] applied delay of the original (NaN when dropped)
    corrupted: np.ndarray  # (n,) bool: the original was corrupted


def _vectorizable(p: LinkParams) -> bool:
    """Whether a run's fates over ``p`` are one vectorized draw of its law: a law that
    vectorizes, uncorrelated, and nothing else that draws (loss, duplicates, corruption) or
    serializes (a rate)."""
    d = p.delay
    memoryless = d.model in LAWS and LAWS[d.model].vectorizes and d.correlation == 0.0
    clean = p.loss_model == "bernoulli" and p.loss == 0.0 and p.duplicate == 0.0 and p.corrupt == 0.0
    return memoryless and clean and p.rate == 0.0


def plan(p: LinkParams, rng: np.random.Generator, n: int, dt: float, trace: np.ndarray | None = None) -> Plan:
    """The fates of the packets sent at t = k * dt, k = 0..n-1 [s]."""
    now = np.arange(n) * dt
    if _vectorizable(p):
        start = rng.bit_generator.state  # put back below if the per-packet path must draw instead
        due = now + LAWS[p.delay.model].sample(p.delay, rng, n)
        if p.order == "fifo":
            due = np.maximum.accumulate(due)
        # At most (max delay / dt) + 1 packets are ever in flight: below the limit, none is refused.
        if not p.limit or n == 0 or float(np.max(due - now)) / dt + 2.0 < p.limit:
            order, ordered = stable_order(due, dt)
            none = np.zeros(n, dtype=np.int64)
            return Plan(ordered, order, np.zeros(n, dtype=bool), none, none.copy(), due - now,
                        np.zeros(n, dtype=bool))  # fmt: skip
        rng.bit_generator.state = start
    return _plan_per_packet(p, rng, n, now, trace)


SHIFTS = 64  # moves a packet, on average, past which ``stable_order`` leaves the sort to numpy


def stable_order(due: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``np.argsort(due, kind="stable")`` of the due times (n,) [s] of packets sent every
    ``dt`` [s], and ``due`` in that order: ``bucket_order``'s where it applies, else numpy's
    (measured: 0.21 against 0.48 ms for 20,000 of the paper's delays)."""
    fast = bucket_order(due, dt)
    if fast is not None:
        return fast
    order = np.argsort(due, kind="stable").astype(np.int64)
    return order, due[order]


def bucket_order(due: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray] | None:
    """``stable_order`` by a counting sort over the tick each packet is due in (about one
    packet a tick), then an insertion sort within the ticks: linear. None (numpy must sort)
    for a NaN or an infinity, a spread of over 4 n ticks, more than SHIFTS moves a packet,
    no packets, or kernels run as Python."""
    n = len(due)
    if not n or python_mode():
        return None
    lo, hi = float(np.min(due)), float(np.max(due))  # NaN if any is
    if not (math.isfinite(lo) and math.isfinite(hi) and (hi - lo) / dt < 4 * n):
        return None
    order, keys, start = np.empty(n, np.int64), np.empty(n), np.zeros(int((hi - lo) / dt) + 3, np.int64)
    return (order, keys) if _bucket_order(due, lo, dt, start, order, keys, SHIFTS * n) else None


@kernel
def _bucket_order(
    due: np.ndarray, lo: float, width: float, start: np.ndarray, order: np.ndarray, keys: np.ndarray, budget: int
) -> bool:
    """``order`` (n,) int64 and ``keys`` (n,): the stable sort of the finite ``due`` (n,) [s]
    (all >= ``lo``) by buckets of ``width`` [s] (a bucket's index is monotone in the due
    time; ``start`` (buckets + 1,) int64 zeros, scratch), then by insertion within them;
    False (``order`` and ``keys`` undefined) past ``budget`` moves."""
    n = len(due)
    for i in range(n):
        start[int((due[i] - lo) / width) + 1] += 1
    for b in range(len(start) - 1):
        start[b + 1] += start[b]
    for i in range(n):  # in send order: each bucket keeps it (stable)
        b = int((due[i] - lo) / width)
        j = start[b]
        start[b] = j + 1
        order[j], keys[j] = i, due[i]
    moves = 0
    for i in range(1, n):
        x, o, j = keys[i], order[i], i
        while j > 0 and keys[j - 1] > x:
            keys[j], order[j] = keys[j - 1], order[j - 1]
            j -= 1
        keys[j], order[j] = x, o
        moves += i - j
        if moves > budget:
            return False
    return True


def _plan_per_packet(
    p: LinkParams, rng: np.random.Generator, n: int, now: np.ndarray, trace: np.ndarray | None
) -> Plan:
    model = LinkModel(p, trace)
    blank = bytes(SIZE)
    due, src, dup, reason = [], [], [], []
    dropped = np.zeros(n, dtype=np.int64)
    delay = np.full(n, np.nan)
    corrupted = np.zeros(n, dtype=bool)
    for k in range(n):
        fate = model.fate(blank, float(now[k]), rng)
        if fate.dropped is not None:
            dropped[k] = 1 + DROP_CAUSES.index(fate.dropped)
            continue
        for d in fate.deliveries:
            code = 0
            if d.corrupted:
                at = next(i for i, b in enumerate(d.data) if b)
                code = 1 if at < 2 else 2 if at == 2 else 3
            if not d.copy:
                delay[k] = d.delay
                corrupted[k] = d.corrupted
            due.append(d.due)
            src.append(k)
            dup.append(d.copy)
            reason.append(code)
    order = np.argsort(np.array(due, dtype=float), kind="stable")
    return Plan(np.array(due, dtype=float)[order], np.array(src, dtype=np.int64)[order],
                np.array(dup, dtype=bool)[order], np.array(reason, dtype=np.int64)[order],
                dropped, delay, corrupted)  # fmt: skip
