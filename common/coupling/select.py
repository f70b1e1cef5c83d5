"""How the two sides are coupled through the channel: the architecture and the slave's environment.

Each side reads the newest state received from the other (``Remote``: what
every packet carries) and makes of it its reference, the force in its
impedance balance, and what it sends back (``Coupled``). Vectors are task
space, (2,) each. ``master_coupling`` and ``slave_coupling`` do what every
architecture shares (the plan, the operator's force, the environment's) and call
the architecture's own ``master`` and ``slave`` kernels, one module each.

``architecture``:

- ``paper`` (``common.coupling.paper``, the default): both sides follow the planned path
  x_d(t); the master feels f_h + k_fs * (delayed slave task acceleration).
- ``position-force``: the slave follows the delayed master x, dx, ddx (before
  the first packet, the master's start point at rest); the master follows
  x_d(t) and feels f_h + k_f * (the slave's measured force, delayed).
- ``wave`` (Niemeyer and Slotine, IEEE J. Oceanic Eng. 16(1), 1991; the
  notation of Niemeyer and Slotine, IJRR 23(9), 2004): with wave impedance b,
  the master sends u = sqrt(2b) dx_m - v and feels F_m = b dx_m - sqrt(2b) v
  (f_ext = f_h - F_m), v being the slave's returning wave; the slave, pushing
  on its environment with F_s = -f_e, takes from the delayed u the velocity
  dx_w = (sqrt(2b) u - F_s) / b, sends back v = (b dx_w - F_s) / sqrt(2b) and
  follows x_sd = integral of dx_sd, with dx_sd = dx_w + drift * (x_m - x_sd)
  (drift compensation on the delayed master position, which every packet
  carries; drift = 0 is the pure, passive wave channel). Before any wave has
  arrived, u = v = 0: each side feels the line's impedance b alone.
- ``pd-damping`` (Nuno, Ortega, Barabanov and Basanez, IEEE T-RO 24(3), 2008;
  Nuno, Basanez and Ortega, Automatica 47, 2011): each side pulls its joints
  toward the other's delayed joint position and injects damping,
  tau = G_hat - K (q - q_remote) - B dq (plus the controller's compensators),
  instead of the impedance law; nothing else is reflected, the operator feels
  the slave through the coupling torque. With delays bounded by T* both ways,
  the teleoperator is stable and the positions converge when
  4 B_m B_s > (T*_m^2 + T*_s^2) K_m K_s (``pd_condition`` checks it at
  start-up, with the same K, B and T* on both sides). Each side's reference
  for the metrics and the ANFIS error is the other's delayed position.
- ``tdpa``: position-force made passive by the time-domain passivity approach
  (``common.coupling.passivity``; Ryu, Kwon and Hannaford 2004; Ryu, Artigas and
  Preusche 2010). The master port takes in the master's velocity and puts out
  the reflected force F = k_f f_s,delayed, with power p_m = -F . dx_m into the
  channel; the slave port takes in the environment force and puts out the
  velocity command dx_c = dx_m,delayed + drift (x_m,delayed - x_sd), with
  p_s = f_e . dx_c. Each side sends the energy that entered through its port.
  When a port would put out more than the other put in (as received), its
  passivity controller dissipates the excess: a damper on the master,
  F - beta dx_m, and a conductance on the slave, dx_c + gamma f_e. The slave
  follows x_sd = integral of dx_c (drift = ``tdpa_drift``, inside the observed
  power, so the compensation cannot break passivity either).

``force_source`` (position-force and tdpa): ``measured``, the slave's force
sensor reads f_e, its impedance law and DOB know it, and the master reflects
it; ``estimated``, force-sensorless teleoperation: the slave has no sensor, its
law and DOB know no external force, so the DOB's estimate d_hat takes in
J^T f_e with the disturbance, and the master reflects f_est = J^-T d_hat
(the slave's controller must have a DOB: ``force_source_error``).

``environment`` (the force f_e the slave meets and measures): ``paper``,
-k_fe * (delayed master task velocity), as printed; ``viscous``,
-k_fe * (the slave's own task velocity); ``wall``, the viscous fluid plus a
stiff wall (``common.coupling.environment``: a spring-damper contact that never pulls,
at ``wall_point`` with ``wall_normal`` pointing into the free side).

The ANFIS input's remote half is the delayed remote velocity (on the paper's
master, the delayed slave acceleration, as in the paper).
"""

from __future__ import annotations

import numpy as np

from common.control.controller import CONTROLLERS
from common.coupling import paper, pd_damping, position_force, tdpa, wave
from common.coupling.base import (
    ENERGY,
    ENV_PAPER,
    ENV_WALL,
    INPUT,
    INPUT_LIVE,
    PAPER,
    PD_DAMPING,
    POSITION_FORCE,
    TDPA,
    Coupled,
    CouplingK,
    CouplingParams,
    Remote,
    sensorless,
)
from common.coupling.environment import wall_force
from common.coupling.passivity import E_IN, E_OUT
from common.coupling.scenario import desired, human_force
from common.jit import kernel
from common.model.arm import Vec2


@kernel(inline=True)
def master_coupling(c: CouplingK, w: np.ndarray, t: float, has: bool, r: Remote, q: Vec2, x: Vec2, dx: Vec2) -> Coupled:
    """The master's reference and forces at ``t`` [s]; ``q``, ``x``, ``dx``: its own
    joint position [rad], task position [m] and velocity [m/s]; ``w``: its coupling state."""
    plan = desired(c.path, t)
    f_h = human_force(c.human, c.path, t, x, dx, (w[INPUT], w[INPUT + 1]), w[INPUT_LIVE] != 0.0)
    if c.arch == PAPER:
        xd, dxd, ddxd, f_c, z, wv, pc = paper.master(c, w, t, has, r, q, x, dx, plan)
    elif c.arch == POSITION_FORCE:
        xd, dxd, ddxd, f_c, z, wv, pc = position_force.master(c, w, t, has, r, q, x, dx, plan)
    elif c.arch == PD_DAMPING:
        xd, dxd, ddxd, f_c, z, wv, pc = pd_damping.master(c, w, t, has, r, q, x, dx, plan)
    elif c.arch == TDPA:
        xd, dxd, ddxd, f_c, z, wv, pc = tdpa.master(c, w, t, has, r, q, x, dx, plan)
    else:
        xd, dxd, ddxd, f_c, z, wv, pc = wave.master(c, w, t, has, r, q, x, dx, plan)
    f_ext = (f_h[0] + f_c[0], f_h[1] + f_c[1])
    q_ref = r.q if has else q
    return Coupled(xd, dxd, ddxd, f_ext, f_ext, f_h, f_c, z, wv, q_ref, (w[ENERGY + E_IN], w[ENERGY + E_OUT]), pc)


@kernel(inline=True)
def slave_coupling(c: CouplingK, w: np.ndarray, t: float, has: bool, r: Remote, q: Vec2, x: Vec2, dx: Vec2) -> Coupled:
    """The slave's reference and environment force at ``t`` [s]; ``q``, ``x``, ``dx``: its
    own joint position [rad], task position [m] and velocity [m/s]; ``w``: its coupling
    state (the reference advanced by one period under ``wave`` and ``tdpa``)."""
    v_env = r.dx if c.env == ENV_PAPER else dx
    f_e = (-c.k_fe * v_env[0], -c.k_fe * v_env[1])
    if c.env == ENV_WALL:
        f_w = wall_force(c.wall_point, c.wall_normal, c.wall_stiffness, c.wall_damping, x, dx)
        f_e = (f_e[0] + f_w[0], f_e[1] + f_w[1])
    if c.arch == PAPER:
        xd, dxd, ddxd, wv, pc = paper.slave(c, w, t, has, r, q, x, dx, f_e)
    elif c.arch == POSITION_FORCE:
        xd, dxd, ddxd, wv, pc = position_force.slave(c, w, t, has, r, q, x, dx, f_e)
    elif c.arch == PD_DAMPING:
        xd, dxd, ddxd, wv, pc = pd_damping.slave(c, w, t, has, r, q, x, dx, f_e)
    elif c.arch == TDPA:
        xd, dxd, ddxd, wv, pc = tdpa.slave(c, w, t, has, r, q, x, dx, f_e)
    else:
        xd, dxd, ddxd, wv, pc = wave.slave(c, w, t, has, r, q, x, dx, f_e)
    energy = (w[ENERGY + E_IN], w[ENERGY + E_OUT])
    known = (0.0, 0.0) if c.sensorless else f_e
    return Coupled(xd, dxd, ddxd, f_e, known, known, f_e, r.dx, wv, r.q if has else q, energy, pc)


def force_source_error(c: CouplingParams, controller: str) -> str | None:
    """Why ``controller`` cannot run this coupling, or None: a force-sensorless slave
    reflects its DOB's estimate, so it needs a controller with a DOB."""
    if sensorless(c) and not (controller in CONTROLLERS and CONTROLLERS[controller].dob):
        with_dob = " or ".join(n for n, k in CONTROLLERS.items() if k.dob)
        return (f"coupling.force_source = 'estimated' reflects the slave's DOB estimate: it needs a controller "
                f"with a DOB ({with_dob}), not {controller!r}")  # fmt: skip
    return None
