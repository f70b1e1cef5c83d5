"""Wave variables (Niemeyer and Slotine, IEEE J. Oceanic Eng. 16(1), 1991; the notation of
Niemeyer and Slotine, IJRR 23(9), 2004). With wave impedance b, the master sends
u = sqrt(2b) dx_m - v and feels F_m = b dx_m - sqrt(2b) v (f_ext = f_h - F_m), v being the
slave's returning wave; the slave, pushing on its environment with F_s = -f_e, takes from the
delayed u the velocity dx_w = (sqrt(2b) u - F_s) / b, sends back v = (b dx_w - F_s) / sqrt(2b)
and follows x_sd = integral of dx_sd, with dx_sd = dx_w + drift * (x_m - x_sd) (drift
compensation on the delayed master position, which every packet carries; drift = 0 is the
pure, passive wave channel). Before any wave has arrived, u = v = 0: each side feels the
line's impedance b alone. The received wave steps as packets arrive: no acceleration
feed-forward on the slave.
"""

from __future__ import annotations

import numpy as np

from common.coupling.base import REF_X, CouplingK, Remote
from common.jit import kernel
from common.model.arm import Vec2

Plan = tuple[Vec2, Vec2, Vec2]


@kernel(inline=True)
def line_force(c: CouplingK, has: bool, r: Remote, dx: Vec2) -> tuple[Vec2, Vec2]:
    """The force the wave line puts on the master, -F_m = -(b dx_m - sqrt(2b) v), and the wave
    u = sqrt(2b) dx_m - v it sends (v: the slave's returning wave, 0 before any)."""
    v = r.wave if has else (0.0, 0.0)
    f_m = (c.b * dx[0] - c.sqrt2b * v[0], c.b * dx[1] - c.sqrt2b * v[1])
    return (-f_m[0], -f_m[1]), (c.sqrt2b * dx[0] - v[0], c.sqrt2b * dx[1] - v[1])


@kernel(inline=True)
def line_end(c: CouplingK, w: np.ndarray, has: bool, r: Remote, f_e: Vec2) -> tuple[Vec2, Vec2, Vec2]:
    """The slave's end of the wave line: from the delayed wave u, the velocity dx_w, the returning
    wave v, and the reference x_sd = integral of dx_w + drift (x_m - x_sd) (advanced in ``w``)."""
    u = r.wave if has else (0.0, 0.0)
    f_s = (-f_e[0], -f_e[1])  # the force the slave exerts on its environment
    dxw = ((c.sqrt2b * u[0] - f_s[0]) / c.b, (c.sqrt2b * u[1] - f_s[1]) / c.b)
    wave = ((c.b * dxw[0] - f_s[0]) / c.sqrt2b, (c.b * dxw[1] - f_s[1]) / c.sqrt2b)
    xd = (w[REF_X], w[REF_X + 1])
    corr = (c.drift * (r.x[0] - xd[0]), c.drift * (r.x[1] - xd[1])) if has else (0.0, 0.0)
    dxd = (dxw[0] + corr[0], dxw[1] + corr[1])
    w[REF_X], w[REF_X + 1] = xd[0] + c.dt * dxd[0], xd[1] + c.dt * dxd[1]
    return xd, dxd, wave


@kernel(inline=True)
def master(c: CouplingK, w: np.ndarray, t: float, has: bool, r: Remote, q: Vec2, x: Vec2, dx: Vec2,
           plan: Plan) -> tuple:  # fmt: skip
    """As ``common.coupling.paper.master``: the plan, the wave line's force, the wave u to send."""
    f_c, wave = line_force(c, has, r, dx)
    return plan[0], plan[1], plan[2], f_c, r.dx, wave, 0.0


@kernel(inline=True)
def slave(c: CouplingK, w: np.ndarray, t: float, has: bool, r: Remote, q: Vec2, x: Vec2, dx: Vec2,
          f_e: Vec2) -> tuple:  # fmt: skip
    """As ``common.coupling.paper.slave``: the reference the wave drives, the wave v to send."""
    xd, dxd, wave = line_end(c, w, has, r, f_e)
    return xd, dxd, (0.0, 0.0), wave, 0.0
