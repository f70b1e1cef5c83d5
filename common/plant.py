"""The simulated arm as a plant: rigid-body dynamics plus what acts on it.

Beyond the paper, an arm may be *underwater*: linear + quadratic drag on both
point masses against an ocean current, and buoyancy that cancels a fraction
of its weight. The joint-space disturbance ``d(t)`` is the paper's D(s)
(constant [1, 1] N m on the slave) with an optional sinusoid.

Exogenous inputs (actuator torque, J^T f_ext, d) are held over a control
period (zero-order hold, as a real actuator does); hydrodynamic forces depend
on the state and are evaluated at every RK4 stage.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from common.arm import (
    ArmParams,
    ArmTerms,
    Vec2,
    elbow_position,
    forward_dynamics,
    jacobian,
    solve,
    terms,
    transpose_times,
)
from common.integrate import State, integrate, rk4_step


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

    Drag on each point mass: f = -(drag_linear v_r + drag_quadratic |v_r| v_r)
    with v_r the mass's velocity relative to the current [N]; the current is
    current_velocity + current_amplitude * sin(current_omega t) [m/s].
    ``buoyancy`` is the fraction of the weight cancelled (0 = dry, <1).
    """

    enabled: bool = False
    buoyancy: float = 0.0
    drag_linear: float = 0.0
    drag_quadratic: float = 0.0
    current_velocity: tuple[float, float] = (0.0, 0.0)
    current_amplitude: tuple[float, float] = (0.0, 0.0)
    current_omega: float = 0.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.buoyancy < 1.0:
            raise ValueError(f"buoyancy: must be in [0, 1), got {self.buoyancy!r}")
        for name in ("drag_linear", "drag_quadratic", "current_omega"):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"{name}: must be >= 0, got {getattr(self, name)!r}")


def _drag(v: Vec2, current: Vec2, c_lin: float, c_quad: float) -> Vec2:
    vx, vy = v[0] - current[0], v[1] - current[1]
    k = c_lin + c_quad * math.hypot(vx, vy)
    return (-k * vx, -k * vy)


class Plant:
    """One arm's true dynamics. Pure: state in, state out; ``t`` is an argument."""

    def __init__(
        self,
        arm: ArmParams,
        disturbance: DisturbanceParams = DisturbanceParams(),
        water: WaterParams = WaterParams(),
        substeps: int = 1,
    ) -> None:
        if substeps < 1:
            raise ValueError(f"substeps: must be >= 1, got {substeps!r}")
        self.arm = arm
        self.water = water
        self.dist = disturbance
        self.substeps = substeps
        # Buoyancy is reduced effective gravity on both point masses.
        self.dyn = replace(arm, g=arm.g * (1.0 - water.buoyancy)) if water.enabled else arm

    def disturbance(self, t: float) -> Vec2:
        """Joint-space disturbance d(t), (2,) [N m]."""
        c, a, w = self.dist.constant, self.dist.amplitude, self.dist.omega
        if w == 0.0 or (a[0] == 0.0 and a[1] == 0.0):
            return c
        s = math.sin(w * t)
        return (c[0] + a[0] * s, c[1] + a[1] * s)

    def hydro_torque(self, t: float, q: Vec2, dq: Vec2) -> Vec2:
        """Joint torque of drag on both point masses [N m] (zero when dry)."""
        w = self.water
        if not w.enabled or (w.drag_linear == 0.0 and w.drag_quadratic == 0.0):
            return (0.0, 0.0)
        s = math.sin(w.current_omega * t)
        cur = (w.current_velocity[0] + w.current_amplitude[0] * s, w.current_velocity[1] + w.current_amplitude[1] * s)
        p = self.arm
        e = elbow_position(p, q)  # elbow velocity is (-e_y, e_x) * dq1
        f1 = _drag((-e[1] * dq[0], e[0] * dq[0]), cur, w.drag_linear, w.drag_quadratic)
        j = jacobian(p, q)
        v2 = (j[0] * dq[0] + j[1] * dq[1], j[2] * dq[0] + j[3] * dq[1])
        f2 = _drag(v2, cur, w.drag_linear, w.drag_quadratic)
        t2 = transpose_times(j, f2)
        return (-e[1] * f1[0] + e[0] * f1[1] + t2[0], t2[1])

    def terms(self, q: Vec2, dq: Vec2) -> ArmTerms:
        """Kinematic and dynamic terms of the true arm (gravity less buoyancy)."""
        return terms(self.dyn, q, dq)

    def generalized_force(self, t: float, k: ArmTerms, tau: Vec2, f_ext: Vec2) -> Vec2:
        """Held input tau + J^T f_ext + d(t), (2,) [N m]; ``k`` from ``self.terms``."""
        jt_f = transpose_times(k.J, f_ext)
        d = self.disturbance(t)
        return (tau[0] + jt_f[0] + d[0], tau[1] + jt_f[1] + d[1])

    def acceleration(self, t: float, k: ArmTerms, dq: Vec2, u: Vec2) -> Vec2:
        """True ddq [rad/s^2] under held generalized force ``u`` (2,) [N m] at the
        state whose ``self.terms`` are ``k``."""
        h = self.hydro_torque(t, k.q, dq) if self.water.enabled else (0.0, 0.0)
        m, c, g = k.M, k.Cdq, k.G
        return solve(m, (u[0] + h[0] - c[0] - g[0], u[1] + h[1] - c[1] - g[1]))

    def step(self, t: float, y: State, u: Vec2, dt: float) -> State:
        """Advance the state ``y`` = (q, dq) over [t, t + dt] with ``u`` held."""
        dyn = self.dyn
        if self.water.enabled:

            def deriv(tt: float, s: State) -> State:
                q, dq = (s[0], s[1]), (s[2], s[3])
                h = self.hydro_torque(tt, q, dq)
                a = forward_dynamics(dyn, q, dq, (u[0] + h[0], u[1] + h[1]))
                return (s[2], s[3], a[0], a[1])

        else:

            def deriv(tt: float, s: State) -> State:
                a = forward_dynamics(dyn, (s[0], s[1]), (s[2], s[3]), u)
                return (s[2], s[3], a[0], a[1])

        if self.substeps == 1:
            return rk4_step(deriv, t, y, dt)
        return integrate(deriv, t, y, dt, self.substeps)
