"""The simulated arm as a plant: rigid-body dynamics plus what acts on it.

Beyond the paper, an arm may be *underwater*, in one of two models:
``point`` (linear + quadratic drag on both point masses against an ocean
current, and buoyancy that cancels a fraction of the weight) or ``morison``
(``common.model.hydro``: strip-theory drag along each link, added mass in the
inertia matrix, buoyancy at each link's centre of buoyancy). The joint-space disturbance ``d(t)`` is the paper's D(s)
(constant [1, 1] N m on the slave) with an optional sinusoid.

Exogenous inputs (actuator torque, J^T f_ext, d) are held over a control
period (zero-order hold, as a real actuator does); hydrodynamic forces depend
on the state and are evaluated at every RK4 stage.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import lru_cache
from typing import Literal, NamedTuple

import numpy as np

from common.checks import non_negative
from common.jit import kernel
from common.model.arm import (
    Arm,
    ArmParams,
    ArmTerms,
    Trig,
    Vec2,
    elbow_position,
    forward_dynamics_trig,
    jacobian,
    solve,
    terms,
    terms_trig,
    transpose_times,
    trig,
)
from common.model.hydro import MorisonK, MorisonParams, added_mass, morison_torque
from common.model.integrate import State, combine, stage


@dataclass(frozen=True)
class DisturbanceParams:
    """d(t) = constant + amplitude * sin(omega t), each (2,) [N m]; omega [rad/s]."""

    constant: tuple[float, float] = (0.0, 0.0)
    amplitude: tuple[float, float] = (0.0, 0.0)
    omega: float = 0.0

    def __post_init__(self) -> None:
        if not self.omega >= 0.0:
            raise ValueError(f"omega: must be >= 0, got {self.omega!r}")


@dataclass(frozen=True)
class WaterParams:
    """Underwater environment of an arm (off in the paper scenario).

    ``model = "morison"``: the per-link model of ``common.model.hydro`` with
    ``morison``'s cylinders, in the same current; ``buoyancy``, ``drag_linear``
    and ``drag_quadratic`` belong to the point model and must stay 0.

    ``model = "point"``: drag on each point mass: f = -(drag_linear v_r + drag_quadratic |v_r| v_r)
    with v_r the mass's velocity relative to the current [N]; the current is
    current_velocity + current_amplitude * sin(current_omega t) [m/s] plus, when
    ``current_gm_sigma`` > 0, a bounded first-order Gauss-Markov process per axis
    (as the UUV Simulator models currents): dv = -mu v dt + sigma dW, v kept within
    +-``current_gm_bound`` [m/s], drawn from ``current_seed`` at 10 Hz for
    ``current_gm_horizon_s`` (then repeated) and interpolated linearly, so every
    process of a run sees the same current. ``buoyancy`` is the fraction of the
    weight cancelled (0 = dry, <1).
    """

    enabled: bool = False
    model: Literal["point", "morison"] = "point"
    morison: MorisonParams = field(default_factory=MorisonParams)
    buoyancy: float = 0.0
    drag_linear: float = 0.0
    drag_quadratic: float = 0.0
    current_velocity: tuple[float, float] = (0.0, 0.0)
    current_amplitude: tuple[float, float] = (0.0, 0.0)
    current_omega: float = 0.0
    current_gm_mu: float = 0.1
    current_gm_sigma: float = 0.0
    current_gm_bound: float = 0.2
    current_gm_horizon_s: float = 3600.0
    current_seed: int = 1

    def __post_init__(self) -> None:
        non_negative(self, "current_gm_mu", "current_gm_sigma", "current_gm_bound")
        if not 1.0 <= self.current_gm_horizon_s <= 86400.0:
            raise ValueError(f"current_gm_horizon_s: must be in [1, 86400] s, got {self.current_gm_horizon_s!r}")
        if not 0.0 <= self.buoyancy < 1.0:
            raise ValueError(f"buoyancy: must be in [0, 1), got {self.buoyancy!r}")
        non_negative(self, "drag_linear", "drag_quadratic", "current_omega")
        if self.model not in ("point", "morison"):
            raise ValueError(f"model: must be 'point' or 'morison', got {self.model!r}")
        if self.model == "morison":
            for name in ("buoyancy", "drag_linear", "drag_quadratic"):
                if getattr(self, name) != 0.0:
                    raise ValueError(
                        f"{name}: belongs to the point model; the morison model takes its drag and buoyancy "
                        f"from [morison] (got {getattr(self, name)!r})"
                    )


class PlantK(NamedTuple):
    """The kernel view of one plant: true arm, its dynamics (gravity less buoyancy),
    d(t) [N m, rad/s], the water's drag [N s/m, N s^2/m^2] and current [m/s, rad/s]."""

    arm: Arm
    dyn: Arm
    d_constant: Vec2
    d_amplitude: Vec2
    d_omega: float
    wet: bool
    morison: bool
    mk: MorisonK
    drag_linear: float
    drag_quadratic: float
    current_velocity: Vec2
    current_amplitude: Vec2
    current_omega: float
    gm: np.ndarray  # (N, 2) [m/s]: the Gauss-Markov part of the current at GM_RATE
    substeps: int


GM_RATE = 10.0  # [Hz] samples of the Gauss-Markov current


@lru_cache(maxsize=16)
def gauss_markov(w: WaterParams) -> np.ndarray:
    """The Gauss-Markov part of the current, (N, 2) [m/s] at GM_RATE (one zero row when off);
    cached per parameter set (every run of a sweep cell shares it; it is only read)."""
    if not (w.enabled and w.current_gm_sigma > 0.0):
        return np.zeros((1, 2))
    n = round(w.current_gm_horizon_s * GM_RATE) + 1
    h = 1.0 / GM_RATE
    noise = np.random.default_rng(w.current_seed).normal(0.0, w.current_gm_sigma * np.sqrt(h), (n, 2))
    v = np.zeros((n, 2))
    for k in range(1, n):
        v[k] = np.clip(v[k - 1] * (1.0 - w.current_gm_mu * h) + noise[k], -w.current_gm_bound, w.current_gm_bound)
    return v


def plant_params(arm: ArmParams, disturbance: DisturbanceParams, water: WaterParams, substeps: int) -> PlantK:
    """Validate and pack a plant for the kernels."""
    if substeps < 1:
        raise ValueError(f"substeps: must be >= 1, got {substeps!r}")
    # Buoyancy is reduced effective gravity on both point masses.
    dyn = replace(arm, g=arm.g * (1.0 - water.buoyancy)) if water.enabled else arm
    w, d = water, disturbance
    morison = w.enabled and w.model == "morison"
    return PlantK(arm.k, dyn.k, d.constant, d.amplitude, d.omega, w.enabled, morison, w.morison.k(arm.k),
                  w.drag_linear, w.drag_quadratic,
                  w.current_velocity, w.current_amplitude, w.current_omega, gauss_markov(w), substeps)  # fmt: skip


@kernel
def current(pk: PlantK, t: float) -> Vec2:
    """The ocean current at ``t`` [s], (2,) [m/s]."""
    s = math.sin(pk.current_omega * t)
    cv, ca, gm = pk.current_velocity, pk.current_amplitude, pk.gm
    n = gm.shape[0]
    u = t * GM_RATE
    if n > 1 and u >= 0.0:
        i = int(u)
        a = u - i
        i0, i1 = i % (n - 1), i % (n - 1) + 1
        g = (gm[i0, 0] + a * (gm[i1, 0] - gm[i0, 0]), gm[i0, 1] + a * (gm[i1, 1] - gm[i0, 1]))
    else:
        g = (gm[0, 0], gm[0, 1])
    return (cv[0] + ca[0] * s + g[0], cv[1] + ca[1] * s + g[1])


@kernel(inline=True)
def disturbance(pk: PlantK, t: float) -> Vec2:
    """Joint-space disturbance d(t), (2,) [N m]."""
    c, a, w = pk.d_constant, pk.d_amplitude, pk.d_omega
    if w == 0.0 or (a[0] == 0.0 and a[1] == 0.0):
        return c
    s = math.sin(w * t)
    return (c[0] + a[0] * s, c[1] + a[1] * s)


@kernel
def _drag(v: Vec2, current: Vec2, c_lin: float, c_quad: float) -> Vec2:
    vx, vy = v[0] - current[0], v[1] - current[1]
    # sqrt, not math.hypot: CPython's hypot rounds differently from the libm one compiled code calls
    k = c_lin + c_quad * math.sqrt(vx * vx + vy * vy)
    return (-k * vx, -k * vy)


@kernel
def hydro_torque(pk: PlantK, t: float, q: Vec2, dq: Vec2) -> Vec2:
    """Joint torque of the water [N m] (zero when dry): the point model's drag, or the
    Morison model's drag, buoyancy and added-mass velocity terms."""
    if pk.morison:
        return morison_torque(pk.mk, pk.arm, q, dq, current(pk, t))
    if not pk.wet or (pk.drag_linear == 0.0 and pk.drag_quadratic == 0.0):
        return (0.0, 0.0)
    cur = current(pk, t)
    p = pk.arm
    e = elbow_position(p, q)  # elbow velocity is (-e_y, e_x) * dq1
    f1 = _drag((-e[1] * dq[0], e[0] * dq[0]), cur, pk.drag_linear, pk.drag_quadratic)
    j = jacobian(p, q)
    v2 = (j[0] * dq[0] + j[1] * dq[1], j[2] * dq[0] + j[3] * dq[1])
    f2 = _drag(v2, cur, pk.drag_linear, pk.drag_quadratic)
    t2 = transpose_times(j, f2)
    return (-e[1] * f1[0] + e[0] * f1[1] + t2[0], t2[1])


@kernel(inline=True)
def generalized_force(pk: PlantK, t: float, k: ArmTerms, tau: Vec2, f_ext: Vec2) -> Vec2:
    """Held input tau + J^T f_ext + d(t), (2,) [N m]; ``k``: terms of ``pk.dyn``."""
    jt_f = transpose_times(k.J, f_ext)
    d = disturbance(pk, t)
    return (tau[0] + jt_f[0] + d[0], tau[1] + jt_f[1] + d[1])


@kernel(inline=True)
def acceleration(pk: PlantK, t: float, k: ArmTerms, dq: Vec2, u: Vec2) -> Vec2:
    """True ddq [rad/s^2] under held generalized force ``u`` (2,) [N m] at the state
    whose terms (of ``pk.dyn``) are ``k``."""
    h = hydro_torque(pk, t, k.q, dq) if pk.wet else (0.0, 0.0)
    m, c, g = k.M, k.Cdq, k.G
    if pk.morison:
        a = added_mass(pk.mk, pk.arm, k.q)
        m = (m[0] + a[0], m[1] + a[1], m[2] + a[2], m[3] + a[3])
    return solve(m, (u[0] + h[0] - c[0] - g[0], u[1] + h[1] - c[1] - g[1]))


@kernel
def derivative(pk: PlantK, t: float, s: State, u: Vec2) -> State:
    """dy/dt of the state ``s`` (4,) under the held generalized force ``u`` (2,) [N m]."""
    return derivative_trig(pk, t, s, trig((s[0], s[1])), u)


@kernel
def derivative_trig(pk: PlantK, t: float, s: State, sc: Trig, u: Vec2) -> State:
    """``derivative`` with ``sc`` = trig(q) of the state given."""
    q, dq = (s[0], s[1]), (s[2], s[3])
    if pk.morison:  # the added mass changes M: not forward_dynamics' rigid-arm shortcut
        a = acceleration(pk, t, terms_trig(pk.dyn, q, dq, sc), dq, u)
    elif pk.wet:
        h = hydro_torque(pk, t, q, dq)
        a = forward_dynamics_trig(pk.dyn, sc, dq, (u[0] + h[0], u[1] + h[1]))
    else:
        return dry_derivative(pk.dyn, s, sc, u)
    return (s[2], s[3], a[0], a[1])


@kernel(inline=True)
def dry_derivative(arm: Arm, s: State, sc: Trig, u: Vec2) -> State:
    """dy/dt of a dry arm (rigid-body dynamics only) at ``s``, ``sc`` = trig(q) of ``s``."""
    a = forward_dynamics_trig(arm, sc, (s[2], s[3]), u)
    return (s[2], s[3], a[0], a[1])


@kernel
def plant_step(pk: PlantK, t: float, y: State, u: Vec2, dt: float) -> State:
    """Advance the state ``y`` = (q, dq) over [t, t + dt] [s] with ``u`` held, in
    ``pk.substeps`` RK4 steps."""
    return plant_step_trig(pk, t, y, trig((y[0], y[1])), u, dt)


@kernel(inline=True)
def rk4_dry(arm: Arm, y: State, sc: Trig, u: Vec2, h: float) -> State:
    """One RK4 step of ``h`` [s] of a dry arm from ``y``, ``sc`` = trig(q) of ``y``, ``u`` held:
    branch-free arithmetic, so a loop over runs vectorizes (``plant_step_lanes``)."""
    h2 = 0.5 * h
    a = dry_derivative(arm, y, sc, u)
    ya = stage(y, a, h2)
    b = dry_derivative(arm, ya, trig((ya[0], ya[1])), u)
    yb = stage(y, b, h2)
    c = dry_derivative(arm, yb, trig((yb[0], yb[1])), u)
    yc = stage(y, c, h)
    d = dry_derivative(arm, yc, trig((yc[0], yc[1])), u)
    return combine(y, a, b, c, d, h)


@kernel
def rk4_general(pk: PlantK, t: float, y: State, sc: Trig, u: Vec2, h: float) -> State:
    """``rk4_dry``'s tableau on ``derivative_trig``, water and all (for a dry plant it gives
    ``rk4_dry``'s bits: tested)."""
    h2 = 0.5 * h
    a = derivative_trig(pk, t, y, sc, u)
    ya = stage(y, a, h2)
    b = derivative_trig(pk, t + h2, ya, trig((ya[0], ya[1])), u)
    yb = stage(y, b, h2)
    c = derivative_trig(pk, t + h2, yb, trig((yb[0], yb[1])), u)
    yc = stage(y, c, h)
    d = derivative_trig(pk, t + h, yc, trig((yc[0], yc[1])), u)
    return combine(y, a, b, c, d, h)


@kernel
def plant_step_trig(pk: PlantK, t: float, y: State, sc: Trig, u: Vec2, dt: float) -> State:
    """``plant_step`` with ``sc`` = trig(q) of ``y`` given (the control tick's)."""
    h = dt / pk.substeps
    for i in range(pk.substeps):
        if i > 0:
            sc = trig((y[0], y[1]))
        y = rk4_general(pk, t + i * h, y, sc, u, h) if pk.wet else rk4_dry(pk.dyn, y, sc, u, h)
    return y


@kernel(divide_unchecked=True)
def plant_step_lanes(pk: PlantK, t: float, ys: np.ndarray, us: np.ndarray, live: np.ndarray, dt: float, n: int) -> None:
    """``plant_step`` of the first ``n`` of B independent runs of one plant, in place: ``ys``
    (4, B) their states (q, dq) [rad, rad/s], ``us`` (2, B) their held generalized forces [N m].
    Only the runs with ``live[b]`` count (B,): the others' columns may be overwritten.

    For a dry plant the runs are the innermost loop over branch-free arithmetic, which LLVM
    spreads over SIMD lanes (an order of magnitude less time a run-step than one at a time).
    Each run gets the bits of ``plant_step`` on its own: the same operations in the same order."""
    if pk.wet:
        for b in range(n):
            if not live[b]:
                continue
            y = plant_step(pk, t, (ys[0, b], ys[1, b], ys[2, b], ys[3, b]), (us[0, b], us[1, b]), dt)
            ys[0, b], ys[1, b], ys[2, b], ys[3, b] = y
        return
    h = dt / pk.substeps
    for _ in range(pk.substeps):
        for b in range(n):
            y = (ys[0, b], ys[1, b], ys[2, b], ys[3, b])
            y = rk4_dry(pk.dyn, y, trig((y[0], y[1])), (us[0, b], us[1, b]), h)
            ys[0, b], ys[1, b], ys[2, b], ys[3, b] = y


class Plant:
    """One arm's true dynamics (a handle on ``PlantK`` and the kernels). Pure: state
    in, state out; ``t`` is an argument."""

    def __init__(
        self,
        arm: ArmParams,
        disturbance: DisturbanceParams = DisturbanceParams(),
        water: WaterParams = WaterParams(),
        substeps: int = 1,
    ) -> None:
        self.k = plant_params(arm, disturbance, water, substeps)

    def disturbance(self, t: float) -> Vec2:
        """Joint-space disturbance d(t), (2,) [N m]."""
        return disturbance(self.k, t)

    def hydro_torque(self, t: float, q: Vec2, dq: Vec2) -> Vec2:
        """Joint torque of the water [N m] (zero when dry)."""
        return hydro_torque(self.k, t, q, dq)

    def terms(self, q: Vec2, dq: Vec2) -> ArmTerms:
        """Kinematic and dynamic terms of the true arm (gravity less buoyancy)."""
        return terms(self.k.dyn, q, dq)

    def generalized_force(self, t: float, k: ArmTerms, tau: Vec2, f_ext: Vec2) -> Vec2:
        """Held input tau + J^T f_ext + d(t), (2,) [N m]; ``k`` from ``self.terms``."""
        return generalized_force(self.k, t, k, tau, f_ext)

    def acceleration(self, t: float, k: ArmTerms, dq: Vec2, u: Vec2) -> Vec2:
        """True ddq [rad/s^2] under held ``u`` (2,) [N m] at the state whose terms are ``k``."""
        return acceleration(self.k, t, k, dq, u)

    def step(self, t: float, y: State, u: Vec2, dt: float) -> State:
        """Advance the state ``y`` = (q, dq) over [t, t + dt] with ``u`` held."""
        return plant_step(self.k, t, y, u, dt)
