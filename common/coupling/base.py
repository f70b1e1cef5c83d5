"""What every coupling architecture works with: the coupling's parameters and kernel view,
the state each side receives (``Remote``) and keeps (its coupling state), and what each
side's coupling gives its controller (``Coupled``).

The architectures themselves (``common.coupling.paper``, ``position_force``, ``wave``,
``pd_damping``, ``tdpa``) are chosen at run time by ``CouplingK.arch``, an index into
ARCHITECTURES; ``common.coupling.select`` calls the one a run uses. Vectors are task
space, (2,) each.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal, NamedTuple

import numpy as np

from common.checks import non_negative
from common.coupling.passivity import PORT
from common.coupling.scenario import Human, HumanForceParams, Path
from common.jit import kernel
from common.layout import Layout
from common.model.arm import Vec2
from common.net.codec import StateMsg

# The architectures, by name: CouplingK.arch is the index of one (``common.coupling.select``
# dispatches on it). REFLECTS_FORCE: those whose master feels the slave's force, which a
# force-sensorless slave estimates.
ARCHITECTURES = ("paper", "position-force", "wave", "pd-damping", "tdpa")
PAPER, POSITION_FORCE, WAVE, PD_DAMPING, TDPA = range(len(ARCHITECTURES))
REFLECTS_FORCE = ("position-force", "tdpa")
ENVIRONMENTS = ("paper", "viscous", "wall")
ENV_PAPER, ENV_VISCOUS, ENV_WALL = range(len(ENVIRONMENTS))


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
    architecture: str = "paper"  # one of ARCHITECTURES
    environment: str = "paper"  # one of ENVIRONMENTS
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
            raise ValueError(f"architecture: must be one of {', '.join(map(repr, ARCHITECTURES))}, "
                             f"got {self.architecture!r}")  # fmt: skip
        if self.environment not in ENVIRONMENTS:
            raise ValueError(f"environment: must be one of {', '.join(map(repr, ENVIRONMENTS))}, "
                             f"got {self.environment!r}")  # fmt: skip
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
    sensorless: bool  # the slave has no force sensor: it knows no f_e, and reflects its DOB's estimate
    wall_point: Vec2
    wall_normal: Vec2
    wall_stiffness: float
    wall_damping: float
    human: Human
    path: Path
    dt: float


def coupling_params(c: CouplingParams, path: Path, dt: float) -> CouplingK:
    """The kernel view of ``c`` for a side following ``path``, period ``dt`` [s]."""
    b = c.wave_impedance
    n = math.hypot(*c.wall_normal)
    return CouplingK(ARCHITECTURES.index(c.architecture), ENVIRONMENTS.index(c.environment), c.k_fs, c.k_fe,
                     c.k_f, b, math.sqrt(2.0 * b), c.wave_drift, c.tdpa_drift, c.force_source == "estimated",
                     sensorless(c), c.wall_point, (c.wall_normal[0] / n, c.wall_normal[1] / n),
                     c.wall_stiffness, c.wall_damping, c.human.k, path, dt)  # fmt: skip


def sensorless(c: CouplingParams) -> bool:
    """Whether the slave runs without a force sensor: ``force_source = "estimated"`` under an
    architecture that reflects the slave's force (REFLECTS_FORCE)."""
    return c.force_source == "estimated" and c.architecture in REFLECTS_FORCE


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
