"""One side of the teleoperator (master or slave): its arm, its controller, its coupling.

This is *the* step function: the kernels ``side_control`` and ``side_advance``
on ``SideK`` parameters and a ``SideState``. The offline simulator runs them
in a compiled loop (``common.sim.lockstep``); the real-time processes call them
through the ``Side`` handle (``common.side.handle``), one compiled call per
tick (``side_step``: control, the outgoing packet's fields, the plant over
[t, t + dt], the divergence test).

How the sides are coupled (the paper's coupling, position-force, wave
variables) and what the slave's environment does is ``common.coupling.select``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal, NamedTuple

import numpy as np

from common.control.controller import (
    ControllerParams,
    CtrlK,
    CtrlState,
    control_applied,
    control_hold,
    control_update,
    controller_params,
)
from common.control.safety import (
    TRIPPED,
    TRIPPED_EVENT,
    TRIPPED_TICKS,
    TRIPS,
    WATCHDOG_STATE,
    Safety,
    SafetyParams,
    hold_torque,
    limit,
    watchdog_update,
)
from common.coupling.base import (
    COUPLING_STATE,
    CouplingK,
    CouplingParams,
    Remote,
    coupling_params,
    coupling_state,
    no_remote,
)
from common.coupling.scenario import DesiredPath
from common.coupling.select import force_source_error, master_coupling, slave_coupling
from common.jit import kernel
from common.layout import Layout, get2, put2
from common.model.arm import (
    ArmParams,
    Mat2,
    Vec2,
    forward_kinematics,
    task_acceleration,
    terms_trig,
    transpose_times,
    trig,
)
from common.model.plant import (
    DisturbanceParams,
    PlantK,
    WaterParams,
    acceleration,
    disturbance,
    generalized_force,
    plant_params,
    plant_step_lanes,
    plant_step_trig,
)
from common.net.codec import F_DDX, F_DQ, F_DX, F_ENERGY, F_F_EST, F_F_MEAS, F_Q, F_T, F_WAVE, F_X

Role = Literal["master", "slave"]

# A side's log row (units in docs/processes.md): the metrics' columns first, all that
# ``common.sim.metrics`` and the divergence test read (a sweep keeps only these:
# ``simulate_lanes(trace=False)``), then the rest of the trace. ``f_ext`` is the force the
# side's law and DOB know (the one acting on the arm, or nothing on a sensorless slave).
METRIC = Layout(("x", 2), ("dx", 2), ("tau", 2), ("f_ext", 2), ("f_meas", 2), ("f_coupling", 2), ("d_hat", 2),
                ("d_true", 2), ("w_norm", 1))  # fmt: skip
TRACE = Layout(("q", 2), ("dq", 2), ("ddx", 2), ("d_ext", 2), ("f_comp", 2), ("remote_age", 1), ("safe", 1),
               ("limited", 1), ("wave", 2), ("energy", 2), ("pc", 1))  # fmt: skip
LOG = METRIC + TRACE
ROW = LOG + Layout(("xd", 2), ("dxd", 2))  # what ``side_step`` writes a tick: the log, then x_d [m], dx_d [m/s]
METRIC_COLUMNS, TRACE_COLUMNS, LOG_COLUMNS = METRIC.fields, TRACE.fields, LOG.fields
METRIC_WIDTH, TRACE_WIDTH, LOG_WIDTH, ROW_WIDTH = METRIC.width, TRACE.width, LOG.width, ROW.width
L_X, L_DX, L_TAU, L_F_EXT, L_F_MEAS, L_F_COUPLING, L_D_HAT, L_D_TRUE, L_W_NORM = METRIC.at(
    "x", "dx", "tau", "f_ext", "f_meas", "f_coupling", "d_hat", "d_true", "w_norm")  # fmt: skip
T_Q, T_DQ, T_DDX, T_D_EXT, T_F_COMP, T_REMOTE_AGE, T_SAFE, T_LIMITED, T_WAVE, T_ENERGY, T_PC = TRACE.at(
    "q", "dq", "ddx", "d_ext", "f_comp", "remote_age", "safe", "limited", "wave", "energy", "pc")  # fmt: skip
R_XD, R_DXD = ROW.at("xd", "dxd")


@dataclass(frozen=True)
class SideParams:
    """One arm: true plant, the controller's nominal model, initial state, disturbance, water."""

    arm: ArmParams = field(default_factory=ArmParams)
    nominal: ArmParams = field(default_factory=lambda: ArmParams(m1=0.8, m2=0.8))
    q0: tuple[float, float] = (math.pi / 3, math.pi / 3)
    dq0: tuple[float, float] = (0.0, 0.0)
    disturbance: DisturbanceParams = field(default_factory=DisturbanceParams)
    water: WaterParams = field(default_factory=WaterParams)
    safety: SafetyParams = field(default_factory=SafetyParams)


class SideK(NamedTuple):
    """The kernel view of one side: its role, plant, controller, limits, coupling
    (architecture, environment, f_h(t), x_d(t)) and the period dt [s]."""

    master: bool
    plant: PlantK
    ctrl: CtrlK
    safety: Safety
    coupling: CouplingK
    dt: float


class SideState(NamedTuple):
    """A side's memory: ``s`` (layout below) and its controller's state."""

    s: np.ndarray
    ctrl: CtrlState


# SideState.s: the plant state y = (q, dq) [rad, rad/s], the time of the last control tick
# [s], the generalized force held over the period [N m], the hold position of the safe state
# [rad], saturation counters, the watchdog's and the coupling's own state
# (``common.control.safety``, ``common.coupling.select``), and trig(q) of the last control
# tick with that q [rad], for the advance.
STATE = Layout(("y", 4), ("t", 1), ("u", 2), ("q_hold", 2), ("dq_limited", 1), ("tau_clipped", 1),
               ("watchdog", WATCHDOG_STATE), ("coupling", COUPLING_STATE), ("trig", 4), ("trig_q", 2))  # fmt: skip
Y, T, U, Q_HOLD, DQ_LIMITED, TAU_CLIPPED, WATCHDOG, COUPLING, TRIG, TRIG_Q = STATE.at(
    "y", "t", "u", "q_hold", "dq_limited", "tau_clipped", "watchdog", "coupling", "trig", "trig_q")  # fmt: skip
SIDE_STATE = STATE.width


@kernel(inline=True)
def log_views(row: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The METRIC_COLUMNS (METRIC_WIDTH,) and TRACE_COLUMNS (TRACE_WIDTH,) views of a row
    of LOG_COLUMNS, ``row`` (LOG_WIDTH,) or longer: ``side_control``'s ``log`` and ``trace``.

    The step of 1 is for numba: a slice with a step has its "any layout" type, the type of
    the offline loop's log columns (a column of its (lanes, width, ticks) logs), so the live
    tick and the offline loop call one compiled ``side_control``, not two (~15 s each cold)."""
    return row[0:METRIC_WIDTH:1], row[METRIC_WIDTH:LOG_WIDTH:1]


class TickOut(NamedTuple):
    """What ``side_control`` returns besides the log row: the watchdog event and the
    state to send (see ``StateMsg``), and the desired position and velocity [m, m/s]."""

    event: int
    q: Vec2
    dq: Vec2
    x: Vec2
    dx: Vec2
    ddx: Vec2
    f_meas: Vec2
    f_est: Vec2
    xd: Vec2
    dxd: Vec2
    wave: Vec2
    energy: Vec2


def side_params(
    role: Role, params: SideParams, coupling: CouplingParams, path: DesiredPath, controller: str,
    ctrl: ControllerParams, dt: float, substeps: int = 1,
) -> tuple[SideK, SideState]:  # fmt: skip
    """Validate and pack one side, and its initial state."""
    err = force_source_error(coupling, controller)
    if err:
        raise ValueError(err)
    plant = plant_params(params.arm, params.disturbance, params.water, substeps)
    pd = (coupling.pd_stiffness, coupling.pd_damping) if coupling.architecture == "pd-damping" else None
    ck, cs = controller_params(controller, params.nominal, ctrl, dt, pd)
    k = SideK(role == "master", plant, ck, params.safety.k, coupling_params(coupling, path.k, dt), dt)
    s = np.zeros(SIDE_STATE)
    s[Y : Y + 2], s[Y + 2 : Y + 4] = params.q0, params.dq0
    s[Q_HOLD : Q_HOLD + 2] = params.q0
    s[COUPLING : COUPLING + COUPLING_STATE] = coupling_state(forward_kinematics(params.arm.k, params.q0))
    s[TRIG_Q] = s[TRIG_Q + 1] = math.nan  # no control tick yet: an advance computes its own trig
    return k, SideState(s, cs)


# Compiled once for the live tick and the offline loop alike, and inlined as machine code:
# inlined by numba (``inline=True``), its body (every controller and coupling) was compiled
# again into each caller, ~30 s and ~0.9 GB more for the offline loop on a 2-core machine;
# merely called, it cost that loop ~30 % of its run time (the call passes the side's
# parameter tuples by value).
@kernel(machine_inline=True)
def side_control(
    k: SideK, st: SideState, t: float, has_remote: bool, r: Remote, r_t: float, arrived: float, log: np.ndarray,
    trace: np.ndarray,
) -> TickOut:  # fmt: skip
    """Run the controller at time ``t`` [s] against the newest remote state.

    ``r``: the other side's state sent at ``r_t`` [s] and arrived at ``arrived``
    [s]; ignored unless ``has_remote``. The watchdog trips when nothing newer
    arrived for ``safety.watchdog_s``. Writes one row of METRIC_COLUMNS into ``log``
    (METRIC_WIDTH,) and one of TRACE_COLUMNS into ``trace`` (TRACE_WIDTH,).
    """
    s = st.s
    s[T] = t
    q, dq = (s[Y], s[Y + 1]), (s[Y + 2], s[Y + 3])
    event = watchdog_update(k.safety.watchdog_s, s[WATCHDOG:], t, has_remote, arrived)
    safe = s[WATCHDOG + TRIPPED] != 0.0
    if event == TRIPPED_EVENT:
        s[Q_HOLD], s[Q_HOLD + 1] = q
    if safe:
        has_remote = False  # never act on, or reflect, a stale state
    if not has_remote:
        r = no_remote()
    pk = k.plant
    sc = trig(q)
    s[TRIG], s[TRIG + 1], s[TRIG + 2], s[TRIG + 3] = sc
    s[TRIG_Q], s[TRIG_Q + 1] = q
    true = terms_trig(pk.dyn, q, dq, sc)  # what the sensors see, from the true plant
    if k.master:
        c = master_coupling(k.coupling, s[COUPLING : COUPLING + COUPLING_STATE], t, has_remote, r, q, true.x, true.dx)
    else:
        c = slave_coupling(k.coupling, s[COUPLING : COUPLING + COUPLING_STATE], t, has_remote, r, q, true.x, true.dx)
    xd, dxd, f_known, f_meas, f_coupling = c.xd, c.dxd, c.f_known, c.f_meas, c.f_coupling
    z = (q[0], q[1], c.z[0], c.z[1])
    out, nom = control_update(k.ctrl, st.ctrl, q, dq, xd, dxd, c.ddxd, f_known, z, c.q_ref, sc)
    tau_cmd = out.tau
    if safe and not k.master:
        tau_cmd = hold_torque(k.safety, q, dq, (s[Q_HOLD], s[Q_HOLD + 1]), nom.G)
    tau, n_dq, n_tau = limit(k.safety, tau_cmd, dq)
    s[DQ_LIMITED] += n_dq
    s[TAU_CLIPPED] += n_tau
    if tau[0] != out.tau[0] or tau[1] != out.tau[1]:
        control_applied(k.ctrl, st.ctrl, tau, nom.J, f_known)  # the DOB must see what was really applied

    # x, dx, and ddx of the true plant under this torque and the force really acting on it.
    u = generalized_force(pk, t, true, tau, c.f_ext)
    s[U], s[U + 1] = u
    ddq = acceleration(pk, t, true, dq, u)
    x, dx, j = true.x, true.dx, true.J
    ddx = task_acceleration(j, true.dJ, dq, ddq)
    jtf = transpose_times(nom.J, f_known)
    m, cdq, g = nom.M, nom.Cdq, nom.G
    # What a DOB on the nominal model should see: d, any force it does not know, and every model error [N m].
    d_true = (
        m[0] * ddq[0] + m[1] * ddq[1] + cdq[0] + g[0] - tau[0] - jtf[0],
        m[2] * ddq[0] + m[3] * ddq[1] + cdq[1] + g[1] - tau[1] - jtf[1],
    )
    f_est = _solve_transposed(j, out.d_hat)
    d_ext = disturbance(pk, t)
    put2(log, L_X, x)
    put2(log, L_DX, dx)
    put2(log, L_TAU, tau)
    put2(log, L_F_EXT, f_known)
    put2(log, L_F_MEAS, f_meas)
    put2(log, L_F_COUPLING, f_coupling)
    put2(log, L_D_HAT, out.d_hat)
    put2(log, L_D_TRUE, d_true)
    log[L_W_NORM] = out.w_norm
    put2(trace, T_Q, q)
    put2(trace, T_DQ, dq)
    put2(trace, T_DDX, ddx)
    put2(trace, T_D_EXT, d_ext)
    put2(trace, T_F_COMP, out.f_comp)
    trace[T_REMOTE_AGE] = t - r_t if has_remote else math.nan
    trace[T_SAFE] = 1.0 if safe else 0.0
    trace[T_LIMITED] = float(n_dq + n_tau)
    put2(trace, T_WAVE, c.wave)
    put2(trace, T_ENERGY, c.energy)
    trace[T_PC] = c.pc
    return TickOut(event, q, dq, x, dx, ddx, f_meas, f_est, xd, dxd, c.wave, c.energy)


@kernel
def side_advance(k: SideK, st: SideState) -> None:
    """Integrate the plant over one period with the last tick's inputs held."""
    s = st.s
    y = (s[Y], s[Y + 1], s[Y + 2], s[Y + 3])
    if s[TRIG_Q] == y[0] and s[TRIG_Q + 1] == y[1]:  # the control tick's trig is this state's
        sc = (s[TRIG], s[TRIG + 1], s[TRIG + 2], s[TRIG + 3])
    else:  # a missed period: the plant moved on since
        sc = trig((y[0], y[1]))
    y = plant_step_trig(k.plant, s[T], y, sc, (s[U], s[U + 1]), k.dt)
    s[Y], s[Y + 1], s[Y + 2], s[Y + 3] = y
    s[T] += k.dt


@kernel
def side_advance_lanes(k: SideK, s: np.ndarray, t: float, live: np.ndarray, ys: np.ndarray, us: np.ndarray) -> None:
    """``side_advance`` of B runs of one side at once, after their control ticks at ``t`` [s]:
    ``s`` (B, SIDE_STATE) their state vectors, one row a run; only the runs with ``live[b]``
    are advanced. ``ys`` (4, B) and ``us`` (2, B) are scratch. Each run gets ``side_advance``'s bits."""
    n = s.shape[0]
    for b in range(n):
        ys[0, b], ys[1, b], ys[2, b], ys[3, b] = s[b, Y], s[b, Y + 1], s[b, Y + 2], s[b, Y + 3]
        us[0, b], us[1, b] = s[b, U], s[b, U + 1]
    plant_step_lanes(k.plant, t, ys, us, live, k.dt, n)
    for b in range(n):
        if live[b]:
            s[b, Y], s[b, Y + 1], s[b, Y + 2], s[b, Y + 3] = ys[0, b], ys[1, b], ys[2, b], ys[3, b]
            s[b, T] += k.dt


@kernel
def side_hold(k: SideK, st: SideState) -> None:
    """A missed period (real-time overrun): the plant moves on under the held torque
    and the controller is told, so its filters span the right time."""
    side_advance(k, st)
    control_hold(k.ctrl, st.ctrl, 1)


@kernel(inline=True)
def remote_fields(f: np.ndarray) -> Remote:
    """The coupling's view of a packet's fields (N_FIELDS,): send time [s], then q, dq, x,
    dx, ddx, f_meas, f_est, wave, energy (``common.net.codec``)."""
    return Remote(get2(f, F_Q), get2(f, F_X), get2(f, F_DX), get2(f, F_DDX), get2(f, F_F_MEAS), get2(f, F_F_EST),
                  get2(f, F_WAVE), get2(f, F_ENERGY))  # fmt: skip


@kernel(inline=True)
def write_fields(f: np.ndarray, t: float, o: TickOut) -> None:
    """A packet's fields (N_FIELDS,) of the state ``o`` sent at ``t`` [s]: the inverse of
    ``remote_fields`` (which reads the fields the couplings use)."""
    f[F_T] = t
    put2(f, F_Q, o.q)
    put2(f, F_DQ, o.dq)
    put2(f, F_X, o.x)
    put2(f, F_DX, o.dx)
    put2(f, F_DDX, o.ddx)
    put2(f, F_F_MEAS, o.f_meas)
    put2(f, F_F_EST, o.f_est)
    put2(f, F_WAVE, o.wave)
    put2(f, F_ENERGY, o.energy)


@kernel
def side_step(
    k: SideK, st: SideState, t: float, has_remote: bool, f: np.ndarray, arrived: float, row: np.ndarray,
    tx: np.ndarray, max_joint_speed: float, max_task_error: float,
) -> tuple[int, int]:  # fmt: skip
    """One period of a real-time side: ``side_control`` at ``t`` [s] against the remote
    packet's fields ``f`` (N_FIELDS,; ignored unless ``has_remote``), arrived at ``arrived``
    [s]; the row (ROW_WIDTH,) into ``row``; the state to send into ``tx`` (N_FIELDS,, the
    packet's fields); ``side_advance``; then ``divergence_code`` of the advanced state.
    Returns (watchdog event, divergence code)."""
    r = remote_fields(f) if has_remote else no_remote()
    log, trace = log_views(row)
    o = side_control(k, st, t, has_remote, r, f[F_T] if has_remote else 0.0, arrived, log, trace)
    put2(row, R_XD, o.xd)
    put2(row, R_DXD, o.dxd)
    write_fields(tx, t, o)
    side_advance(k, st)
    return o.event, divergence_code(st.s[Y : Y + 4], o.x, o.xd, max_joint_speed, max_task_error)


@kernel(inline=True)
def divergence_code(y: np.ndarray, x: Vec2, xd: Vec2, max_joint_speed: float, max_task_error: float) -> int:
    """0, or why a side with state ``y`` (4,) must stop (see DIVERGED); ``x``, ``xd``
    at the last tick [m]. Comparisons are False for NaN, hence the negated forms."""
    if not (abs(y[2]) <= max_joint_speed and abs(y[3]) <= max_joint_speed):
        for i in range(4):
            if not math.isfinite(y[i]):
                return 1
        return 2
    if not math.isfinite(y[0] + y[1]):
        return 1
    if not (x[0] - xd[0]) ** 2 + (x[1] - xd[1]) ** 2 <= max_task_error * max_task_error:
        return 3
    return 0


def safety_of(s: np.ndarray, dt: float) -> dict[str, object]:
    """Watchdog trips, time spent tripped [s], joint-ticks speed-limited and torque-clipped, of a
    side's state vector ``s`` (SIDE_STATE,), period ``dt`` [s]."""
    w = s[WATCHDOG:]
    return {"watchdog_trips": int(w[TRIPS]), "watchdog_tripped_s": int(w[TRIPPED_TICKS]) * dt,
            "dq_limited": int(s[DQ_LIMITED]), "tau_clipped": int(s[TAU_CLIPPED])}  # fmt: skip


DIVERGED = (None, "state is not finite", "joint speed above {speed} rad/s", "task error above {error} m")


def divergence_reason(role: str, code: int, max_joint_speed: float, max_task_error: float) -> str | None:
    """The message of a ``divergence_code``, naming the side."""
    if code == 0:
        return None
    return f"{role} " + DIVERGED[code].format(speed=max_joint_speed, error=max_task_error)  # type: ignore[union-attr]


@kernel(inline=True)
def _solve_transposed(j: Mat2, v: Vec2) -> Vec2:
    """J^-T v (0 at a singularity): a joint disturbance as a task-space force [N]."""
    det = j[0] * j[3] - j[1] * j[2]
    if abs(det) < 1e-9:
        return (0.0, 0.0)
    # J^T = [[j0, j2], [j1, j3]]
    return ((j[3] * v[0] - j[2] * v[1]) / det, (j[0] * v[1] - j[1] * v[0]) / det)
