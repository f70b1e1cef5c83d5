"""Morison-type hydrodynamics of a planar 2-link arm, link by link.

Each link i is a slender circular cylinder of length l_i and diameter D_i in
water of density rho. By the cross-flow principle (strip theory) only the
velocity normal to a link's axis makes force; the tangential part is
neglected, as for slender bodies (Morison, O'Brien, Johnson and Schaaf 1950;
Faltinsen 1990, ch. 4; Antonelli, *Underwater Robots*, 2014, ch. 2). Per unit
length at a point s in [0, l_i] along link i, with w the normal component of
the point's velocity relative to a uniform current u:

- drag    f = -0.5 rho Cd_i D_i |w| w  (along the link's normal n_i);
- added mass m_a,i = rho Ca_i pi D_i^2 / 4 on the normal acceleration;
- buoyancy B_i = rho g pi D_i^2 / 4 l_i upwards at the centre of buoyancy,
  a fraction ``cb_i`` of the link from its joint (0.5 for a uniform link).

Drag. The normal velocity is linear along each link, w(s) = alpha + beta s
(link 1: alpha = -u.n1, beta = dq1; link 2: alpha = l1 cos(q2) dq1 - u.n2,
beta = dq1 + dq2), so |w| w times the lever arm is a cubic on each side of
the zero of w. Splitting there and taking two Gauss-Legendre points per
piece integrates it exactly, without the cancellation of the closed form
when beta is small. The normal-velocity Jacobian rows are j_1 = (s, 0) and
j_2 = (l1 cos q2 + s, s), and tau = integral of f j^T ds.

Added mass. The fluid's kinetic energy 0.5 integral m_a w^2 ds (with no
current) adds M_a(q) to the inertia matrix, from the same rows:

    M_a11 = m_a1 l1^3/3 + m_a2 (l1^2 l2 cos^2 q2 + l1 l2^2 cos q2 + l2^3/3)
    M_a12 = m_a2 (l1 l2^2 cos q2 / 2 + l2^3/3),   M_a22 = m_a2 l2^3/3

and, by Lagrange's equations, the velocity terms c_a (Christoffel symbols
of M_a, which depends on q2 only): c_a1 = M_a11' dq1 dq2 + M_a12' dq2^2,
c_a2 = -M_a11' dq1^2 / 2, with ' = d/dq2. The fluid's own acceleration
(Froude-Krylov and added-mass forces of a changing current) is neglected.

Defaults: sea water rho = 1025 kg/m^3; Cd = 1.2, a circular cylinder in
sub-critical flow (Re = |w| D / nu ~ 1e3 to 2e5; Sarpkaya and Isaacson 1981,
Faltinsen 1990); Ca = 1, potential flow about a circle (Newman 1977,
section 4.13); D = 30 mm, which with the 1 m links makes each link's
buoyancy 7.1 N against its 9.8 N point mass (72 % of the weight). Buoyancy
acts mid-link while the masses sit at the link ends, so it cancels less of
the gravity torque: ~36 % at the elbow and ~48 % at the shoulder, q2 = 0.

Left out: the tangential flow along each link (skin friction), and the
fluid's own acceleration. A changing current u(t) adds (1 + Ca) rho A du/dt
per unit length (Froude-Krylov plus added mass): 0.29 N/m for a 0.2 m/s
current swinging at 1 rad/s, beside 0.74 N/m of drag at 0.2 m/s, so not
negligible with ``current_amplitude`` or a fast Gauss-Markov current.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from common.jit import kernel
from common.model.arm import Arm, Mat2, Vec2

_GL = 0.5 / math.sqrt(3.0)  # two Gauss-Legendre nodes on [0, 1]: 0.5 -+ _GL, weights 0.5


@dataclass(frozen=True)
class MorisonParams:
    """Per-link cylinder and fluid: each pair is (link 1, link 2).

    rho [kg/m^3], diameter [m], drag and added-mass coefficients [-], centre of
    buoyancy as a fraction of the link from its joint [-].
    """

    rho: float = 1025.0
    diameter: tuple[float, float] = (0.03, 0.03)
    drag_coefficient: tuple[float, float] = (1.2, 1.2)
    added_mass_coefficient: tuple[float, float] = (1.0, 1.0)
    buoyancy_centre: tuple[float, float] = (0.5, 0.5)

    def __post_init__(self) -> None:
        if not 0.0 < self.rho <= 2000.0:
            raise ValueError(f"rho: must be in (0, 2000] kg/m^3, got {self.rho!r}")
        for name in ("diameter", "drag_coefficient", "added_mass_coefficient"):
            for v in getattr(self, name):
                if not (math.isfinite(v) and v >= 0.0):
                    raise ValueError(f"{name}: must be >= 0 and finite, got {getattr(self, name)!r}")
        for v in self.buoyancy_centre:
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"buoyancy_centre: must be in [0, 1], got {self.buoyancy_centre!r}")

    def k(self, arm: Arm) -> MorisonK:
        """The kernel view for an arm's link lengths and g."""
        area = [math.pi * d * d / 4.0 for d in self.diameter]
        length = (arm.l1, arm.l2)
        return MorisonK(
            (0.5 * self.rho * self.drag_coefficient[0] * self.diameter[0],
             0.5 * self.rho * self.drag_coefficient[1] * self.diameter[1]),
            (self.rho * self.added_mass_coefficient[0] * area[0], self.rho * self.added_mass_coefficient[1] * area[1]),
            (self.rho * arm.g * area[0] * length[0], self.rho * arm.g * area[1] * length[1]),
            (self.buoyancy_centre[0] * length[0], self.buoyancy_centre[1] * length[1]),
        )  # fmt: skip


class MorisonK(NamedTuple):
    """Per link (1, 2): drag 0.5 rho Cd D [N s^2/m^3], added mass per length [kg/m],
    buoyancy [N], centre-of-buoyancy distance from the joint [m]."""

    drag: Vec2
    added: Vec2
    buoyancy: Vec2
    r_b: Vec2


@kernel
def _cubic_piece(alpha: float, beta: float, a: float, b: float) -> Vec2:
    """(integral of |w| w, integral of |w| w s) over s in [a, b], w = alpha + beta s of one sign there."""
    h = b - a
    s0, s1 = a + h * (0.5 - _GL), a + h * (0.5 + _GL)
    w0, w1 = alpha + beta * s0, alpha + beta * s1
    f0, f1 = abs(w0) * w0, abs(w1) * w1
    return (0.5 * h * (f0 + f1), 0.5 * h * (f0 * s0 + f1 * s1))


@kernel
def strip_drag(alpha: float, beta: float, length: float) -> Vec2:
    """Exact (integral of |w| w ds, integral of |w| w s ds) over [0, ``length``] [m] for
    w(s) = alpha + beta s: alpha [m/s], beta [1/s]."""
    if beta != 0.0:
        s_zero = -alpha / beta
        if 0.0 < s_zero < length:
            p = _cubic_piece(alpha, beta, 0.0, s_zero)
            r = _cubic_piece(alpha, beta, s_zero, length)
            return (p[0] + r[0], p[1] + r[1])
    return _cubic_piece(alpha, beta, 0.0, length)


@kernel
def added_mass(mk: MorisonK, p: Arm, q: Vec2) -> Mat2:
    """Added inertia M_a(q), (2, 2) row-major [kg m^2]."""
    c2 = math.cos(q[1])
    a1, a2 = mk.added
    l1, l2 = p.l1, p.l2
    g3 = a2 * l2 * l2 * l2 / 3.0
    f = a2 * l1 * l2 * l2
    m11 = a1 * l1 * l1 * l1 / 3.0 + a2 * l1 * l1 * l2 * c2 * c2 + f * c2 + g3
    m12 = 0.5 * f * c2 + g3
    return (m11, m12, m12, g3)


@kernel
def morison_torque(mk: MorisonK, p: Arm, q: Vec2, dq: Vec2, current: Vec2) -> Vec2:
    """Generalized force of drag, buoyancy and the added mass's velocity terms, (2,) [N m],
    at ``q`` (2,) [rad], ``dq`` (2,) [rad/s] in a uniform ``current`` (2,) [m/s]."""
    l1, l2 = p.l1, p.l2
    s1, c1 = math.sin(q[0]), math.cos(q[0])
    s2, c2 = math.sin(q[1]), math.cos(q[1])
    s12, c12 = s1 * c2 + c1 * s2, c1 * c2 - s1 * s2
    dq1, dq2 = dq
    # drag: normals n1 = (-s1, c1), n2 = (-s12, c12)
    d1 = strip_drag(s1 * current[0] - c1 * current[1], dq1, l1)
    d2 = strip_drag(l1 * c2 * dq1 + s12 * current[0] - c12 * current[1], dq1 + dq2, l2)
    k1, k2 = mk.drag
    tau1 = -k1 * d1[1] - k2 * (l1 * c2 * d2[0] + d2[1])
    tau2 = -k2 * d2[1]
    # buoyancy: upward B_i at r_b,i along link i
    b1, b2 = mk.buoyancy
    r1, r2 = mk.r_b
    tau1 += b1 * r1 * c1 + b2 * (l1 * c1 + r2 * c12)
    tau2 += b2 * r2 * c12
    # added mass: -c_a, from dM_a/dq2
    a2 = mk.added[1]
    f = a2 * l1 * l2 * l2
    m11p = -(2.0 * a2 * l1 * l1 * l2 * c2 + f) * s2
    m12p = -0.5 * f * s2
    tau1 -= m11p * dq1 * dq2 + m12p * dq2 * dq2
    tau2 += 0.5 * m11p * dq1 * dq1
    return (tau1, tau2)


@kernel
def buoyancy_potential(mk: MorisonK, p: Arm, q: Vec2) -> float:
    """Potential energy of buoyancy [J], zero at the shoulder height (for energy checks)."""
    b1, b2 = mk.buoyancy
    r1, r2 = mk.r_b
    return -b1 * r1 * math.sin(q[0]) - b2 * (p.l1 * math.sin(q[0]) + r2 * math.sin(q[0] + q[1]))
