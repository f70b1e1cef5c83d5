"""Bilateral impedance controllers with one interface (docs/model.md: the controllers).

Every controller is the same computed-torque impedance law on the *nominal*
model plus a compensator; they differ only in the compensator:

=============  =========================================================
``anfis-dob``  ANFIS force  -J^T F_nn  and disturbance observer  -d_hat
``anfis``      ANFIS only (ablation)
``dob``        disturbance observer only (ablation)
``rbf``        unnormalized RBF network, same adaptive law (baseline)
``pid``        PID on the impedance error x - x_ideal (baseline)
``nominal``    no compensation (reference for the ablations)
=============  =========================================================

The law, with e = x - x_d::

    a_x     = ddx_d + H^-1 (f_ext - B de - K e)
    ddq_cmd = J^-1 (a_x - dJ dq)
    tau     = M_hat ddq_cmd + C_hat dq + G_hat - J^T f_ext - J^T F_comp - d_hat

The law and its parts are kernels (``common.jit``) on ``CtrlK`` parameters and
a ``CtrlState`` of arrays; ``ImpedanceController`` is a handle on both.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, NamedTuple

import numpy as np

from common.control.dob import DobK, DobParams, dob_applied, dob_estimate, dob_hold, dob_params, dob_state
from common.control.fuzzy import (
    AdaptiveParams,
    BasisK,
    BasisState,
    Vec4,
    basis_adapt,
    basis_output,
    basis_params,
    basis_state,
)
from common.control.impedance import (
    Impedance,
    ImpedanceParams,
    impedance_command,
)
from common.control.pid import PidK, PidParams, pid_applied, pid_force, pid_hold, pid_params, pid_state
from common.jit import kernel
from common.model.arm import Arm, ArmParams, ArmTerms, Mat2, Trig, Vec2, mat_times, terms_trig, transpose_times, trig


@dataclass(frozen=True)
class Controller:
    """A controller: the impedance law on the nominal model, plus the compensators it names.

    ``network``: the adaptive network's config section, ``"anfis"`` (normalized rules, the
    paper's) or ``"rbf"`` (unnormalized, the baseline), or None; ``dob``: the disturbance
    observer; ``pid``: the PID on the impedance error (``common.control.pid``)."""

    network: Literal["anfis", "rbf"] | None = None
    dob: bool = False
    pid: bool = False


# Every controller by name, in the order ``teleop sim --controller all`` runs them.
CONTROLLERS: dict[str, Controller] = {
    "anfis-dob": Controller(network="anfis", dob=True),  # the paper's
    "anfis": Controller(network="anfis"),  # ablation
    "dob": Controller(dob=True),  # ablation
    "rbf": Controller(network="rbf"),  # baseline
    "pid": Controller(pid=True),  # baseline
    "nominal": Controller(),  # no compensation: the ablations' reference
}


def controller(name: str) -> Controller:
    """The controller called ``name``; a ValueError naming the known ones otherwise."""
    if name not in CONTROLLERS:
        raise ValueError(f"controller: must be one of {', '.join(CONTROLLERS)}, got {name!r}")
    return CONTROLLERS[name]


@dataclass(frozen=True)
class ControllerParams:
    """What one controller is built from: the target impedance and the parameters of the
    compensators it uses (None for the others; ``Config.controller_params`` fills them)."""

    impedance: ImpedanceParams
    network: AdaptiveParams | None = None
    dob: DobParams | None = None
    pid: PidParams | None = None


class ControlOutput(NamedTuple):
    """One tick's command and diagnostics."""

    tau: Vec2  # joint torque [N m]
    d_hat: Vec2  # DOB estimate [N m] (zeros without a DOB)
    f_comp: Vec2  # task-space compensation force F_nn or F_pid [N]
    w_norm: float  # |W|_F of the adaptive network [N] (0 without one)


class CtrlK(NamedTuple):
    """The kernel view of one controller: the nominal model, the impedance, each compensator's
    slot and whether it is in use. Every controller has every slot, unused ones empty
    (``NO_NETWORK``, ``NO_DOB``, ``NO_PID``): one type for all, so that numba compiles the
    offline loop and the side's tick once, not once per controller."""

    nominal: Arm
    imp: Impedance
    has_net: bool
    net: BasisK
    has_dob: bool
    dob: DobK
    is_pid: bool
    pid: PidK
    pd: bool  # the pd-damping architecture's joint-space law instead of the impedance law
    pd_kp: Vec2  # its stiffness [N m/rad]
    pd_b: Vec2  # its damping [N m s/rad]


class CtrlState(NamedTuple):
    """The controller's memory: network rules, observer state, the PID's (``common.control.pid``)."""

    net: BasisState
    dob: np.ndarray
    pid: np.ndarray


# What fills an unused slot: defaults, never read (the kernels test has_net, has_dob, is_pid).
NO_NETWORK, NO_DOB, NO_PID = AdaptiveParams(max_rules=1), DobParams(), PidParams()


def controller_params(
    name: str, nominal: ArmParams, params: ControllerParams, dt: float, pd: tuple[float, float] | None = None
) -> tuple[CtrlK, CtrlState]:
    """Validate ``name`` and pack the controller's parameters and initial state; ``pd``:
    (stiffness [N m/rad], damping [N m s/rad]) of the pd-damping law, else the impedance law."""
    c = controller(name)
    for what, used, given in (("network", c.network, params.network), ("dob", c.dob, params.dob),
                              ("pid", c.pid, params.pid)):  # fmt: skip
        if bool(used) != (given is not None):
            raise ValueError(f"controller {name!r}: {what} parameters {'missing' if used else 'given, but unused'}")
    imp = params.impedance
    net = params.network or NO_NETWORK
    kp, b = pd if pd is not None else (0.0, 0.0)
    k = CtrlK(nominal.k, imp.k, c.network is not None, basis_params(net, imp, dt, c.network != "rbf"), c.dob,
              dob_params(params.dob or NO_DOB, dt), c.pid, pid_params(params.pid or NO_PID, imp, dt), pd is not None,
              (kp, kp), (b, b))  # fmt: skip
    return k, CtrlState(basis_state(net), dob_state(), pid_state())


@kernel(inline=True)
def _solve_damped(a: Mat2, b: Vec2) -> Vec2:
    """A^-1 b, or a damped least-squares solution near a singularity (|det| <= 1e-4)."""
    eps = 1e-4
    det = a[0] * a[3] - a[1] * a[2]
    if abs(det) > eps:
        return ((a[3] * b[0] - a[1] * b[1]) / det, (a[0] * b[1] - a[2] * b[0]) / det)
    lam2 = eps
    # A^T (A A^T + lam2 I)^-1 b
    s0, s1, s3 = a[0] * a[0] + a[1] * a[1] + lam2, a[0] * a[2] + a[1] * a[3], a[2] * a[2] + a[3] * a[3] + lam2
    d2 = s0 * s3 - s1 * s1
    y = ((s3 * b[0] - s1 * b[1]) / d2, (s0 * b[1] - s1 * b[0]) / d2)
    return transpose_times(a, y)


@kernel(inline=True)
def control_update(
    k: CtrlK, st: CtrlState, q: Vec2, dq: Vec2, xd: Vec2, dxd: Vec2, ddxd: Vec2, f_ext: Vec2, z: Vec4, q_ref: Vec2,
    sc: Trig,
) -> tuple[ControlOutput, ArmTerms]:  # fmt: skip
    """One control tick, and the nominal-model terms it used.

    q, dq: measured joint state (2,) [rad, rad/s]; xd, dxd, ddxd: desired
    task path (2,) [m, m/s, m/s^2]; f_ext: the task force in the impedance
    balance (2,) [N] (master f_h + F_s_hat, slave f_e); z: ANFIS input (4,);
    q_ref: the remote joint position (2,) [rad] the pd-damping law pulls toward
    (tau = G_hat - Kp (q - q_ref) - B dq, Nuno et al.), in place of the impedance law;
    sc: ``common.model.arm.trig(q)``, shared with the caller's own terms.
    """
    t = terms_trig(k.nominal, q, dq, sc)
    x, dx, j, m, cdq, g = t.x, t.dx, t.J, t.M, t.Cdq, t.G
    e = (x[0] - xd[0], x[1] - xd[1])
    de = (dx[0] - dxd[0], dx[1] - dxd[1])
    if k.pd:
        t0 = g[0] - k.pd_kp[0] * (q[0] - q_ref[0]) - k.pd_b[0] * dq[0]
        t1 = g[1] - k.pd_kp[1] * (q[1] - q_ref[1]) - k.pd_b[1] * dq[1]
    else:
        cmd = impedance_command(k.imp, e, de, f_ext)
        djdq = mat_times(t.dJ, dq)
        ddq = _solve_damped(j, (ddxd[0] + cmd[0] - djdq[0], ddxd[1] + cmd[1] - djdq[1]))
        jtf = transpose_times(j, f_ext)
        t0 = m[0] * ddq[0] + m[1] * ddq[1] + cdq[0] + g[0] - jtf[0]
        t1 = m[2] * ddq[0] + m[3] * ddq[1] + cdq[1] + g[1] - jtf[1]

    f_comp = (0.0, 0.0)
    w_norm = 0.0
    if k.has_net:
        f_comp = basis_output(k.net, st.net, z)
        w_norm = basis_adapt(k.net, st.net, e, de)
    if k.is_pid:
        f_pid = pid_force(k.pid, st.pid, e, de, f_ext)
        f_comp = (f_comp[0] + f_pid[0], f_comp[1] + f_pid[1]) if k.has_net else f_pid
    if f_comp[0] != 0.0 or f_comp[1] != 0.0:
        jtc = transpose_times(j, f_comp)
        t0 -= jtc[0]
        t1 -= jtc[1]
    d_hat = (0.0, 0.0)
    if k.has_dob:
        d_hat = dob_estimate(k.dob, st.dob, t, dq)
        t0 -= d_hat[0]
        t1 -= d_hat[1]
    tau = (t0, t1)
    pid_applied(st.pid, f_ext)
    if k.has_dob:
        dob_applied(st.dob, tau, j, f_ext)
    return ControlOutput(tau, d_hat, f_comp, w_norm), t


@kernel(inline=True)
def control_applied(k: CtrlK, st: CtrlState, tau: Vec2, jac: Mat2, f_ext: Vec2) -> None:
    """The torque really applied this tick, when limits or a safe state changed it [N m]."""
    if k.has_dob:
        dob_applied(st.dob, tau, jac, f_ext)


@kernel
def control_hold(k: CtrlK, st: CtrlState, periods: int) -> None:
    """``periods`` control periods passed with the last torque held and no update."""
    if k.has_dob:
        dob_hold(st.dob, periods)
    pid_hold(k.pid, st.pid, periods)


class ImpedanceController:
    """The impedance law with the compensators of the controller ``name``."""

    def __init__(self, name: str, nominal: ArmParams, params: ControllerParams, dt: float) -> None:
        self.k, self.st = controller_params(name, nominal, params, dt)
        self.name = name
        self.last_terms: ArmTerms | None = None  # nominal-model terms of the last tick

    def update(
        self, q: Vec2, dq: Vec2, xd: Vec2, dxd: Vec2, ddxd: Vec2, f_ext: Vec2, z: Vec4, q_ref: Vec2 = (0.0, 0.0)
    ) -> ControlOutput:
        """One control tick (see ``control_update``)."""
        out, self.last_terms = control_update(self.k, self.st, q, dq, xd, dxd, ddxd, f_ext, z, q_ref, trig(q))
        return out

    def applied(self, tau: Vec2, jac: Mat2, f_ext: Vec2) -> None:
        """The torque really applied this tick, when limits or a safe state changed it [N m]."""
        control_applied(self.k, self.st, tau, jac, f_ext)

    def hold(self, periods: int) -> None:
        """``periods`` control periods passed with the last torque held and no update."""
        control_hold(self.k, self.st, periods)
