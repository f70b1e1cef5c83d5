"""PD plus damping (Nuno, Ortega, Barabanov and Basanez, IEEE T-RO 24(3), 2008; Nuno, Basanez
and Ortega, Automatica 47, 2011): each side pulls its joints toward the other's delayed joint
position and injects damping, tau = G_hat - K (q - q_remote) - B dq (plus the controller's
compensators), instead of the impedance law (``common.control.controller``: ``CtrlK.pd``);
nothing else is reflected, the operator feels the slave through the coupling torque. Each
side's reference for the metrics and the ANFIS error is the other's delayed position.

With delays bounded by T* both ways, the teleoperator is stable and the positions converge
when 4 B_m B_s > (T*_m^2 + T*_s^2) K_m K_s; ``pd_condition`` checks it at start-up with the
same K, B and T* on both sides.
"""

from __future__ import annotations

import math

import numpy as np

from common.coupling.base import CouplingK, CouplingParams, Remote
from common.coupling.position_force import follow
from common.jit import kernel
from common.model.arm import Vec2

Plan = tuple[Vec2, Vec2, Vec2]


@kernel(inline=True)
def master(c: CouplingK, w: np.ndarray, t: float, has: bool, r: Remote, q: Vec2, x: Vec2, dx: Vec2,
           plan: Plan) -> tuple:  # fmt: skip
    """As ``common.coupling.paper.master``: the delayed slave's position as the reference (the
    plan before any packet), nothing reflected."""
    xd, dxd, ddxd = plan
    if has:
        xd, dxd, ddxd = r.x, r.dx, (0.0, 0.0)
    return xd, dxd, ddxd, (0.0, 0.0), r.dx, (0.0, 0.0), 0.0


@kernel(inline=True)
def slave(c: CouplingK, w: np.ndarray, t: float, has: bool, r: Remote, q: Vec2, x: Vec2, dx: Vec2,
          f_e: Vec2) -> tuple:  # fmt: skip
    """As ``common.coupling.paper.slave``: the delayed master's position as the reference."""
    xd, dxd, ddxd = follow(c, has, r, (0.0, 0.0))
    return xd, dxd, ddxd, (0.0, 0.0), 0.0


def pd_warnings(c: CouplingParams, delays: dict[str, float | None]) -> list[str]:
    """Start-up warnings of the pd-damping architecture: its gain condition, and each
    channel direction whose delays (``delays``: direction -> practical maximum [s], None
    when unbounded) can exceed the bound the condition was checked for."""
    if c.architecture != "pd-damping":
        return []
    out = [w for w in (pd_condition(c),) if w]
    for d, top in delays.items():
        if top is None:
            out.append(f"channel.{d}: its delay model has no bound; the pd-damping condition holds only while "
                       f"delays stay below coupling.pd_delay_bound = {c.pd_delay_bound:g} s")  # fmt: skip
        elif top > c.pd_delay_bound:
            out.append(f"channel.{d}: delays reach {top:.3g} s, beyond coupling.pd_delay_bound = "
                       f"{c.pd_delay_bound:g} s that the pd-damping condition was checked for")  # fmt: skip
    return out


def pd_condition(c: CouplingParams) -> str | None:
    """Why the pd-damping gains do not meet the stability condition for delays up to
    ``pd_delay_bound`` (4 B^2 > 2 T*^2 K^2 with the same gains on both sides), else None."""
    k, b, tb = c.pd_stiffness, c.pd_damping, c.pd_delay_bound
    if 4.0 * b * b > 2.0 * tb * tb * k * k:
        return None
    return (
        f"coupling.pd_damping = {b:g} N m s/rad is too low for pd_stiffness = {k:g} N m/rad at delays up to "
        f"pd_delay_bound = {tb:g} s: stability needs 4 B_m B_s > (T*_m^2 + T*_s^2) K_m K_s, here "
        f"{4.0 * b * b:g} <= {2.0 * tb * tb * k * k:g} (B > {tb * k / math.sqrt(2.0):.3g} would do)"
    )
