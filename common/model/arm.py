"""Planar 2-link arm with point masses at the link ends (docs/model.md: the scenario).

Everything is scalar arithmetic on tuples, compiled by ``common.jit.kernel``
(and still plain Python without numba): on 2x2 matrices numpy's per-call
overhead (~1 us) would dominate a 1 kHz loop. The functions take ``Arm``,
the kernel view of ``ArmParams`` (``ArmParams.k``). Conventions used
throughout ``common``:

- ``Vec2`` is ``(a1, a2)``; ``Mat2`` is row-major ``(a11, a12, a21, a22)``.
- Joint angles ``q`` [rad], velocities ``dq`` [rad/s], accelerations ``ddq``
  [rad/s^2], torques ``tau`` [N m]; task positions ``x`` [m], forces [N].

Dynamics, with the task-space force ``f_ext`` acting **on** the arm and a
joint-space disturbance ``d``::

    M(q) ddq + C(q, dq) dq + G(q) = tau + J(q)^T f_ext + d
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple

from common.checks import positive
from common.jit import kernel
from common.model.polymath import sincos

Vec2 = tuple[float, float]
Mat2 = tuple[float, float, float, float]


@dataclass(frozen=True)
class ArmParams:
    """Physical parameters of one arm (SI units: kg, m, m/s^2)."""

    m1: float = 1.0
    m2: float = 1.0
    l1: float = 1.0
    l2: float = 1.0
    g: float = 9.8

    def __post_init__(self) -> None:
        positive(self, "m1", "m2", "l1", "l2")
        for name in ("m1", "m2", "l1", "l2"):
            v = getattr(self, name)
            if not 1e-6 <= v <= 1e6:
                raise ValueError(f"{name}: must be in [1e-6, 1e6] (kg or m), got {v!r}")
        # det M = m1 m2 l1^2 l2^2 at q2 = 0, computed as a difference of terms ~(m1 + m2) m2 l1^2 l2^2:
        # an elbow mass below ~1e-16 of the tip's cancels to exactly 0 (M singular), a division by
        # zero that the compiled loop would turn into inf and Python raise.
        if not self.m1 >= 1e-6 * self.m2:
            raise ValueError(f"m1: must be >= 1e-6 m2 (M is singular at q2 = 0 without it), got {self.m1!r}")
        if not self.g >= 0.0:
            raise ValueError(f"g: must be >= 0, got {self.g!r}")

    @cached_property
    def k(self) -> Arm:
        """The kernel view, with the constant products of the dynamics."""
        m12 = self.m1 + self.m2
        return Arm(self.m1, self.m2, self.l1, self.l2, self.g,
                   m12 * self.l1 * self.l1, self.m2 * self.l2 * self.l2, self.m2 * self.l1 * self.l2,
                   m12 * self.l1 * self.g, self.m2 * self.l2 * self.g)  # fmt: skip


class Arm(NamedTuple):
    """``ArmParams`` as the kernels take it: the parameters, then (m1+m2) l1^2, m2 l2^2,
    m2 l1 l2, (m1+m2) l1 g, m2 l2 g."""

    m1: float
    m2: float
    l1: float
    l2: float
    g: float
    a: float
    b: float
    c: float
    ga: float
    gb: float


@kernel
def mass_matrix(p: Arm, q: Vec2) -> Mat2:
    """Inertia matrix M(q), shape (2, 2) row-major [kg m^2]. ``q``: (2,) [rad]."""
    c2 = math.cos(q[1])
    m22 = p.m2 * p.l2 * p.l2
    m12 = m22 + p.m2 * p.l1 * p.l2 * c2
    m11 = (p.m1 + p.m2) * p.l1 * p.l1 + m22 + 2.0 * p.m2 * p.l1 * p.l2 * c2
    return (m11, m12, m12, m22)


@kernel
def coriolis(p: Arm, q: Vec2, dq: Vec2) -> Mat2:
    """Coriolis/centrifugal matrix C(q, dq), (2, 2) [kg m^2/s]; dM/dt - 2C is skew."""
    h = -p.m2 * p.l1 * p.l2 * math.sin(q[1])
    return (h * dq[1], h * (dq[0] + dq[1]), -h * dq[0], 0.0)


@kernel
def gravity(p: Arm, q: Vec2) -> Vec2:
    """Gravity torque G(q), (2,) [N m]; G = dV/dq with V from ``potential_energy``."""
    c12 = math.cos(q[0] + q[1])
    g2 = p.m2 * p.l2 * p.g * c12
    return ((p.m1 + p.m2) * p.l1 * p.g * math.cos(q[0]) + g2, g2)


@kernel
def potential_energy(p: Arm, q: Vec2) -> float:
    """Gravitational potential V(q) [J], zero at the shoulder height."""
    return (p.m1 + p.m2) * p.g * p.l1 * math.sin(q[0]) + p.m2 * p.g * p.l2 * math.sin(q[0] + q[1])


@kernel
def kinetic_energy(p: Arm, q: Vec2, dq: Vec2) -> float:
    """Kinetic energy 0.5 dq^T M dq [J]."""
    m = mass_matrix(p, q)
    return 0.5 * (m[0] * dq[0] * dq[0] + 2.0 * m[1] * dq[0] * dq[1] + m[3] * dq[1] * dq[1])


@kernel
def forward_kinematics(p: Arm, q: Vec2) -> Vec2:
    """End-effector position x(q), (2,) [m]."""
    q12 = q[0] + q[1]
    return (p.l1 * math.cos(q[0]) + p.l2 * math.cos(q12), p.l1 * math.sin(q[0]) + p.l2 * math.sin(q12))


@kernel
def elbow_position(p: Arm, q: Vec2) -> Vec2:
    """Elbow (first point mass) position, (2,) [m]."""
    return (p.l1 * math.cos(q[0]), p.l1 * math.sin(q[0]))


@kernel
def jacobian(p: Arm, q: Vec2) -> Mat2:
    """End-effector Jacobian J(q) = dx/dq, (2, 2) [m/rad]."""
    q12 = q[0] + q[1]
    s12, c12 = math.sin(q12), math.cos(q12)
    return (
        -p.l1 * math.sin(q[0]) - p.l2 * s12,
        -p.l2 * s12,
        p.l1 * math.cos(q[0]) + p.l2 * c12,
        p.l2 * c12,
    )


@kernel
def jacobian_dot(p: Arm, q: Vec2, dq: Vec2) -> Mat2:
    """Time derivative dJ/dt at (q, dq), (2, 2) [m/(rad s)]."""
    q12 = q[0] + q[1]
    w12 = dq[0] + dq[1]
    s12, c12 = math.sin(q12), math.cos(q12)
    return (
        -p.l1 * math.cos(q[0]) * dq[0] - p.l2 * c12 * w12,
        -p.l2 * c12 * w12,
        -p.l1 * math.sin(q[0]) * dq[0] - p.l2 * s12 * w12,
        -p.l2 * s12 * w12,
    )


Trig = tuple[float, float, float, float]  # sin q1, cos q1, sin q2, cos q2


@kernel(inline=True)
def trig(q: Vec2) -> Trig:
    """(sin q1, cos q1, sin q2, cos q2) of ``q`` (2,) [rad], by ``common.model.polymath.sincos``
    (no libm call: a loop over runs' RK4 stages vectorizes)."""
    s1, c1 = sincos(q[0])
    s2, c2 = sincos(q[1])
    return (s1, c1, s2, c2)


@kernel
def forward_dynamics(p: Arm, q: Vec2, dq: Vec2, tau_total: Vec2) -> Vec2:
    """Joint acceleration ddq [rad/s^2] from M ddq = tau_total - C dq - G.

    ``tau_total``: (2,) [N m], every generalized force acting on the joints
    (actuator torque, J^T f_ext, disturbance, hydrodynamics).
    """
    return forward_dynamics_trig(p, trig(q), dq, tau_total)


@kernel(divide_unchecked=True, inline=True)
def forward_dynamics_trig(p: Arm, sc: Trig, dq: Vec2, tau_total: Vec2) -> Vec2:
    """``forward_dynamics`` at the joint angles whose ``trig`` is ``sc``: one pass for M, C
    and G, since this runs four times per RK4 step. det M = m1 m2 l1^2 l2^2 + m2^2 l1^2 l2^2 sin^2 q2
    > 0 for every q, so its division needs no zero check (which would stop vectorization)."""
    a, b, c, ga, gb = p.a, p.b, p.c, p.ga, p.gb
    s1, c1, s2, c2 = sc
    m12 = b + c * c2
    m11 = a + b + 2.0 * c * c2
    h = -c * s2
    g2 = gb * (c1 * c2 - s1 * s2)  # cos(q1 + q2)
    dq1, dq2 = dq
    r1 = tau_total[0] - h * (2.0 * dq1 + dq2) * dq2 - ga * c1 - g2
    r2 = tau_total[1] + h * dq1 * dq1 - g2
    det = m11 * b - m12 * m12
    return ((b * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det)


class ArmTerms(NamedTuple):
    """Everything a controller needs at one (q, dq), from one pass of trigonometry.

    q (2,) [rad] (where they were taken), x (2,) [m], dx (2,) [m/s], J and dJ (2, 2), M (2, 2) [kg m^2],
    Cdq = C dq and CTdq = C^T dq (2,) [N m], G (2,) [N m].
    """

    q: Vec2
    x: Vec2
    dx: Vec2
    J: Mat2
    dJ: Mat2
    M: Mat2
    Cdq: Vec2
    CTdq: Vec2
    G: Vec2


@kernel
def terms(p: Arm, q: Vec2, dq: Vec2) -> ArmTerms:
    """Kinematic and dynamic terms of arm ``p`` at ``q`` [rad], ``dq`` [rad/s]."""
    return terms_trig(p, q, dq, trig(q))


@kernel(inline=True)
def terms_trig(p: Arm, q: Vec2, dq: Vec2, sc: Trig) -> ArmTerms:
    """``terms`` with ``sc`` = trig(q) given (one trig serves the true and the nominal arm)."""
    a, b, c, ga, gb = p.a, p.b, p.c, p.ga, p.gb
    s1, c1, s2, c2 = sc
    s12, c12 = s1 * c2 + c1 * s2, c1 * c2 - s1 * s2  # sin, cos(q1 + q2)
    dq1, dq2 = dq
    w12 = dq1 + dq2
    l1, l2 = p.l1, p.l2
    j = (-l1 * s1 - l2 * s12, -l2 * s12, l1 * c1 + l2 * c12, l2 * c12)
    dj = (-l1 * c1 * dq1 - l2 * c12 * w12, -l2 * c12 * w12, -l1 * s1 * dq1 - l2 * s12 * w12, -l2 * s12 * w12)
    m12 = b + c * c2
    h = -c * s2
    g2 = gb * c12
    return ArmTerms(
        q,
        (l1 * c1 + l2 * c12, l1 * s1 + l2 * s12),  # x
        (j[0] * dq1 + j[1] * dq2, j[2] * dq1 + j[3] * dq2),  # dx
        j,
        dj,
        (a + b + 2.0 * c * c2, m12, m12, b),  # M
        (h * (2.0 * dq1 + dq2) * dq2, -h * dq1 * dq1),  # Cdq
        (0.0, h * dq1 * w12),  # CTdq
        (ga * c1 + g2, g2),  # G
    )


@kernel
def task_velocity(j: Mat2, dq: Vec2) -> Vec2:
    """dx = J dq, (2,) [m/s]."""
    return (j[0] * dq[0] + j[1] * dq[1], j[2] * dq[0] + j[3] * dq[1])


@kernel(inline=True)
def task_acceleration(j: Mat2, dj: Mat2, dq: Vec2, ddq: Vec2) -> Vec2:
    """ddx = J ddq + dJ dq, (2,) [m/s^2]."""
    return (
        j[0] * ddq[0] + j[1] * ddq[1] + dj[0] * dq[0] + dj[1] * dq[1],
        j[2] * ddq[0] + j[3] * ddq[1] + dj[2] * dq[0] + dj[3] * dq[1],
    )


@kernel(inline=True)
def transpose_times(a: Mat2, v: Vec2) -> Vec2:
    """A^T v for a row-major 2x2 ``a`` (used for J^T f)."""
    return (a[0] * v[0] + a[2] * v[1], a[1] * v[0] + a[3] * v[1])


@kernel(inline=True)
def mat_times(a: Mat2, v: Vec2) -> Vec2:
    """A v for a row-major 2x2 ``a``."""
    return (a[0] * v[0] + a[1] * v[1], a[2] * v[0] + a[3] * v[1])


@kernel(inline=True)
def solve(a: Mat2, b: Vec2) -> Vec2:
    """Solve A y = b for a row-major 2x2 ``a`` (Cramer's rule).

    Raises ZeroDivisionError at an exact singularity; callers that can meet one
    (J^-1 at a stretched arm) check ``det`` themselves.
    """
    det = a[0] * a[3] - a[1] * a[2]
    return ((a[3] * b[0] - a[1] * b[1]) / det, (a[0] * b[1] - a[2] * b[0]) / det)
