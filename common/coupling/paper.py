"""The paper's coupling (Wang et al. 2020): both sides follow the planned path x_d(t); the
master feels the operator's force plus k_fs times the delayed slave task acceleration, and
the ANFIS input's remote half on the master is that acceleration."""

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
    """The master's share at ``t`` [s]: (x_d, dx_d, ddx_d, the force through the channel f_c [N],
    the ANFIS input's remote half, the wave to send, the passivity damper). ``w``: its coupling
    state; ``has``, ``r``: whether it holds a remote state, and that state; ``q``, ``x``, ``dx``:
    its own joint position [rad], task position [m] and velocity [m/s]; ``plan``: x_d(t), dx_d(t),
    ddx_d(t). Every architecture's ``master`` has this signature."""
    f_c = (c.k_fs * r.ddx[0], c.k_fs * r.ddx[1])
    return plan[0], plan[1], plan[2], f_c, r.ddx, (0.0, 0.0), 0.0


@kernel(inline=True)
def slave(c: CouplingK, w: np.ndarray, t: float, has: bool, r: Remote, q: Vec2, x: Vec2, dx: Vec2,
          f_e: Vec2) -> tuple:  # fmt: skip
    """The slave's share at ``t`` [s]: (x_d, dx_d, ddx_d, the wave to send, the passivity damper);
    ``f_e``: the environment's force on it [N], the other arguments as ``master``'s. Here: the
    plan. Every architecture's ``slave`` has this signature."""
    xd, dxd, ddxd = desired(c.path, t)
    return xd, dxd, ddxd, (0.0, 0.0), 0.0
