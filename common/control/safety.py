"""What keeps an arm safe when the link or the controller misbehaves.

- A watchdog: when no valid packet from the other side has been accepted for
  ``watchdog_s`` (default 250 ms; none at all since the side started counts
  too), the side is *tripped*: the slave holds its position with damping
  (a joint PD around where it was, with nominal gravity compensation), the
  master stops reflecting force (F_s_hat fails safe to zero; a stale force is
  never replayed). Fresh packets untrip it on their own.
- Joint limits on every torque that reaches an actuator: beyond ``dq_max``
  a damper pushes the joint speed back (``dq_damping``), then each joint's
  torque is clipped to ``tau_max``. Both are counted.

Pure: time is an argument, the state is a small object owned by the side.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple

import numpy as np

from common.jit import kernel
from common.layout import Layout
from common.model.arm import Vec2


@dataclass(frozen=True)
class SafetyParams:
    """watchdog_s [s]; tau_max [N m] and dq_max [rad/s] per joint; hold gains [N m/rad, N m s/rad];
    dq_damping [N m s/rad] beyond dq_max."""

    watchdog_s: float = 0.25
    tau_max: tuple[float, float] = (100.0, 100.0)
    dq_max: tuple[float, float] = (5.0, 5.0)
    dq_damping: tuple[float, float] = (50.0, 50.0)
    hold_kp: tuple[float, float] = (200.0, 200.0)
    hold_kd: tuple[float, float] = (30.0, 30.0)

    def __post_init__(self) -> None:
        if not self.watchdog_s > 0.0:
            raise ValueError(f"watchdog_s: must be > 0 s, got {self.watchdog_s!r}")
        for name in ("tau_max", "dq_max"):
            if not all(v > 0.0 for v in getattr(self, name)):
                raise ValueError(f"{name}: every joint's limit must be > 0, got {list(getattr(self, name))!r}")
        for name in ("dq_damping", "hold_kp", "hold_kd"):
            if not all(v >= 0.0 for v in getattr(self, name)):
                raise ValueError(f"{name}: gains must be >= 0, got {list(getattr(self, name))!r}")

    @cached_property
    def k(self) -> Safety:
        return Safety(self.watchdog_s, self.tau_max, self.dq_max, self.dq_damping, self.hold_kp, self.hold_kd)


class Safety(NamedTuple):
    """The kernel view of ``SafetyParams`` (same fields and units)."""

    watchdog_s: float
    tau_max: Vec2
    dq_max: Vec2
    dq_damping: Vec2
    hold_kp: Vec2
    hold_kd: Vec2


# tripped (0/1), trips so far, ticks spent tripped, whether the start time is set, and that time [s].
WATCHDOG_LAYOUT = Layout(("tripped", 1), ("trips", 1), ("tripped_ticks", 1), ("has_start", 1), ("t_start", 1))
TRIPPED, TRIPS, TRIPPED_TICKS, HAS_START, T_START = WATCHDOG_LAYOUT.at(
    "tripped", "trips", "tripped_ticks", "has_start", "t_start"
)
WATCHDOG_STATE = WATCHDOG_LAYOUT.width
NO_EVENT, TRIPPED_EVENT, RECOVERED_EVENT = 0, 1, 2


@kernel(inline=True)
def watchdog_update(timeout: float, s: np.ndarray, t: float, has_arrival: bool, last_arrival: float) -> int:
    """Advance the watchdog ``s`` to time ``t`` [s]; ``last_arrival`` [s] of the newest
    accepted packet (if ``has_arrival``). Returns TRIPPED_EVENT or RECOVERED_EVENT on a
    transition, else NO_EVENT."""
    if s[HAS_START] == 0.0:
        s[HAS_START], s[T_START] = 1.0, t
    since = t - (last_arrival if has_arrival else s[T_START])
    stale = since > timeout
    event = NO_EVENT
    if stale and s[TRIPPED] == 0.0:
        s[TRIPPED], s[TRIPS], event = 1.0, s[TRIPS] + 1.0, TRIPPED_EVENT
    elif not stale and s[TRIPPED] != 0.0:
        s[TRIPPED], event = 0.0, RECOVERED_EVENT
    s[TRIPPED_TICKS] += s[TRIPPED]
    return event


class Watchdog:
    """Tripped while nothing fresh came from the other side for longer than ``watchdog_s``.

    A view of a state vector (``s``, WATCHDOG_STATE floats), which a side may own."""

    def __init__(self, watchdog_s: float, s: np.ndarray | None = None) -> None:
        self.timeout = watchdog_s
        self.s = np.zeros(WATCHDOG_STATE) if s is None else s

    @property
    def tripped(self) -> bool:
        return bool(self.s[TRIPPED])

    @property
    def trips(self) -> int:
        return int(self.s[TRIPS])

    @property
    def tripped_ticks(self) -> int:
        return int(self.s[TRIPPED_TICKS])

    def update(self, t: float, last_arrival: float | None) -> str | None:
        """Advance to time ``t`` [s]; ``last_arrival`` [s] of the newest accepted packet.

        Returns "tripped" or "recovered" on a transition, else None.
        """
        has = last_arrival is not None
        event = watchdog_update(self.timeout, self.s, t, has, last_arrival if has else 0.0)
        return EVENTS[event]


EVENTS = (None, "tripped", "recovered")


@kernel(inline=True)
def hold_torque(p: Safety, q: Vec2, dq: Vec2, q_hold: Vec2, g_hat: Vec2) -> Vec2:
    """The safe state's torque: gravity compensation plus a damped hold at ``q_hold`` [N m]."""
    return (
        g_hat[0] + p.hold_kp[0] * (q_hold[0] - q[0]) - p.hold_kd[0] * dq[0],
        g_hat[1] + p.hold_kp[1] * (q_hold[1] - q[1]) - p.hold_kd[1] * dq[1],
    )


@kernel(inline=True)
def _limit_joint(p: Safety, i: int, tau: float, dq: float) -> tuple[float, int, int]:
    out, n_dq, n_tau = tau, 0, 0
    over = abs(dq) - p.dq_max[i]
    if over > 0.0:
        out -= p.dq_damping[i] * over * (1.0 if dq > 0 else -1.0)
        n_dq = 1
    m = p.tau_max[i]
    if out > m or out < -m:
        out = m if out > 0 else -m
        n_tau = 1
    elif out != out:  # NaN from a diverged controller: command nothing
        out = 0.0
        n_tau = 1
    return out, n_dq, n_tau


@kernel(inline=True)
def limit(p: Safety, tau: Vec2, dq: Vec2) -> tuple[Vec2, int, int]:
    """Apply the joint-speed damper and the torque clip: (tau [N m], joints speed-limited, joints clipped)."""
    t0, a0, b0 = _limit_joint(p, 0, tau[0], dq[0])
    t1, a1, b1 = _limit_joint(p, 1, tau[1], dq[1])
    return (t0, t1), a0 + a1, b0 + b1
