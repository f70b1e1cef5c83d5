"""The offline lockstep simulator: master, both channel directions and slave on simulated time.

One compiled loop (``_run``) drives the same ``side_control``/``side_advance``
kernels as the real-time processes, replays the channel's fates decided up
front by the channel's own ``LinkModel`` (``common.sim.linkplan``), and applies
the processes' receiver policy (newest sequence number wins; corrupted,
superseded, too old and non-finite packets rejected by reason). Only the
transport and the clock (k * dt) differ from a live run. Deterministic: the
same config, controller and seed give bit-identical arrays, and the same as
``common.sim.stepwise.simulate_stepwise``, which steps the processes' Python
parts (``Side``, ``SimLink``, codec, ``Receiver``) one tick at a time.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import NamedTuple

import numpy as np

from common.build import channel_rngs, make_sides
from common.config import Config
from common.control.controller import CtrlState
from common.control.fuzzy import BasisState
from common.coupling.base import Remote, no_remote
from common.jit import kernel
from common.layout import Layout
from common.net.codec import F_T, FIELDS, N_FIELDS, run_tag
from common.net.delays import Traces, trace_of
from common.net.link import LinkParams
from common.net.receiver import (
    ARRIVAL,
    HAS_LATEST,
    MAX_AGE_S,
    MAX_AHEAD_S,
    NEWER,
    NON_FINITE,
    RECEIVED,
    REJECT,
    REJECTED,
    RX,
    rx_stats,
    sift,
    take,
)
from common.side.step import (
    METRIC,
    METRIC_WIDTH,
    TRACE_WIDTH,
    SideK,
    SideState,
    TickOut,
    Y,
    divergence_code,
    divergence_reason,
    remote_fields,
    safety_of,
    side_advance_lanes,
    side_control,
    write_fields,
)
from common.sim.lanelinks import M2S, S2M, Deliveries, links
from common.sim.linkplan import CORRUPT_REASONS, Plan, plan
from common.sim.result import KEEP_TICKS, LANES, SimResult, split_columns

NO_TRACES: Traces = {}


def channel_plans(
    m2s: LinkParams, s2m: LinkParams, seed: int, n: int, dt: float, traces: Traces = NO_TRACES
) -> tuple[Plan, Plan]:
    """The fates of the ``n`` packets each way of a seeded run, (m2s, s2m), read-only;
    ``traces``: the recorded delays of each direction whose delay law is ``trace``.

    A pure function of its arguments, so the last LANES are kept: the runs of a sweep that
    differ only in the controller (a batch's seeds, run one controller after the other)
    share one draw of the channel (measured: ~2.3 ms a run, a tenth of it). Not kept for a
    ``trace`` delay model, whose file may change between calls, nor for runs over KEEP_TICKS
    ticks (a plan is ~80 bytes a tick both ways: at most ~130 MB kept)."""
    if not keeps_plans(m2s, s2m, n):
        return _channel_plans(m2s, s2m, seed, n, dt, traces)
    return _kept_plans(m2s, s2m, seed, n, dt)


def keeps_plans(m2s: LinkParams, s2m: LinkParams, n: int) -> bool:
    """Whether ``channel_plans`` keeps the plans of ``n``-tick runs over these links (so that
    what is derived from them can be kept too)."""
    return m2s.delay.model != "trace" and s2m.delay.model != "trace" and n <= KEEP_TICKS


def _channel_plans(
    m2s: LinkParams, s2m: LinkParams, seed: int, n: int, dt: float, traces: Traces = NO_TRACES
) -> tuple[Plan, Plan]:
    rng_m2s, rng_s2m = channel_rngs(seed)
    out = (plan(m2s, rng_m2s, n, dt, trace_of(traces, "m2s", m2s.delay)),
           plan(s2m, rng_s2m, n, dt, trace_of(traces, "s2m", s2m.delay)))  # fmt: skip
    for p in out:
        for a in p:
            a.flags.writeable = False
    return out


_kept_plans = lru_cache(maxsize=LANES)(_channel_plans)


# Each sent state as the receiver sees it: the packet's fields (``common.net.codec.FIELDS``,
# written by ``write_fields``) and whether every one is finite.
SENT = FIELDS + Layout(("finite", 1))
H_FINITE, HISTORY = SENT["finite"], SENT.width
# A receiver in the compiled loop: the policy's state (``common.net.receiver.RX``) and a copy
# of the newest accepted state (the ring of sent states may reuse its row).
LOOP_RX = RX + Layout(("newest", HISTORY))
NEWEST, RX_STATE = LOOP_RX["newest"], LOOP_RX.width
CORRUPTED = tuple(REJECT[r] for r in CORRUPT_REASONS)
# Each tick's references of both sides (the master's, then the slave's x_d [m], dx_d [m/s]), and
# how each run ended: ticks run, divergence code, which side (0 = master, 1 = slave).
REFS = Layout(("master_xd", 2), ("master_dxd", 2), ("slave_xd", 2), ("slave_dxd", 2))
M_XD, M_DXD, S_XD, S_DXD = REFS.at("master_xd", "master_dxd", "slave_xd", "slave_dxd")
END = Layout(("ticks", 1), ("code", 1), ("who", 1))
E_TICKS, E_CODE, E_WHO = END.at("ticks", "code", "who")  # a plan's corruption code c: REJECTS[CORRUPTED[c - 1]]


@kernel(inline=True)
def _store(hist: np.ndarray, k: int, t: float, o: TickOut) -> None:
    """The state ``o`` sent at tick ``k``, time ``t`` [s], into its row of the ring ``hist``."""
    h = hist[k & (hist.shape[0] - 1)]
    write_fields(h, t, o)
    ok = True
    for i in range(N_FIELDS):
        ok = ok and math.isfinite(h[i])
    h[H_FINITE] = 1.0 if ok else 0.0


@kernel(inline=True)
def _offer(rx: np.ndarray, hist: np.ndarray, j: int, reason: int, at: float, max_age: float, dt: float) -> None:
    """The receiver's policy (``common.net.receiver``: ``sift``, then ``take``) for the packet of
    tick ``j`` arriving at ``at`` [s], ``reason`` its corruption in the channel's plan (0: none).

    Its send time is j * dt [s], the very product the loop's clock gave it (and ``_store``
    wrote into its row), so the policy reads no memory: the ring's rows are ~170 bytes a
    tick, and one sent a delay ago is out of L1 and L2 for the longer delays (measured: its
    load was ~3.5 % of the loop). A row is read only for a packet newer than the last; kind
    and run are the receiver's own (the loop carries no other)."""
    rx[RECEIVED] += 1
    if reason != 0:  # the codec's checksum catches the channel's corruption
        rx[REJECTED + CORRUPTED[reason - 1]] += 1
        return
    verdict, _ = sift(rx, 0, 0, j, j * dt, at, 0, 0, dt, MAX_AHEAD_S, max_age)
    if verdict != NEWER:
        return
    h = hist[j & (hist.shape[0] - 1)]
    if h[H_FINITE] == 0.0:
        rx[REJECTED + NON_FINITE] += 1
        return
    take(rx, j, at)
    for i in range(HISTORY):
        rx[NEWEST + i] = h[i]


@kernel(inline=True)
def _deliver(
    rx: np.ndarray, hist: np.ndarray, d: Deliveries, b: int, i: int, k: int, t: float, max_age: float, dt: float
) -> int:
    """Offer every delivery to run ``b`` due by ``t`` of a packet sent before tick ``k``; the
    next one's index."""
    due, src = d.due[b], d.src[b]
    while i < d.count[b] and due[i] <= t and src[i] < k:
        _offer(rx, hist, src[i], d.reason[b, i], due[i], max_age, dt)
        i += 1
    return i


@kernel(inline=True)
def _remote(rx: np.ndarray) -> tuple[bool, Remote, float, float]:
    """The newest accepted state (``Side.step``'s view of ``Receiver.newest``)."""
    if rx[HAS_LATEST] == 0.0:
        return False, no_remote(), 0.0, 0.0
    h = rx[NEWEST : NEWEST + HISTORY]
    return True, remote_fields(h), h[F_T], rx[ARRIVAL]


class Lanes(NamedTuple):
    """The buffers of LANES runs of one config, each run's on the first axis: the sides' logs
    of METRIC_COLUMNS (B, METRIC_WIDTH, N) and of TRACE_COLUMNS (B, TRACE_WIDTH, N, or 1:
    each tick's row written over the last one's), references (B, 8, N), sent states (B, R, HISTORY: a ring of
    ``ring_size`` rows, not one a tick, so that it stays in cache) and receivers
    (B, RX_STATE); the sides' state vectors (B, SIDE_STATE) and controller states (each
    ``CtrlState`` array with a run axis in front); the deliveries to the master (s2m) and to
    the slave (m2s); which runs still go (B,), each run's next delivery to the master and to
    the slave (B, 2), its end (B, 3: ticks run, divergence code, 0 = master / 1 = slave), and
    scratch for the plants (4, B), (2, B)."""

    log_m: np.ndarray
    log_s: np.ndarray
    trace_m: np.ndarray
    trace_s: np.ndarray
    refs: np.ndarray
    hist_m: np.ndarray
    hist_s: np.ndarray
    rx_m: np.ndarray
    rx_s: np.ndarray
    s_m: np.ndarray
    s_s: np.ndarray
    c_m: CtrlState
    c_s: CtrlState
    s2m: Deliveries
    m2s: Deliveries
    live: np.ndarray
    cursor: np.ndarray
    end: np.ndarray
    ys: np.ndarray
    us: np.ndarray


@kernel(inline=True)
def _lane(s: np.ndarray, c: CtrlState, b: int) -> SideState:
    """Run ``b``'s side state: views of its rows."""
    n = c.net
    return SideState(s[b], CtrlState(BasisState(n.centres[b], n.w[b], n.h[b], n.s[b]), c.dob[b], c.pid[b]))


@kernel(inline=True)
def _tick(km: SideK, ks: SideK, L: Lanes, b: int, k: int, dt: float, max_age: float) -> None:
    """Run ``b``'s deliveries and control ticks at tick ``k`` (time k * dt [s])."""
    t = k * dt
    rx_m, rx_s, hm, hs = L.rx_m[b], L.rx_s[b], L.hist_m[b], L.hist_s[b]
    L.cursor[b, 0] = _deliver(rx_m, hs, L.s2m, b, L.cursor[b, 0], k, t, max_age, dt)
    L.cursor[b, 1] = _deliver(rx_s, hm, L.m2s, b, L.cursor[b, 1], k, t, max_age, dt)
    kt = min(k, L.trace_m.shape[2] - 1)
    has, r, r_t, at = _remote(rx_m)
    om = side_control(km, _lane(L.s_m, L.c_m, b), t, has, r, r_t, at, L.log_m[b, :, k], L.trace_m[b, :, kt])
    has, r, r_t, at = _remote(rx_s)
    os_ = side_control(ks, _lane(L.s_s, L.c_s, b), t, has, r, r_t, at, L.log_s[b, :, k], L.trace_s[b, :, kt])
    _store(hm, k, t, om)
    _store(hs, k, t, os_)
    ref = L.refs[b]
    ref[M_XD, k], ref[M_XD + 1, k], ref[M_DXD, k], ref[M_DXD + 1, k] = om.xd[0], om.xd[1], om.dxd[0], om.dxd[1]
    ref[S_XD, k], ref[S_XD + 1, k], ref[S_DXD, k], ref[S_DXD + 1, k] = os_.xd[0], os_.xd[1], os_.dxd[0], os_.dxd[1]


@kernel(divide_unchecked=True)
def _run(km: SideK, ks: SideK, L: Lanes, n: int, dt: float, vmax: float, emax: float, max_age: float) -> None:
    """The lockstep loop of LANES independent runs of one config: the control ticks one run
    at a time, the plants' advance over all runs at once (``side_advance_lanes``).

    A real loop over the runs, each run's state a view of its rows. The two control ticks
    are ``side_control``, compiled once for this loop and the live tick, and inlined here
    as machine code: a call would take the sides' big parameter tuples by value (150 ns a
    side-tick of 340-480, measured).

    Without the zero checks of its divisions (measured: ~1.5 % of the loop). No divisor
    inlined here can be zero: det M > 0 of an arm (``solve``; ``ArmParams``' bounds keep it
    > 0 in floating point too); |det J| > 1e-4 or the damped det >= 1e-8 (``_solve_damped``);
    |det J| >= 1e-9 (``_solve_transposed``); H, the wave impedance b, the DOB's span
    (periods >= 1 times dt) and dt / substeps are validated > 0; the ANFIS sum is > 1e-300.
    A NaN divisor does not raise in Python either."""
    left = 0
    for b in range(LANES):
        left += 1 if L.live[b] else 0
    for k in range(n):
        t = k * dt
        for b in range(LANES):
            if L.live[b]:
                _tick(km, ks, L, b, k, dt, max_age)
        side_advance_lanes(km, L.s_m, t, L.live, L.ys, L.us)
        side_advance_lanes(ks, L.s_s, t, L.live, L.ys, L.us)
        for b in range(LANES):
            if not L.live[b]:
                continue
            ref = L.refs[b]
            code = divergence_code(L.s_m[b, Y : Y + 4], _x(L.log_m[b], k), (ref[M_XD, k], ref[M_XD + 1, k]), vmax, emax)
            who = 0
            if code == 0:
                xd = (ref[S_XD, k], ref[S_XD + 1, k])
                code = divergence_code(L.s_s[b, Y : Y + 4], _x(L.log_s[b], k), xd, vmax, emax)
                who = 1
            if code != 0:
                L.live[b] = False
                L.end[b, E_TICKS], L.end[b, E_CODE], L.end[b, E_WHO] = k + 1, code, who
                left -= 1
        if left == 0:
            return
    for b in range(LANES):
        if L.live[b]:
            L.end[b, E_TICKS], L.end[b, E_CODE], L.end[b, E_WHO] = n, 0, 0


X_COL = METRIC["x"]  # x's first log row


@kernel(inline=True)
def _x(log: np.ndarray, k: int) -> tuple[float, float]:
    """The end-effector position x [m] a side logged at tick ``k``."""
    return (log[X_COL, k], log[X_COL + 1, k])


def simulate(cfg: Config, controller: str, seed: int, run_id: str = "offline", traces: Traces = NO_TRACES) -> SimResult:
    """Run one controller for ``cfg.sim.duration`` seconds of simulated time; ``traces``: the
    recorded delays of each direction whose delay law is ``trace`` (``common.net.delays.Traces``)."""
    return simulate_lanes(cfg, controller, [seed], run_id, traces=traces)[0]


def simulate_lanes(
    cfg: Config, controller: str, seeds: list[int], run_id: str = "offline", trace: bool = True,
    traces: Traces = NO_TRACES,
) -> list[SimResult]:  # fmt: skip
    """``simulate`` for each seed, up to LANES at a time in one loop: the same results, bit for bit.

    ``trace=False`` keeps only the METRIC_COLUMNS of the sides' logs (what a sweep reads): the
    same numbers, with about half the bytes a tick to memory (~46 MB less a batch of 8 runs of 20 s)."""
    out: list[SimResult] = []
    for i in range(0, len(seeds), LANES):
        out += _simulate_batch(cfg, controller, seeds[i : i + LANES], run_id, trace, traces)
    return out


def _simulate_batch(
    cfg: Config, controller: str, seeds: list[int], run_id: str, trace: bool, traces: Traces
) -> list[SimResult]:  # fmt: skip
    tag = run_tag(run_id)
    master, slave = make_sides(cfg, controller, tag)  # one pair: a batch's runs differ only in their seeds
    dt = cfg.sim.dt
    n = round(cfg.sim.duration / dt)
    nl = len(seeds)
    plans = [channel_plans(cfg.channel.m2s, cfg.channel.s2m, seed, n, dt, traces) for seed in seeds]
    # Column-major per run (one contiguous row per logged value), the references too: the metrics
    # read whole columns, and numpy is slow on (N, 2) operands of mixed layouts (measured: 680 us
    # for x - x_d of 20,000 ticks, 12x one layout's).
    # Not zeroed: the loop writes every column of tick k before anything reads it, and the
    # results keep only the ticks that ran.
    log_m, log_s = np.empty((nl, METRIC_WIDTH, n)), np.empty((nl, METRIC_WIDTH, n))
    nt = n if trace else 1
    trace_m, trace_s = np.empty((nl, TRACE_WIDTH, nt)), np.empty((nl, TRACE_WIDTH, nt))
    # Each run starts from the pair's initial state, in its own rows. Always LANES runs, so that
    # the loop is compiled once: the missing ones are never live (they only fill the plants' vector).
    pad = LANES - nl
    s_m, s_s = np.stack([master.st.s] * LANES), np.stack([slave.st.s] * LANES)
    c_m, c_s = _stack([master.st.ctrl] * LANES), _stack([slave.st.ctrl] * LANES)
    kept = links(plans, n, dt, LANES, keep=keeps_plans(cfg.channel.m2s, cfg.channel.s2m, n))
    s2m, m2s, r = kept.s2m, kept.m2s, kept.ring
    L = Lanes(log_m, log_s, trace_m, trace_s, np.empty((nl, REFS.width, n)), np.empty((nl, r, HISTORY)),
              np.empty((nl, r, HISTORY)), np.zeros((nl, RX_STATE)), np.zeros((nl, RX_STATE)), s_m, s_s, c_m, c_s,
              s2m, m2s, np.array([True] * nl + [False] * pad), np.zeros((LANES, 2), dtype=np.int64),
              np.zeros((LANES, END.width)), np.empty((4, LANES)), np.empty((2, LANES)))  # fmt: skip
    vmax, emax = cfg.sim.max_joint_speed, cfg.sim.max_task_error
    _run(master.k, slave.k, L, n, dt, vmax, emax, MAX_AGE_S)
    refs, rx_m, rx_s, end = L.refs, L.rx_m, L.rx_s, L.end
    results = []
    for b, seed in enumerate(seeds):
        steps, code, who = int(end[b, E_TICKS]), int(end[b, E_CODE]), int(end[b, E_WHO])
        reason = divergence_reason(("master", "slave")[who], code, vmax, emax)
        results.append(SimResult(
            controller=controller,
            seed=seed,
            t=np.arange(steps) * dt,
            xd=refs[b, REFS.span("master_xd"), :steps].T.copy(order="K"),
            dxd=refs[b, REFS.span("master_dxd"), :steps].T.copy(order="K"),
            master=split_columns(log_m[b, :, :steps].T, refs[b, M_XD : M_DXD + 2, :steps].T,
                                 trace_m[b, :, :steps].T if trace else None),
            slave=split_columns(log_s[b, :, :steps].T, refs[b, S_XD : S_DXD + 2, :steps].T,
                                trace_s[b, :, :steps].T if trace else None),
            delays_m2s=kept.delays(b, M2S, steps),
            delays_s2m=kept.delays(b, S2M, steps),
            channel={"m2s": kept.stats(b, M2S, steps, int(rx_s[b, RECEIVED])),
                     "s2m": kept.stats(b, S2M, steps, int(rx_m[b, RECEIVED]))},
            receivers={"master": rx_stats(rx_m[b]), "slave": rx_stats(rx_s[b])},
            safety={"master": safety_of(s_m[b], dt), "slave": safety_of(s_s[b], dt)},
            diverged=reason is not None,
            diverged_reason=reason,
            steps=steps,
        ))  # fmt: skip
    return results


def _stack(states: list[CtrlState]) -> CtrlState:
    """Controller states of B runs as one, each array with a run axis in front."""
    n = [c.net for c in states]
    return CtrlState(BasisState(*(np.stack([getattr(x, f) for x in n]) for f in BasisState._fields)),
                     np.stack([c.dob for c in states]), np.stack([c.pid for c in states]))  # fmt: skip
