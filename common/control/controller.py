"""Bilateral impedance controllers with one interface (SPEC section 4).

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
from typing import NamedTuple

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
    IdealK,
    Impedance,
    ImpedanceParams,
    ideal_coefficients,
    ideal_step,
    impedance_command,
)
from common.jit import kernel
from common.layout import Layout
from common.model.arm import Arm, ArmParams, ArmTerms, Mat2, Trig, Vec2, mat_times, terms_trig, transpose_times, trig

CONTROLLERS = ("anfis-dob", "anfis", "dob", "rbf", "pid", "nominal")


@dataclass(frozen=True)
class PidParams:
    """Task-space PID on the impedance error: gains (2,) [N/m, N/(m s), N s/m]."""

    kp: tuple[float, float] = (200.0, 200.0)
    ki: tuple[float, float] = (500.0, 500.0)
    kd: tuple[float, float] = (20.0, 20.0)
    integral_limit: float = 0.1

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "kd"):
            if not all(v >= 0.0 for v in getattr(self, name)):
                raise ValueError(f"{name}: gains must be >= 0, got {list(getattr(self, name))!r}")
        if not self.integral_limit > 0.0:
            raise ValueError(f"integral_limit: must be > 0 [m s], got {self.integral_limit!r}")


@dataclass(frozen=True)
class ControllerParams:
    """Everything a side's controller is built from."""

    impedance: ImpedanceParams
    anfis: AdaptiveParams
    rbf: AdaptiveParams
    dob: DobParams
    pid: PidParams


class ControlOutput(NamedTuple):
    """One tick's command and diagnostics."""

    tau: Vec2  # joint torque [N m]
    d_hat: Vec2  # DOB estimate [N m] (zeros without a DOB)
    f_comp: Vec2  # task-space compensation force F_nn or F_pid [N]
    w_norm: float  # |W|_F of the adaptive network [N] (0 without one)


class PidK(NamedTuple):
    """PID gains (2,) each, the integral's limit [m s], dt [s] and the ideal response's coefficients."""

    kp: Vec2
    ki: Vec2
    kd: Vec2
    integral_limit: float
    dt: float
    ideal: IdealK


class CtrlK(NamedTuple):
    """The kernel view of one controller: the nominal model, the impedance, and which compensators."""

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
    """The controller's memory: network rules, observer state, and ``pid`` (see its layout)."""

    net: BasisState
    dob: np.ndarray
    pid: np.ndarray


# Layout of CtrlState.pid: the PID's ideal response (started at the first tick) and
# integral, and the last task force f_ext [N] (held over a missed period).
PID = Layout(("has_ideal", 1), ("ideal_e", 2), ("ideal_de", 2), ("integral", 2), ("last_f", 2))
HAS_IDEAL, IDEAL_E, IDEAL_DE, INTEGRAL, LAST_F = PID.at("has_ideal", "ideal_e", "ideal_de", "integral", "last_f")
PID_STATE = PID.width


def controller_params(
    name: str, nominal: ArmParams, params: ControllerParams, dt: float, pd: tuple[float, float] | None = None
) -> tuple[CtrlK, CtrlState]:
    """Validate ``name`` and pack the controller's parameters and initial state; ``pd``:
    (stiffness [N m/rad], damping [N m s/rad]) of the pd-damping law, else the impedance law."""
    if name not in CONTROLLERS:
        raise ValueError(f"controller: must be one of {', '.join(CONTROLLERS)}, got {name!r}")
    net_params = params.rbf if name == "rbf" else params.anfis
    has_net = name in ("anfis-dob", "anfis", "rbf")
    p = params.pid
    pid = PidK(p.kp, p.ki, p.kd, p.integral_limit, dt, ideal_coefficients(params.impedance, dt))
    kp, b = pd if pd is not None else (0.0, 0.0)
    k = CtrlK(nominal.k, params.impedance.k, has_net, basis_params(net_params, params.impedance, dt, name != "rbf"),
              name in ("anfis-dob", "dob"), dob_params(params.dob, dt), name == "pid", pid, pd is not None,
              (kp, kp), (b, b))  # fmt: skip
    st = CtrlState(
        basis_state(net_params if has_net else AdaptiveParams(max_rules=1)), dob_state(), np.zeros(PID_STATE)
    )
    return k, st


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
def _clamp(v: float, lim: float) -> float:
    """min(lim, max(-lim, v)) with Python's semantics (NaN gives -lim)."""
    m = v if v > -lim else -lim
    return m if m < lim else lim


@kernel(inline=True)
def _pid(k: PidK, s: np.ndarray, e: Vec2, de: Vec2, f_ext: Vec2) -> Vec2:
    """PID force on the impedance error e - e_ideal [N]."""
    if s[HAS_IDEAL] == 0.0:
        s[IDEAL_E], s[IDEAL_E + 1], s[IDEAL_DE], s[IDEAL_DE + 1] = e[0], e[1], de[0], de[1]
        s[HAS_IDEAL] = 1.0
    lim = k.integral_limit
    err0, err1 = e[0] - s[IDEAL_E], e[1] - s[IDEAL_E + 1]
    derr0, derr1 = de[0] - s[IDEAL_DE], de[1] - s[IDEAL_DE + 1]
    s[INTEGRAL] = _clamp(s[INTEGRAL] + err0 * k.dt, lim)
    s[INTEGRAL + 1] = _clamp(s[INTEGRAL + 1] + err1 * k.dt, lim)
    out = (k.kp[0] * err0 + k.ki[0] * s[INTEGRAL] + k.kd[0] * derr0,
           k.kp[1] * err1 + k.ki[1] * s[INTEGRAL + 1] + k.kd[1] * derr1)  # fmt: skip
    _ideal_step(k, s, f_ext)
    return out


@kernel(inline=True)
def _ideal_step(k: PidK, s: np.ndarray, f: Vec2) -> None:
    ie, ide = ideal_step(k.ideal, (s[IDEAL_E], s[IDEAL_E + 1]), (s[IDEAL_DE], s[IDEAL_DE + 1]), f)
    s[IDEAL_E], s[IDEAL_E + 1], s[IDEAL_DE], s[IDEAL_DE + 1] = ie[0], ie[1], ide[0], ide[1]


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
    elif k.is_pid:
        f_comp = _pid(k.pid, st.pid, e, de, f_ext)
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
    st.pid[LAST_F], st.pid[LAST_F + 1] = f_ext[0], f_ext[1]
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
    if st.pid[HAS_IDEAL] != 0.0:
        for _ in range(periods):
            _ideal_step(k.pid, st.pid, (st.pid[LAST_F], st.pid[LAST_F + 1]))


class ImpedanceController:
    """The impedance law of SPEC 4 with the compensator that ``name`` selects."""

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
