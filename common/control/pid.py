"""The PID baseline's compensator: a task-space PID on the impedance error x - x_ideal.

x_ideal = x_d + e_ideal, with e_ideal the exact zero-order-hold response of the target
impedance (``common.control.impedance``) to the side's own force, started from the side's
error at its first tick: the same ideal response the metrics measure against, so the PID
drives the impedance error itself to zero. Its integral is clamped to
+-``integral_limit``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from common.control.impedance import IdealK, ImpedanceParams, ideal_coefficients, ideal_step
from common.jit import kernel
from common.layout import Layout
from common.model.arm import Vec2


@dataclass(frozen=True)
class PidParams:
    """Task-space PID on the impedance error: gains (2,) [N/m, N/(m s), N s/m]."""

    kp: tuple[float, float] = (200.0, 200.0)
    ki: tuple[float, float] = (500.0, 500.0)
    kd: tuple[float, float] = (20.0, 20.0)
    integral_limit: float = 0.1

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "kd"):
            if not all(v >= 0.0 for v in getattr(self, name)):
                raise ValueError(f"{name}: gains must be >= 0, got {list(getattr(self, name))!r}")
        if not self.integral_limit > 0.0:
            raise ValueError(f"integral_limit: must be > 0 [m s], got {self.integral_limit!r}")


class PidK(NamedTuple):
    """PID gains (2,) each, the integral's limit [m s], dt [s] and the ideal response's coefficients."""

    kp: Vec2
    ki: Vec2
    kd: Vec2
    integral_limit: float
    dt: float
    ideal: IdealK


# The PID's state: its ideal response (started at the first tick) and integral, and the last
# task force f_ext [N] (held over a missed period).
PID = Layout(("has_ideal", 1), ("ideal_e", 2), ("ideal_de", 2), ("integral", 2), ("last_f", 2))
HAS_IDEAL, IDEAL_E, IDEAL_DE, INTEGRAL, LAST_F = PID.at("has_ideal", "ideal_e", "ideal_de", "integral", "last_f")
PID_STATE = PID.width


def pid_params(p: PidParams, imp: ImpedanceParams, dt: float) -> PidK:
    return PidK(p.kp, p.ki, p.kd, p.integral_limit, dt, ideal_coefficients(imp, dt))


def pid_state() -> np.ndarray:
    return np.zeros(PID_STATE)


@kernel(inline=True)
def _clamp(v: float, lim: float) -> float:
    """min(lim, max(-lim, v)) with Python's semantics (NaN gives -lim)."""
    m = v if v > -lim else -lim
    return m if m < lim else lim


@kernel(inline=True)
def pid_force(k: PidK, s: np.ndarray, e: Vec2, de: Vec2, f_ext: Vec2) -> Vec2:
    """PID force on the impedance error e - e_ideal [N]; e [m], de [m/s], f_ext [N] the side's force."""
    if s[HAS_IDEAL] == 0.0:
        s[IDEAL_E], s[IDEAL_E + 1], s[IDEAL_DE], s[IDEAL_DE + 1] = e[0], e[1], de[0], de[1]
        s[HAS_IDEAL] = 1.0
    lim = k.integral_limit
    err0, err1 = e[0] - s[IDEAL_E], e[1] - s[IDEAL_E + 1]
    derr0, derr1 = de[0] - s[IDEAL_DE], de[1] - s[IDEAL_DE + 1]
    s[INTEGRAL] = _clamp(s[INTEGRAL] + err0 * k.dt, lim)
    s[INTEGRAL + 1] = _clamp(s[INTEGRAL + 1] + err1 * k.dt, lim)
    out = (k.kp[0] * err0 + k.ki[0] * s[INTEGRAL] + k.kd[0] * derr0,
           k.kp[1] * err1 + k.ki[1] * s[INTEGRAL + 1] + k.kd[1] * derr1)  # fmt: skip
    _ideal_step(k, s, f_ext)
    return out


@kernel(inline=True)
def _ideal_step(k: PidK, s: np.ndarray, f: Vec2) -> None:
    ie, ide = ideal_step(k.ideal, (s[IDEAL_E], s[IDEAL_E + 1]), (s[IDEAL_DE], s[IDEAL_DE + 1]), f)
    s[IDEAL_E], s[IDEAL_E + 1], s[IDEAL_DE], s[IDEAL_DE + 1] = ie[0], ie[1], ide[0], ide[1]


@kernel(inline=True)
def pid_applied(s: np.ndarray, f_ext: Vec2) -> None:
    """The task force of this tick [N], held over a missed period by ``pid_hold``."""
    s[LAST_F], s[LAST_F + 1] = f_ext[0], f_ext[1]


@kernel(inline=True)
def pid_hold(k: PidK, s: np.ndarray, periods: int) -> None:
    """``periods`` control periods passed with the torque held: the ideal response goes on."""
    if s[HAS_IDEAL] != 0.0:
        for _ in range(periods):
            _ideal_step(k, s, (s[LAST_F], s[LAST_F + 1]))
