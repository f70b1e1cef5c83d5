"""How the two sides are coupled through the channel: the architecture and the slave's environment.

Each side reads the newest state received from the other (``Remote``: what
every packet carries) and makes of it its reference, the force in its
impedance balance, and what it sends back (``Coupled``). Vectors are task
space, (2,) each.

``architecture``:

- ``paper`` (SPEC section 3, the default): both sides follow the planned path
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

import math
from dataclasses import dataclass, field
from typing import Literal, NamedTuple

import numpy as np

from common.checks import non_negative
from common.coupling.environment import wall_force
from common.coupling.passivity import E_IN, E_OUT, PORT, account, damping_gain, excess
from common.coupling.scenario import Human, HumanForceParams, Path, desired, human_force
from common.jit import kernel
from common.layout import Layout
from common.model.arm import Vec2
from common.net.codec import StateMsg

ARCHITECTURES = ("paper", "position-force", "wave", "pd-damping", "tdpa")
ENVIRONMENTS = ("paper", "viscous", "wall")
PAPER, POSITION_FORCE, WAVE, PD_DAMPING, TDPA = 0, 1, 2, 3, 4  # CouplingK.arch
ENV_PAPER, ENV_VISCOUS, ENV_WALL = 0, 1, 2  # CouplingK.env


@dataclass(frozen=True)
class CouplingParams:
    """The signals between the sides (see the module docstring): the paper's k_fs [kg]
    and k_fe [N s/m], f_h(t), the architecture, the slave's environment, the
    position-force feedback gain k_f [-], the wave impedance b [N s/m] and drift
    compensation gain [1/s] of the wave architecture, the pd-damping law's joint
    stiffness K [N m/rad], damping B [N m s/rad] and the delay bound T* [s] its
    stability condition is checked against, the tdpa slave's drift gain [1/s], where
    the reflected force comes from (``force_source``), and the wall of the ``wall``
    environment: a point on it [m], its normal into the free side, its contact
    stiffness [N/m] and damping [N s/m] (defaults: the line y = 1.9 m, which the
    default path would cross by 3.2 cm; 2 kN/m, stiff against the impedance's 100 N/m)."""

    k_fs: float = 1.0
    k_fe: float = 5.0
    human: HumanForceParams = field(default_factory=HumanForceParams)
    architecture: Literal["paper", "position-force", "wave", "pd-damping", "tdpa"] = "paper"
    environment: Literal["paper", "viscous", "wall"] = "paper"
    k_f: float = 1.0
    wave_impedance: float = 10.0
    wave_drift: float = 1.0
    pd_stiffness: float = 50.0
    pd_damping: float = 10.0
    pd_delay_bound: float = 0.2
    tdpa_drift: float = 1.0
    force_source: Literal["measured", "estimated"] = "measured"
    wall_point: tuple[float, float] = (0.0, 1.9)
    wall_normal: tuple[float, float] = (0.0, -1.0)
    wall_stiffness: float = 2000.0
    wall_damping: float = 20.0

    def __post_init__(self) -> None:
        if self.architecture not in ARCHITECTURES:
            raise ValueError(f"architecture: must be one of {', '.join(ARCHITECTURES)}, got {self.architecture!r}")
        if self.environment not in ENVIRONMENTS:
            raise ValueError(f"environment: must be one of {', '.join(ENVIRONMENTS)}, got {self.environment!r}")
        non_negative(self, "k_fs", "k_fe", "k_f", "wave_drift", "pd_stiffness", "pd_damping", "pd_delay_bound",
                     "tdpa_drift")  # fmt: skip
        if not math.hypot(*self.wall_normal) > 0.0:
            raise ValueError(f"wall_normal: must be a nonzero vector, got {list(self.wall_normal)!r}")
        non_negative(self, "wall_stiffness", "wall_damping")
        if self.force_source not in ("measured", "estimated"):
            raise ValueError(f"force_source: must be 'measured' or 'estimated', got {self.force_source!r}")
        if not self.wave_impedance > 0.0:
            raise ValueError(f"wave_impedance: must be > 0 [N s/m], got {self.wave_impedance!r}")


class CouplingK(NamedTuple):
    """The kernel view of ``CouplingParams`` for one side, with x_d(t) and the period dt [s]."""

    arch: int
    env: int
    k_fs: float
    k_fe: float
    k_f: float
    b: float
    sqrt2b: float
    drift: float
    tdpa_drift: float
    estimated: bool
    wall_point: Vec2
    wall_normal: Vec2
    wall_stiffness: float
    wall_damping: float
    human: Human
    path: Path
    dt: float


def coupling_params(c: CouplingParams, path: Path, dt: float) -> CouplingK:
    b = c.wave_impedance
    n = math.hypot(*c.wall_normal)
    return CouplingK(ARCHITECTURES.index(c.architecture), ENVIRONMENTS.index(c.environment), c.k_fs, c.k_fe,
                     c.k_f, b, math.sqrt(2.0 * b), c.wave_drift, c.tdpa_drift,
                     c.force_source == "estimated", c.wall_point, (c.wall_normal[0] / n, c.wall_normal[1] / n),
                     c.wall_stiffness, c.wall_damping, c.human.k, path, dt)  # fmt: skip


class Remote(NamedTuple):
    """The newest state received from the other side: joint position [rad], task position
    [m], velocity [m/s], acceleration [m/s^2], measured and estimated force [N] and wave
    variable [sqrt(W)], and the energy that entered and left the channel through its port
    (E_in, E_out) [J]."""

    q: Vec2
    x: Vec2
    dx: Vec2
    ddx: Vec2
    f_meas: Vec2
    f_est: Vec2
    wave: Vec2
    energy: Vec2


def remote_of(m: StateMsg) -> Remote:
    """The coupling's view of a received packet."""
    return Remote(m.q, m.x, m.dx, m.ddx, m.f_meas, m.f_est, m.wave, m.energy)


class Coupled(NamedTuple):
    """One side's share of the coupling at one tick."""

    xd: Vec2  # reference position [m]
    dxd: Vec2  # reference velocity [m/s]
    ddxd: Vec2  # reference acceleration [m/s^2]
    f_ext: Vec2  # the task force acting on the true arm [N]
    f_known: Vec2  # the part the side's law and DOB know: f_ext, or nothing on a sensorless slave [N]
    f_meas: Vec2  # what the side's force sensor reads (sent): f_h on the master, f_e or 0 on the slave [N]
    f_coupling: Vec2  # the part of f_ext that came through the channel (master) or from the environment (slave)
    z: Vec2  # the remote half of the ANFIS input
    wave: Vec2  # wave variable to send (zero outside the wave architecture)
    q_ref: Vec2  # the joint position the pd-damping law pulls toward [rad]
    energy: Vec2  # E_in, E_out of this side's channel port so far (tdpa) [J]
    pc: float  # the passivity controller's damper this tick: beta [N s/m] (master), gamma [m/(N s)] (slave)


# Layout of a side's coupling state (float64): the slave's integrated reference
# x_sd [m] (wave, tdpa), then its port's energies (tdpa; common.coupling.passivity), then the
# master's live operator input u (2) and whether it is live (1; ``set_operator_input``).
COUPLING_LAYOUT = Layout(("ref_x", 2), ("energy", PORT.width), ("input", 2), ("input_live", 1))
REF_X, ENERGY, INPUT, INPUT_LIVE = COUPLING_LAYOUT.at("ref_x", "energy", "input", "input_live")
COUPLING_STATE = COUPLING_LAYOUT.width


def set_operator_input(w: np.ndarray, u: Vec2 | None) -> None:
    """Write the input device's reading ``u`` (2,) [-], clipped to [-1, 1], into the coupling
    state ``w``; None (or a non-finite reading) marks it not live: the model takes over."""
    if u is None or not (math.isfinite(u[0]) and math.isfinite(u[1])):
        w[INPUT_LIVE] = 0.0
        return
    w[INPUT], w[INPUT + 1] = min(1.0, max(-1.0, u[0])), min(1.0, max(-1.0, u[1]))
    w[INPUT_LIVE] = 1.0


def coupling_state(x0: Vec2) -> np.ndarray:
    """A side's coupling state: the reference starts at its own initial position ``x0`` [m]."""
    w = np.zeros(COUPLING_STATE)
    w[REF_X : REF_X + 2] = x0
    return w


@kernel(inline=True)
def no_remote() -> Remote:
    """What a side's coupling reads when it has no remote state: zeros (ignored unless ``has_remote``)."""
    z = (0.0, 0.0)
    return Remote(z, z, z, z, z, z, z, z)


@kernel(inline=True)
def _tdpa_master(c: CouplingK, w: np.ndarray, r: Remote, dx: Vec2) -> tuple[Vec2, float]:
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
def _wave_master(c: CouplingK, has: bool, r: Remote, dx: Vec2) -> tuple[Vec2, Vec2]:
    """The force the wave line puts on the master, -F_m = -(b dx_m - sqrt(2b) v), and the wave
    u = sqrt(2b) dx_m - v it sends (v: the slave's returning wave, 0 before any)."""
    v = r.wave if has else (0.0, 0.0)
    f_m = (c.b * dx[0] - c.sqrt2b * v[0], c.b * dx[1] - c.sqrt2b * v[1])
    return (-f_m[0], -f_m[1]), (c.sqrt2b * dx[0] - v[0], c.sqrt2b * dx[1] - v[1])


@kernel(inline=True)
def _tdpa_slave(c: CouplingK, w: np.ndarray, has: bool, r: Remote, f_e: Vec2) -> tuple[Vec2, Vec2, float]:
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
def _wave_slave(c: CouplingK, w: np.ndarray, has: bool, r: Remote, f_e: Vec2) -> tuple[Vec2, Vec2, Vec2]:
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
def master_coupling(c: CouplingK, w: np.ndarray, t: float, has: bool, r: Remote, q: Vec2, x: Vec2, dx: Vec2) -> Coupled:
    """The master's reference and forces at ``t`` [s]; ``q``, ``x``, ``dx``: its own
    joint position [rad], task position [m] and velocity [m/s]; ``w``: its coupling state."""
    xd, dxd, ddxd = desired(c.path, t)
    f_h = human_force(c.human, c.path, t, x, dx, (w[INPUT], w[INPUT + 1]), w[INPUT_LIVE] != 0.0)
    z = r.dx
    wave = (0.0, 0.0)
    q_ref = r.q if has else q
    pc = 0.0
    if c.arch == PD_DAMPING:
        f_c = (0.0, 0.0)
        if has:
            xd, dxd, ddxd = r.x, r.dx, (0.0, 0.0)
    elif c.arch == PAPER:
        f_c = (c.k_fs * r.ddx[0], c.k_fs * r.ddx[1])
        z = r.ddx
    elif c.arch == POSITION_FORCE:
        f_s = r.f_est if c.estimated else r.f_meas
        f_c = (c.k_f * f_s[0], c.k_f * f_s[1])
    elif c.arch == TDPA:
        f_c, pc = _tdpa_master(c, w, r, dx)
    else:
        f_c, wave = _wave_master(c, has, r, dx)
    f_ext = (f_h[0] + f_c[0], f_h[1] + f_c[1])
    return Coupled(xd, dxd, ddxd, f_ext, f_ext, f_h, f_c, z, wave, q_ref, (w[ENERGY + E_IN], w[ENERGY + E_OUT]), pc)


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
    wave = (0.0, 0.0)
    pc = 0.0
    if c.arch == PAPER:
        xd, dxd, ddxd = desired(c.path, t)
    elif c.arch == POSITION_FORCE or c.arch == PD_DAMPING:
        if has:
            xd, dxd, ddxd = r.x, r.dx, (r.ddx if c.arch == POSITION_FORCE else (0.0, 0.0))
        else:  # nothing from the master yet: hold where the master starts
            xd, dxd, ddxd = desired(c.path, 0.0)[0], (0.0, 0.0), (0.0, 0.0)
    elif c.arch == TDPA:
        xd, dxd, pc = _tdpa_slave(c, w, has, r, f_e)
        ddxd = (0.0, 0.0)  # the command steps as packets arrive: no acceleration feed-forward
    else:
        xd, dxd, wave = _wave_slave(c, w, has, r, f_e)
        ddxd = (0.0, 0.0)  # the received wave steps as packets arrive: no acceleration feed-forward
    energy = (w[ENERGY + E_IN], w[ENERGY + E_OUT])
    sensorless = c.estimated and (c.arch == POSITION_FORCE or c.arch == TDPA)
    known = (0.0, 0.0) if sensorless else f_e
    return Coupled(xd, dxd, ddxd, f_e, known, known, f_e, r.dx, wave, r.q if has else q, energy, pc)


def force_source_error(c: CouplingParams, controller: str) -> str | None:
    """Why ``controller`` cannot run this coupling, or None: a force-sensorless slave
    reflects its DOB's estimate, so it needs a controller with a DOB."""
    sensorless = c.force_source == "estimated" and c.architecture in ("position-force", "tdpa")
    if sensorless and controller not in ("anfis-dob", "dob"):
        return (f"coupling.force_source = 'estimated' reflects the slave's DOB estimate: it needs a controller "
                    f"with a DOB (anfis-dob or dob), not {controller!r}")  # fmt: skip
    return None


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
