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
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

from common.arm import ArmParams, ArmTerms, Mat2, Vec2, mat_times, terms, transpose_times
from common.dob import DisturbanceObserver, DobParams
from common.fuzzy import AdaptiveBasis, AdaptiveParams, Vec4
from common.impedance import IdealResponse, ImpedanceParams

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


def _solve_damped(a: Mat2, b: Vec2, eps: float = 1e-4) -> Vec2:
    """A^-1 b, or a damped least-squares solution near a singularity."""
    det = a[0] * a[3] - a[1] * a[2]
    if abs(det) > eps:
        return ((a[3] * b[0] - a[1] * b[1]) / det, (a[0] * b[1] - a[2] * b[0]) / det)
    lam2 = eps
    # A^T (A A^T + lam2 I)^-1 b
    aat = (a[0] * a[0] + a[1] * a[1] + lam2, a[0] * a[2] + a[1] * a[3], 0.0, a[2] * a[2] + a[3] * a[3] + lam2)
    aat = (aat[0], aat[1], aat[1], aat[3])
    d2 = aat[0] * aat[3] - aat[1] * aat[2]
    y = ((aat[3] * b[0] - aat[1] * b[1]) / d2, (aat[0] * b[1] - aat[2] * b[0]) / d2)
    return transpose_times(a, y)


class ImpedanceController:
    """The impedance law of SPEC 4 with the compensator that ``name`` selects."""

    def __init__(self, name: str, nominal: ArmParams, params: ControllerParams, dt: float) -> None:
        if name not in CONTROLLERS:
            raise ValueError(f"controller: must be one of {', '.join(CONTROLLERS)}, got {name!r}")
        self.name = name
        self.nominal = nominal
        self.imp = params.impedance
        self.dt = dt
        self.pid_params = params.pid
        self.net: AdaptiveBasis | None = None
        if name in ("anfis-dob", "anfis"):
            self.net = AdaptiveBasis(params.anfis, params.impedance, dt, normalized=True)
        elif name == "rbf":
            self.net = AdaptiveBasis(params.rbf, params.impedance, dt, normalized=False)
        self.dob = DisturbanceObserver(params.dob, dt) if name in ("anfis-dob", "dob") else None
        self._ideal: IdealResponse | None = None  # PID reference, started at the first tick
        self._integral = [0.0, 0.0]
        self.last_terms: ArmTerms | None = None  # nominal-model terms of the last tick
        self._last_f: Vec2 = (0.0, 0.0)

    def update(self, q: Vec2, dq: Vec2, xd: Vec2, dxd: Vec2, ddxd: Vec2, f_ext: Vec2, z: Vec4) -> ControlOutput:
        """One control tick.

        q, dq: measured joint state (2,) [rad, rad/s]; xd, dxd, ddxd: desired
        task path (2,) [m, m/s, m/s^2]; f_ext: the task force in the impedance
        balance (2,) [N] (master f_h + F_s_hat, slave f_e); z: ANFIS input (4,).
        """
        k = terms(self.nominal, q, dq)
        self.last_terms = k
        x, dx, j, m, cdq, g = k.x, k.dx, k.J, k.M, k.Cdq, k.G
        e = (x[0] - xd[0], x[1] - xd[1])
        de = (dx[0] - dxd[0], dx[1] - dxd[1])
        cmd = self.imp.command(e, de, f_ext)
        djdq = mat_times(k.dJ, dq)
        ddq = _solve_damped(j, (ddxd[0] + cmd[0] - djdq[0], ddxd[1] + cmd[1] - djdq[1]))
        jtf = transpose_times(j, f_ext)
        t0 = m[0] * ddq[0] + m[1] * ddq[1] + cdq[0] + g[0] - jtf[0]
        t1 = m[2] * ddq[0] + m[3] * ddq[1] + cdq[1] + g[1] - jtf[1]

        f_comp: Vec2 = (0.0, 0.0)
        w_norm = 0.0
        if self.net is not None:
            f_comp = self.net.output(z)
            self.net.adapt(e, de)
            w_norm = self.net.weight_norm()
        elif self.name == "pid":
            f_comp = self._pid(e, de, f_ext)
        if f_comp[0] != 0.0 or f_comp[1] != 0.0:
            jtc = transpose_times(j, f_comp)
            t0 -= jtc[0]
            t1 -= jtc[1]
        d_hat: Vec2 = (0.0, 0.0)
        if self.dob is not None:
            d_hat = self.dob.estimate(k, dq)
            t0 -= d_hat[0]
            t1 -= d_hat[1]
        tau = (t0, t1)
        self._last_f = f_ext
        if self.dob is not None:
            self.dob.applied(tau, j, f_ext)
        return ControlOutput(tau, d_hat, f_comp, w_norm)

    def applied(self, tau: Vec2, jac: Mat2, f_ext: Vec2) -> None:
        """The torque really applied this tick, when limits or a safe state changed it [N m]."""
        if self.dob is not None:
            self.dob.applied(tau, jac, f_ext)

    def hold(self, periods: int) -> None:
        """``periods`` control periods passed with the last torque held and no update."""
        if self.dob is not None:
            self.dob.hold(periods)
        if self._ideal is not None:
            for _ in range(periods):
                self._ideal.step(self._last_f)

    def _pid(self, e: Vec2, de: Vec2, f_ext: Vec2) -> Vec2:
        """PID force on the impedance error e - e_ideal [N]."""
        if self._ideal is None:
            self._ideal = IdealResponse(self.imp, self.dt, e, de)
        ideal = self._ideal
        p = self.pid_params
        out = [0.0, 0.0]
        lim = p.integral_limit
        for i in range(2):
            err = e[i] - ideal.e[i]
            derr = de[i] - ideal.de[i]
            self._integral[i] = min(lim, max(-lim, self._integral[i] + err * self.dt))
            out[i] = p.kp[i] * err + p.ki[i] * self._integral[i] + p.kd[i] * derr
        ideal.step(f_ext)
        return (out[0], out[1])
