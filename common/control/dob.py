"""Momentum-based disturbance observer with the paper's Q-filters (eqs. 8-10).

With momentum p = M_hat dq and dM/dt = C + C^T, the nominal model says
dp/dt = tau + J^T f_ext + C_hat^T dq - G_hat + d, so the lumped disturbance
(external d plus every model error) is estimated without an acceleration::

    d_hat = sQ[p] - Q[tau + J^T f_ext + C_hat^T dq - G_hat]      (paper eqs. 8-10, momentum form)

per joint, with Q1(s) = 1/((0.005 s + 1)(0.001 s + 1)) on joint 1 and
Q2(s) = 1/((0.003 s + 1)(0.002 s + 1)) on joint 2. Q is discretized with
``scipy.signal.cont2discrete``'s algorithm (``common.control.discrete``; Tustin by default) and sQ is
realized as
Q * (1 - z^-1)/dt, i.e. Q applied to the momentum's backward difference,
which is exactly the mean of dp/dt over the last period. The held input over
that period is the applied tau + J^T f_ext; the state-dependent terms are
averaged over its two ends (trapezoid), so a constant d is recovered exactly.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import NamedTuple

import numpy as np

from common.control.discrete import METHODS, tf_discretize
from common.jit import kernel
from common.layout import Layout
from common.model.arm import ArmTerms, Mat2, Vec2, transpose_times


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


class BiquadK(NamedTuple):
    """Normalized coefficients b (3,) and a = (a1, a2) of one section."""

    b: tuple[float, float, float]
    a: Vec2


@lru_cache(maxsize=64)
def biquad_params(taus: tuple[float, float], dt: float, method: str) -> BiquadK:
    """Discretize 1/((ta s + 1)(tb s + 1)) at ``dt`` [s]: unit DC gain (cached)."""
    ta, tb = taus
    num, den = tf_discretize([1.0], [ta * tb, ta + tb, 1.0], dt, method)
    b = [float(v) for v in num.ravel()][-3:]
    b = [0.0] * (3 - len(b)) + b
    a = [float(v) for v in den.ravel()]
    return BiquadK((b[0] / a[0], b[1] / a[0], b[2] / a[0]), (a[1] / a[0], a[2] / a[0]))


@kernel(inline=True)
def biquad(f: BiquadK, z: np.ndarray, i: int, x: float) -> float:
    """One sample of the section whose state (z1, z2) is ``z[i], z[i + 1]``
    (direct form II transposed)."""
    b, a = f.b, f.a
    y = b[0] * x + z[i]
    z[i] = b[1] * x - a[0] * y + z[i + 1]
    z[i + 1] = b[2] * x - a[1] * y
    return y


class Biquad:
    """2nd-order IIR section, direct form II transposed, with unit DC gain."""

    def __init__(self, taus: tuple[float, float], dt: float, method: str) -> None:
        self.k = biquad_params(taus, dt, method)
        self.z = np.zeros(2)

    def __call__(self, x: float) -> float:
        return biquad(self.k, self.z, 0, x)


class DobK(NamedTuple):
    """The observer's two Q-filters and the control period dt [s]."""

    q1: BiquadK
    q2: BiquadK
    dt: float


def dob_params(params: DobParams, dt: float) -> DobK:
    return DobK(biquad_params(params.q1_tau, dt, params.method), biquad_params(params.q2_tau, dt, params.method), dt)


# Layout of the observer's state vector (float64).
# The filters' (z1, z2), joint 1 then joint 2; the momentum at the last estimate [kg m^2/s];
# 1.0 once an estimate was made; C^T dq - G at the last estimate [N m]; tau + J^T f_ext held
# over the period [N m]; the estimate [N m]; control periods since the last estimate.
DOB = Layout(("z", 4), ("p_prev", 2), ("has_prev", 1), ("s_prev", 2), ("u_applied", 2), ("d_hat", 2), ("periods", 1))
Z, P_PREV, HAS_PREV, S_PREV, U_APPLIED, D_HAT, PERIODS = DOB.at(
    "z", "p_prev", "has_prev", "s_prev", "u_applied", "d_hat", "periods")  # fmt: skip
DOB_STATE = DOB.width


def dob_state() -> np.ndarray:
    s = np.zeros(DOB_STATE)
    s[PERIODS] = 1.0
    return s


@kernel(inline=True)
def dob_estimate(k: DobK, s: np.ndarray, t: ArmTerms, dq: Vec2) -> Vec2:
    """Update and return d_hat, (2,) [N m], from the nominal-model terms ``t``
    at the sampled state and the sampled ``dq`` [rad/s]."""
    m, ct, g = t.M, t.CTdq, t.G
    p0, p1 = m[0] * dq[0] + m[1] * dq[1], m[2] * dq[0] + m[3] * dq[1]
    s0, s1 = ct[0] - g[0], ct[1] - g[1]
    if s[HAS_PREV] != 0.0:
        periods = int(s[PERIODS])
        span = periods * k.dt
        w0 = (p0 - s[P_PREV]) / span - s[U_APPLIED] - 0.5 * (s0 + s[S_PREV])
        w1 = (p1 - s[P_PREV + 1]) / span - s[U_APPLIED + 1] - 0.5 * (s1 + s[S_PREV + 1])
        for _ in range(periods):  # the filters advance one sample per period
            s[D_HAT] = biquad(k.q1, s, Z, w0)
            s[D_HAT + 1] = biquad(k.q2, s, Z + 2, w1)
    s[P_PREV], s[P_PREV + 1], s[HAS_PREV] = p0, p1, 1.0
    s[S_PREV], s[S_PREV + 1] = s0, s1
    s[PERIODS] = 1.0
    return (s[D_HAT], s[D_HAT + 1])


@kernel
def dob_hold(s: np.ndarray, periods: int) -> None:
    """``periods`` periods passed without an estimate (the torque was held)."""
    s[PERIODS] += periods


@kernel(inline=True)
def dob_applied(s: np.ndarray, tau: Vec2, jac: Mat2, f_ext: Vec2) -> None:
    """Record the generalized force held over the coming period: tau + J^T f_ext [N m]."""
    jt = transpose_times(jac, f_ext)
    s[U_APPLIED], s[U_APPLIED + 1] = tau[0] + jt[0], tau[1] + jt[1]
