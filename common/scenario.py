"""The exogenous signals both sides share: the planned path and the operator's force.

Both are pure functions of the run's time ``t`` [s], so two processes that
share the time origin agree on them without talking.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Literal, NamedTuple

from common.arm import Vec2
from common.jit import kernel


@dataclass(frozen=True)
class PathParams:
    """Desired task path x_d(t) (SPEC section 3; the paper prints none).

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
    """f_h(t) = offset + amplitude * sin(omega t) [N] (paper: 10 (1 + sin 0.1 t) along x)."""

    offset: tuple[float, float] = (10.0, 0.0)
    amplitude: tuple[float, float] = (10.0, 0.0)
    omega: float = 0.1

    @cached_property
    def k(self) -> Human:
        return Human(self.offset, self.amplitude, self.omega)


class Human(NamedTuple):
    """The kernel view of ``HumanForceParams``."""

    offset: Vec2
    amplitude: Vec2
    omega: float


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


@kernel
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


@kernel
def human_force(p: Human, t: float) -> Vec2:
    """The operator's open-loop force on the master f_h(t), (2,) [N]."""
    s = math.sin(p.omega * t)
    return (p.offset[0] + p.amplitude[0] * s, p.offset[1] + p.amplitude[1] * s)
