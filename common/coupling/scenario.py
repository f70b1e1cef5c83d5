"""The exogenous signals both sides share: the planned path and the operator's force.

Both are pure functions of the run's time ``t`` [s], so two processes that
share the time origin agree on them without talking.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Literal, NamedTuple

from common.checks import non_negative
from common.jit import kernel
from common.model.arm import Vec2


@dataclass(frozen=True)
class PathParams:
    """Desired task path x_d(t) (the paper prints none: docs/model.md).

    ``circle``: radius [m] at angular rate omega [rad/s], counter-clockwise,
    starting at the arm's initial end-effector position; ``hold``: stay there.
    """

    kind: Literal["circle", "hold"] = "circle"
    radius: float = 0.2
    omega: float = 0.5

    def __post_init__(self) -> None:
        if self.kind not in ("circle", "hold"):
            raise ValueError(f"kind: must be 'circle' or 'hold', got {self.kind!r}")
        if not self.radius >= 0.0:
            raise ValueError(f"radius: must be >= 0, got {self.radius!r}")


@dataclass(frozen=True)
class HumanForceParams:
    """The operator's force on the master, f_h [N].

    ``open-loop`` (the paper's): f_h(t) = offset + amplitude * sin(omega t),
    10 (1 + sin 0.1 t) along x by default. ``spring-damper``: a hand that pulls
    the master toward the planned path as the operator means it, a reaction
    time late: f_h = stiffness (x_d(t - reaction_s) - x_m) + damping
    (dx_d(t - reaction_s) - dx_m), plus the open-loop terms (offset, amplitude:
    set them to 0 for the hand alone). The hand's own stiffness and damping act
    at once on the master it holds; only the operator's intent lags. Defaults:
    200 N/m and 10 N s/m, the low end of a relaxed human hand's measured
    impedance (Tsuji et al., Biol. Cybern. 72, 1995: 200-700 N/m, 5-20 N s/m),
    and a 0.15 s visuomotor reaction time. ``chirp``: the open-loop force with
    the sine swept in frequency, for measuring transparency (Lawrence 1993):
    f_h = offset + amplitude * sin(phi(t)), phi a logarithmic sweep from
    ``chirp_f0`` to ``chirp_f1`` [Hz] over ``chirp_s`` [s] (then ``chirp_f1``
    on): phi(t) = 2 pi f0 L (e^(t/L) - 1), L = chirp_s / ln(f1/f0).
    ``device``: a live operator. The master process reads an input device (a
    gamepad stick or a mouse, normalized to u in [-1, 1]^2; ``master.opinput``)
    and the hand pulls toward the start of the path offset by it:
    f_h = stiffness (x_d(0) + device_range * u - x_m) - damping dx_m, plus the
    open-loop terms. While no device input is live (none found, unplugged, or
    offline), the hand falls back to the ``spring-damper`` model.
    """

    offset: tuple[float, float] = (10.0, 0.0)
    amplitude: tuple[float, float] = (10.0, 0.0)
    omega: float = 0.1
    model: Literal["open-loop", "spring-damper", "chirp", "device"] = "open-loop"
    stiffness: float = 200.0
    damping: float = 10.0
    reaction_s: float = 0.15
    chirp_f0: float = 0.1
    chirp_f1: float = 5.0
    chirp_s: float = 20.0
    device_range: tuple[float, float] = (0.3, 0.3)

    def __post_init__(self) -> None:
        if self.model not in ("open-loop", "spring-damper", "chirp", "device"):
            raise ValueError(f"model: must be 'open-loop', 'spring-damper', 'chirp' or 'device', got {self.model!r}")
        if not all(0.0 <= r <= 2.0 for r in self.device_range):
            raise ValueError(f"device_range: each must be in [0, 2] m, got {list(self.device_range)!r}")
        non_negative(self, "stiffness", "damping", "reaction_s")
        if not 0.0 < self.chirp_f0 <= self.chirp_f1 <= 100.0:
            raise ValueError(f"chirp_f0, chirp_f1: need 0 < chirp_f0 <= chirp_f1 <= 100 Hz, "
                             f"got {self.chirp_f0!r}, {self.chirp_f1!r}")  # fmt: skip
        if not self.chirp_s > 0.0:
            raise ValueError(f"chirp_s: must be > 0 s, got {self.chirp_s!r}")
        if self.model == "chirp" and not any(self.amplitude):
            raise ValueError("amplitude: the chirp operator needs a non-zero amplitude (its force and direction)")

    @cached_property
    def k(self) -> Human:
        ratio = math.log(self.chirp_f1 / self.chirp_f0)
        return Human(self.offset, self.amplitude, self.omega, self.model in ("spring-damper", "device"),
                     self.stiffness, self.damping, self.reaction_s, self.model == "chirp", self.chirp_f0,
                     self.chirp_f1, self.chirp_s, self.chirp_s / ratio if ratio > 0.0 else 0.0,
                     self.model == "device", self.device_range)  # fmt: skip


class Human(NamedTuple):
    """The kernel view of ``HumanForceParams``."""

    offset: Vec2
    amplitude: Vec2
    omega: float
    hand: bool
    stiffness: float
    damping: float
    reaction_s: float
    chirp: bool
    f0: float
    f1: float
    chirp_s: float
    chirp_l: float  # chirp_s / ln(f1 / f0) [s]; 0 for a constant frequency
    device: bool
    device_range: Vec2  # [m] per unit of device input


@kernel
def chirp_phase(p: Human, t: float) -> float:
    """The phase phi(t) [rad] of the logarithmic sweep of ``p`` at ``t`` [s]."""
    if p.chirp_l == 0.0:
        return 2.0 * math.pi * p.f0 * t
    if t <= p.chirp_s:
        return 2.0 * math.pi * p.f0 * p.chirp_l * (math.exp(t / p.chirp_l) - 1.0)
    return 2.0 * math.pi * (p.f0 * p.chirp_l * (math.exp(p.chirp_s / p.chirp_l) - 1.0) + p.f1 * (t - p.chirp_s))


class Path(NamedTuple):
    """The kernel view of a path: still (``hold``) or a circle of ``radius`` [m] at
    ``omega`` [rad/s] about ``centre`` [m]."""

    hold: bool
    centre: Vec2
    radius: float
    omega: float


class DesiredPath:
    """x_d(t), dx_d(t), ddx_d(t) in task space [m, m/s, m/s^2]."""

    def __init__(self, params: PathParams, x0: Vec2) -> None:
        self.p = params
        self.centre = (x0[0] - params.radius, x0[1]) if params.kind == "circle" else (x0[0], x0[1])
        self.k = Path(params.kind == "hold" or params.radius == 0.0, self.centre, params.radius, params.omega)

    def __call__(self, t: float) -> tuple[Vec2, Vec2, Vec2]:
        return desired(self.k, t)


@kernel(inline=True)
def desired(p: Path, t: float) -> tuple[Vec2, Vec2, Vec2]:
    """x_d(t), dx_d(t), ddx_d(t) in task space [m, m/s, m/s^2]."""
    if p.hold:
        return p.centre, (0.0, 0.0), (0.0, 0.0)
    c, s = math.cos(p.omega * t), math.sin(p.omega * t)
    r, w = p.radius, p.omega
    return (
        (p.centre[0] + r * c, p.centre[1] + r * s),
        (-r * w * s, r * w * c),
        (-r * w * w * c, -r * w * w * s),
    )


@kernel(inline=True)
def human_force(p: Human, path: Path, t: float, x: Vec2, dx: Vec2, u: Vec2, live: bool) -> Vec2:
    """The operator's force on the master at ``t`` [s], (2,) [N]; ``x``, ``dx``: the
    master's task position [m] and velocity [m/s] (used by the hand models only);
    ``u`` (2,) [-]: the input device's reading, used when ``live``."""
    s = math.sin(chirp_phase(p, t)) if p.chirp else math.sin(p.omega * t)
    f = (p.offset[0] + p.amplitude[0] * s, p.offset[1] + p.amplitude[1] * s)
    if p.device and live:
        x0 = desired(path, 0.0)[0]
        g = (x0[0] + p.device_range[0] * u[0], x0[1] + p.device_range[1] * u[1])
        f = (f[0] + p.stiffness * (g[0] - x[0]) - p.damping * dx[0],
             f[1] + p.stiffness * (g[1] - x[1]) - p.damping * dx[1])  # fmt: skip
    elif p.hand:
        xi, dxi, _ = desired(path, max(0.0, t - p.reaction_s))
        f = (f[0] + p.stiffness * (xi[0] - x[0]) + p.damping * (dxi[0] - dx[0]),
             f[1] + p.stiffness * (xi[1] - x[1]) + p.damping * (dxi[1] - dx[1]))  # fmt: skip
    return f
