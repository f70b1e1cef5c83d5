"""The channel's side of a batch of lockstep runs: what the loop and the results read of the
runs' plans (``common.linkplan``), prepared once and kept for the batches that share them.

The loop (``common.lockstep``) replays each run's deliveries in due order, holding the
sent states in a ring of ``ring_size`` rows; afterwards each run reports the delays its
channel applied and what its plan did to the packets. The runs of a sweep that differ only
in the controller run the same seeds one after the other, with the very same plan objects
(``common.lockstep.channel_plans`` keeps them), so ``links`` keeps the last batch's
(measured: ~0.6 ms a run, two thirds of it saved).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from common.linkplan import DROP_CAUSES, Plan

M2S, S2M = 0, 1  # a run's plans, (m2s, s2m), as ``common.lockstep.channel_plans`` gives them


class Deliveries(NamedTuple):
    """One direction's deliveries (``Plan.due``, ``src``, ``reason``) of each of B runs, padded
    to the longest (B, D), and how many each run has (B,)."""

    due: np.ndarray
    src: np.ndarray
    reason: np.ndarray
    count: np.ndarray


class PlanCounts(NamedTuple):
    """What a plan did to the packets of the first ``steps`` ticks: copies made, deliveries of
    them, originals corrupted, and originals dropped by cause (DROP_CAUSES)."""

    copies: int
    sent: int
    corrupted: int
    dropped: dict[str, int]


@dataclass
class Links:
    """A batch's runs' plans (one (m2s, s2m) pair a run) for ``n`` ticks of ``dt`` [s]: the
    deliveries to the master and to the slave, padded to ``lanes`` runs, the ring's rows, and,
    kept as first asked for, each run's applied delays and plan counts over the whole run."""

    plans: list[tuple[Plan, Plan]]
    n: int
    dt: float
    s2m: Deliveries
    m2s: Deliveries
    ring: int
    kept: dict[tuple[str, int, int], object]

    def delays(self, b: int, way: int, steps: int) -> np.ndarray:
        """``delays`` of run ``b``'s plan ``way`` (M2S, S2M) over ``steps`` ticks, read-only."""
        key = ("delays", b, way)
        if steps != self.n or key not in self.kept:
            d = delays(self.plans[b][way], steps, self.dt)
            d.flags.writeable = False  # as the kept ones, which the results of a cell share
            if steps != self.n:
                return d
            self.kept[key] = d
        return self.kept[key]  # type: ignore[return-value]

    def stats(self, b: int, way: int, steps: int, delivered: int) -> dict[str, object]:
        """``link_stats`` of run ``b``'s plan ``way`` over ``steps`` ticks, of which its
        receiver was offered ``delivered`` packets."""
        p = self.plans[b][way]
        if steps != self.n:
            return link_stats(steps, delivered, plan_counts(p, steps))
        key = ("counts", b, way)
        if key not in self.kept:
            self.kept[key] = plan_counts(p, steps)
        return link_stats(steps, delivered, self.kept[key])  # type: ignore[arg-type]


_last: list[Links] = []  # the last batch's, at most one


def links(plans: list[tuple[Plan, Plan]], n: int, dt: float, lanes: int) -> Links:
    """The batch's ``Links``: the last batch's again when it had the very same plan objects
    (held there, so an equal id cannot be a new object's)."""
    if _last:
        last = _last[0]
        same = len(last.plans) == len(plans) and all(a is b for a, b in zip(last.plans, plans))
        if same and last.n == n and last.dt == dt and len(last.s2m.count) == lanes:
            return last
    s2m, m2s = deliveries([p[S2M] for p in plans], lanes), deliveries([p[M2S] for p in plans], lanes)
    # One ring row a tick was 2 x 26 MB a batch: ~2 % of a sweep run (measured).
    out = Links(plans, n, dt, s2m, m2s, ring_size([s2m, m2s], n, dt), {})
    _last[:] = [out]
    return out


def forget() -> None:
    """Drop the kept batch (a test that swaps ``ring_size`` needs it computed afresh)."""
    _last.clear()


def ring_size(deliveries: list[Deliveries], n: int, dt: float) -> int:
    """Rows for the ring of sent states of an ``n``-tick run (a power of 2): more than any
    packet's lag from its send tick to the tick it is offered at. A packet due at ``due`` [s]
    is offered by tick ceil(due / dt) + 2 at the latest (the deliveries go in due order, one
    tick's at a time), never after tick n - 1, and its row is rewritten R ticks after it was
    sent (tested: a ring a quarter the size changes the results)."""
    lag = 0
    for d in deliveries:
        for b in range(len(d.count)):
            m = int(d.count[b])
            if m:
                lag = max(lag, int(np.max(np.ceil(d.due[b, :m] / dt) - d.src[b, :m])))
    return 1 << max(4, (min(lag, n) + 4).bit_length())


def deliveries(plans: list[Plan], lanes: int) -> Deliveries:
    """The deliveries of up to ``lanes`` runs' plans, padded (``Deliveries``)."""
    d = max(len(p.due) for p in plans)
    due, src, reason = np.full((lanes, d), np.inf), np.zeros((lanes, d), np.int64), np.zeros((lanes, d), np.int64)
    count = np.zeros(lanes, np.int64)
    for b, p in enumerate(plans):
        m = count[b] = len(p.due)
        due[b, :m], src[b, :m], reason[b, :m] = p.due, p.src, p.reason
    return Deliveries(due, src, reason, count)


def delays(p: Plan, steps: int, dt: float) -> np.ndarray:
    """(send time [s], applied delay [s]) of each original sent in ``steps`` ticks and not dropped."""
    k = np.flatnonzero(p.dropped[:steps] == 0)
    out = np.empty((len(k), 2))
    out[:, 0] = k * dt
    out[:, 1] = p.delay[:steps] if len(k) == steps else p.delay[k]  # none dropped: a copy, not a gather
    return out


def plan_counts(p: Plan, steps: int) -> PlanCounts:
    """``PlanCounts`` of the plan ``p`` over its first ``steps`` ticks."""
    dropped = np.bincount(p.dropped[:steps], minlength=1 + len(DROP_CAUSES))
    if steps == len(p.dropped):  # a run to its end: every delivery's packet was sent
        copies, sent = np.count_nonzero(p.copy), len(p.src)
    else:
        before = p.src < steps
        copies, sent = np.count_nonzero(p.copy & before), np.count_nonzero(before)
    return PlanCounts(int(copies), int(sent), int(np.count_nonzero(p.corrupted[:steps])),
                      {c: int(dropped[i + 1]) for i, c in enumerate(DROP_CAUSES) if dropped[i + 1]})  # fmt: skip


def link_stats(steps: int, delivered: int, c: PlanCounts) -> dict[str, object]:
    """One direction's channel report of a run of ``steps`` ticks whose receiver was offered
    ``delivered`` packets."""
    return {
        "sent": steps,
        "delivered": delivered,
        "duplicated": c.copies,
        "corrupted": c.corrupted,
        "in_flight_at_end": c.sent - delivered,
        "dropped": dict(c.dropped),
    }
