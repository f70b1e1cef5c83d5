"""The channel's side of a batch of lockstep runs: what the loop and the results read of the
runs' plans (``common.sim.linkplan``), prepared once and kept for the batches that share them.

The loop (``common.sim.lockstep``) replays each run's deliveries in due order, holding the
sent states in a ring of ``ring_size`` rows; afterwards each run reports the delays its
channel applied and what its plan did to the packets. The runs of a sweep that differ only
in the controller run the same seeds one after the other, with the very same plan objects
(``common.sim.lockstep.channel_plans`` keeps them), so ``links`` keeps the last batch's
(measured: ~0.6 ms a run, two thirds of it saved), where the plans are kept: at most ~130 MB
more for a batch of 200 s runs (the padded deliveries and the delays).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from common.sim.linkplan import DROP_CAUSES, Plan

M2S, S2M = 0, 1  # a run's plans, (m2s, s2m), as ``common.sim.lockstep.channel_plans`` gives them


class Deliveries(NamedTuple):
    """One direction's deliveries of each of B runs, padded to the longest (B, D): when each
    leaves the channel (``Plan.due`` [s], +inf past a run's last), the tick of the packet it
    delivers (``src``) and its corruption (``reason``, int); and how many each run has (B,).
    Shared by the batches that ``links`` hands the same ``Links``: only ever read."""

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

    plans: tuple[tuple[Plan, Plan], ...]
    n: int
    dt: float
    s2m: Deliveries
    m2s: Deliveries
    ring: int
    kept_delays: dict[tuple[int, int], np.ndarray]
    kept_counts: dict[tuple[int, int], PlanCounts]

    def delays(self, b: int, way: int, steps: int) -> np.ndarray:
        """``delays`` of run ``b``'s plan ``way`` (M2S, S2M) over ``steps`` ticks, read-only."""
        d = self.kept_delays.get((b, way)) if steps == self.n else None
        if d is None:
            d = delays(self.plans[b][way], steps, self.dt)
            d.flags.writeable = False  # as the kept ones, which the results of a cell share
            if steps == self.n:
                self.kept_delays[b, way] = d
        return d

    def stats(self, b: int, way: int, steps: int, delivered: int) -> dict[str, object]:
        """``link_stats`` of run ``b``'s plan ``way`` over ``steps`` ticks, of which its
        receiver was offered ``delivered`` packets."""
        p = self.plans[b][way]
        if steps != self.n:
            return link_stats(steps, delivered, plan_counts(p, steps))
        if (b, way) not in self.kept_counts:
            self.kept_counts[b, way] = plan_counts(p, steps)
        return link_stats(steps, delivered, self.kept_counts[b, way])


_last: list[Links] = []  # the last batch's, at most one


def links(plans: list[tuple[Plan, Plan]], n: int, dt: float, lanes: int, keep: bool = True) -> Links:
    """The batch's ``Links``: the last batch's again when it had the very same plan objects
    (held there, so an equal id cannot be a new object's). ``keep``: whether to keep this one
    (no use where the plans themselves are drawn afresh each time: ``keeps_plans``)."""
    if _last:
        last = _last[0]
        same = len(last.plans) == len(plans) and all(a is b for a, b in zip(last.plans, plans))
        if same and last.n == n and last.dt == dt and len(last.s2m.count) == lanes:
            return last
    s2m, m2s = deliveries([p[S2M] for p in plans], lanes), deliveries([p[M2S] for p in plans], lanes)
    # One ring row a tick was 2 x 26 MB a batch: ~2 % of a sweep run (measured).
    out = Links(tuple(plans), n, dt, s2m, m2s, ring_size([s2m, m2s], n, dt), {}, {})
    _last[:] = [out] if keep else []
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
