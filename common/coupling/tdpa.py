"""Position-force made passive by the time-domain passivity approach (``common.coupling.passivity``;
Ryu, Kwon and Hannaford, IEEE T-RA 20(2), 2004; Ryu, Artigas and Preusche, Mechatronics 20(7),
2010). The master port takes in the master's velocity and puts out the reflected force
F = k_f f_s,delayed, with power p_m = -F . dx_m into the channel; the slave port takes in the
environment force and puts out the velocity command dx_c = dx_m,delayed + drift
(x_m,delayed - x_sd), with p_s = f_e . dx_c. Each side sends the energy that entered through
its port. When a port would put out more than the other put in (as received), its passivity
controller dissipates the excess: a damper on the master, F - beta dx_m, and a conductance on
the slave, dx_c + gamma f_e. The slave follows x_sd = integral of dx_c (drift =
``tdpa_drift``, inside the observed power, so the compensation cannot break passivity either);
its command steps as packets arrive: no acceleration feed-forward.
"""

from __future__ import annotations

import numpy as np

from common.coupling.base import ENERGY, REF_X, CouplingK, Remote
from common.coupling.passivity import account, damping_gain, excess
from common.jit import kernel
from common.model.arm import Vec2

Plan = tuple[Vec2, Vec2, Vec2]


@kernel(inline=True)
def master_port(c: CouplingK, w: np.ndarray, r: Remote, dx: Vec2) -> tuple[Vec2, float]:
    """The reflected force k_f f_s through the master port's passivity controller, and its
    damper beta [N s/m]: F - beta dx_m, beta dissipating what the port would put out beyond
    what the slave port put in (as received)."""
    f_s = r.f_est if c.estimated else r.f_meas
    f_c = (c.k_f * f_s[0], c.k_f * f_s[1])
    p = -(f_c[0] * dx[0] + f_c[1] * dx[1])
    pc = damping_gain(excess(w, ENERGY, p, c.dt, r.energy[0]), dx[0] * dx[0] + dx[1] * dx[1], c.dt)
    f_c = (f_c[0] - pc * dx[0], f_c[1] - pc * dx[1])
    account(w, ENERGY, -(f_c[0] * dx[0] + f_c[1] * dx[1]), c.dt)
    return f_c, pc


@kernel(inline=True)
def slave_port(c: CouplingK, w: np.ndarray, has: bool, r: Remote, f_e: Vec2) -> tuple[Vec2, Vec2, float]:
    """The slave port: the velocity command dx_c (the delayed master's, with drift compensation,
    through the port's conductance gamma), the reference x_sd it integrates (advanced in ``w``),
    and gamma [m/(N s)]."""
    xd = (w[REF_X], w[REF_X + 1])
    v = (0.0, 0.0)
    if has:
        v = (r.dx[0] + c.tdpa_drift * (r.x[0] - xd[0]), r.dx[1] + c.tdpa_drift * (r.x[1] - xd[1]))
    p = f_e[0] * v[0] + f_e[1] * v[1]
    pc = damping_gain(excess(w, ENERGY, p, c.dt, r.energy[0]), f_e[0] * f_e[0] + f_e[1] * f_e[1], c.dt)
    dxd = (v[0] + pc * f_e[0], v[1] + pc * f_e[1])
    account(w, ENERGY, f_e[0] * dxd[0] + f_e[1] * dxd[1], c.dt)
    w[REF_X], w[REF_X + 1] = xd[0] + c.dt * dxd[0], xd[1] + c.dt * dxd[1]
    return xd, dxd, pc


@kernel(inline=True)
def master(c: CouplingK, w: np.ndarray, t: float, has: bool, r: Remote, q: Vec2, x: Vec2, dx: Vec2,
           plan: Plan) -> tuple:  # fmt: skip
    """As ``common.coupling.paper.master``: the plan, the slave's force through the master port."""
    f_c, pc = master_port(c, w, r, dx)
    return plan[0], plan[1], plan[2], f_c, r.dx, (0.0, 0.0), pc


@kernel(inline=True)
def slave(c: CouplingK, w: np.ndarray, t: float, has: bool, r: Remote, q: Vec2, x: Vec2, dx: Vec2,
          f_e: Vec2) -> tuple:  # fmt: skip
    """As ``common.coupling.paper.slave``: the reference the slave port integrates."""
    xd, dxd, pc = slave_port(c, w, has, r, f_e)
    return xd, dxd, (0.0, 0.0), (0.0, 0.0), pc
