"""Momentum-based disturbance observer with the paper's Q-filters (eqs. 8-10).

With momentum p = M_hat dq and dM/dt = C + C^T, the nominal model says
dp/dt = tau + J^T f_ext + C_hat^T dq - G_hat + d, so the lumped disturbance
(external d plus every model error) is estimated without an acceleration::

    d_hat = sQ[p] - Q[tau + J^T f_ext + C_hat^T dq - G_hat]      (SPEC 4.5)

per joint, with Q1(s) = 1/((0.005 s + 1)(0.001 s + 1)) on joint 1 and
Q2(s) = 1/((0.003 s + 1)(0.002 s + 1)) on joint 2. Q is discretized with
``scipy.signal.cont2discrete`` (Tustin by default) and sQ is realized as
Q * (1 - z^-1)/dt, i.e. Q applied to the momentum's backward difference,
which is exactly the mean of dp/dt over the last period. The held input over
that period is the applied tau + J^T f_ext; the state-dependent terms are
averaged over its two ends (trapezoid), so a constant d is recovered exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

from scipy.signal import cont2discrete

from common.arm import ArmTerms, Vec2, transpose_times

METHODS = ("bilinear", "zoh", "foh", "backward_diff", "euler")


@dataclass(frozen=True)
class DobParams:
    """Q-filter time constants per joint, each (2,) [s], and the discretization."""

    q1_tau: tuple[float, float] = (0.005, 0.001)
    q2_tau: tuple[float, float] = (0.003, 0.002)
    method: str = "bilinear"

    def __post_init__(self) -> None:
        for name in ("q1_tau", "q2_tau"):
            if not all(v > 0.0 for v in getattr(self, name)):
                raise ValueError(f"{name}: time constants must be > 0, got {list(getattr(self, name))!r}")
        if self.method not in METHODS:
            raise ValueError(f"method: must be one of {', '.join(METHODS)}, got {self.method!r}")


class Biquad:
    """2nd-order IIR section, direct form II transposed, with unit DC gain."""

    def __init__(self, taus: tuple[float, float], dt: float, method: str) -> None:
        ta, tb = taus
        num, den, _ = cont2discrete(([1.0], [ta * tb, ta + tb, 1.0]), dt, method=method)
        b = [float(v) for v in num.ravel()][-3:]
        b = [0.0] * (3 - len(b)) + b
        a = [float(v) for v in den.ravel()]
        self.b = tuple(v / a[0] for v in b)
        self.a = (a[1] / a[0], a[2] / a[0])
        self.z1 = 0.0
        self.z2 = 0.0

    def __call__(self, x: float) -> float:
        b, a = self.b, self.a
        y = b[0] * x + self.z1
        self.z1 = b[1] * x - a[0] * y + self.z2
        self.z2 = b[2] * x - a[1] * y
        return y


class DisturbanceObserver:
    """Estimates the lumped joint disturbance [N m] of one arm on its nominal model."""

    def __init__(self, params: DobParams, dt: float) -> None:
        self.dt = dt
        self._q = (Biquad(params.q1_tau, dt, params.method), Biquad(params.q2_tau, dt, params.method))
        self._p_prev: Vec2 | None = None
        self._s_prev: Vec2 = (0.0, 0.0)
        self._u_applied: Vec2 = (0.0, 0.0)
        self.d_hat: Vec2 = (0.0, 0.0)
        self._periods = 1  # control periods since the last estimate

    def estimate(self, k: ArmTerms, dq: Vec2) -> Vec2:
        """Update and return d_hat, (2,) [N m], from the nominal-model terms ``k``
        at the sampled state and the sampled ``dq`` [rad/s]."""
        m, ct, g = k.M, k.CTdq, k.G
        p = (m[0] * dq[0] + m[1] * dq[1], m[2] * dq[0] + m[3] * dq[1])
        s = (ct[0] - g[0], ct[1] - g[1])
        if self._p_prev is not None:
            pp, sp, u = self._p_prev, self._s_prev, self._u_applied
            span = self._periods * self.dt
            w0 = (p[0] - pp[0]) / span - u[0] - 0.5 * (s[0] + sp[0])
            w1 = (p[1] - pp[1]) / span - u[1] - 0.5 * (s[1] + sp[1])
            for _ in range(self._periods):  # the filters advance one sample per period
                self.d_hat = (self._q[0](w0), self._q[1](w1))
        self._p_prev, self._s_prev = p, s
        self._periods = 1
        return self.d_hat

    def hold(self, periods: int) -> None:
        """``periods`` periods passed without an estimate (the torque was held)."""
        self._periods += periods

    def applied(self, tau: Vec2, jac: tuple[float, float, float, float], f_ext: Vec2) -> None:
        """Record the generalized force held over the coming period: tau + J^T f_ext."""
        jt = transpose_times(jac, f_ext)
        self._u_applied = (tau[0] + jt[0], tau[1] + jt[1])
