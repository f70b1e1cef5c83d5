"""Position-force coupling: the slave follows the delayed master x, dx, ddx (before the first
packet, the master's start point at rest); the master follows x_d(t) and feels f_h + k_f
times the slave's force, delayed: measured by its sensor, or the DOB's estimate on a
force-sensorless slave (``coupling.force_source = "estimated"``)."""

from __future__ import annotations

import numpy as np

from common.coupling.base import CouplingK, Remote
from common.coupling.scenario import desired
from common.jit import kernel
from common.model.arm import Vec2

Plan = tuple[Vec2, Vec2, Vec2]


@kernel(inline=True)
def master(c: CouplingK, w: np.ndarray, t: float, has: bool, r: Remote, q: Vec2, x: Vec2, dx: Vec2,
           plan: Plan) -> tuple:  # fmt: skip
    """As ``common.coupling.paper.master``: the plan, and the slave's force reflected."""
    f_s = r.f_est if c.estimated else r.f_meas
    return plan[0], plan[1], plan[2], (c.k_f * f_s[0], c.k_f * f_s[1]), r.dx, (0.0, 0.0), 0.0


@kernel(inline=True)
def follow(c: CouplingK, has: bool, r: Remote, ddx: Vec2) -> tuple[Vec2, Vec2, Vec2]:
    """The delayed master's x, dx and ``ddx``, or, before the first packet, where the master
    starts, at rest."""
    if has:
        return r.x, r.dx, ddx
    return desired(c.path, 0.0)[0], (0.0, 0.0), (0.0, 0.0)


@kernel(inline=True)
def slave(c: CouplingK, w: np.ndarray, t: float, has: bool, r: Remote, q: Vec2, x: Vec2, dx: Vec2,
          f_e: Vec2) -> tuple:  # fmt: skip
    """As ``common.coupling.paper.slave``: the delayed master's state as the reference."""
    xd, dxd, ddxd = follow(c, has, r, r.ddx)
    return xd, dxd, ddxd, (0.0, 0.0), 0.0
