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

from common.arm import Vec2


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


class Watchdog:
    """Tripped while nothing fresh came from the other side for longer than ``watchdog_s``."""

    def __init__(self, watchdog_s: float) -> None:
        self.timeout = watchdog_s
        self.tripped = False
        self.trips = 0
        self.tripped_ticks = 0
        self._t_start: float | None = None

    def update(self, t: float, last_arrival: float | None) -> str | None:
        """Advance to time ``t`` [s]; ``last_arrival`` [s] of the newest accepted packet.

        Returns "tripped" or "recovered" on a transition, else None.
        """
        if self._t_start is None:
            self._t_start = t
        since = t - (last_arrival if last_arrival is not None else self._t_start)
        stale = since > self.timeout
        event = None
        if stale and not self.tripped:
            self.tripped, self.trips, event = True, self.trips + 1, "tripped"
        elif not stale and self.tripped:
            self.tripped, event = False, "recovered"
        self.tripped_ticks += self.tripped
        return event


def hold_torque(p: SafetyParams, q: Vec2, dq: Vec2, q_hold: Vec2, g_hat: Vec2) -> Vec2:
    """The safe state's torque: gravity compensation plus a damped hold at ``q_hold`` [N m]."""
    return (
        g_hat[0] + p.hold_kp[0] * (q_hold[0] - q[0]) - p.hold_kd[0] * dq[0],
        g_hat[1] + p.hold_kp[1] * (q_hold[1] - q[1]) - p.hold_kd[1] * dq[1],
    )


def limit(p: SafetyParams, tau: Vec2, dq: Vec2) -> tuple[Vec2, int, int]:
    """Apply the joint-speed damper and the torque clip: (tau [N m], joints speed-limited, joints clipped)."""
    out = [tau[0], tau[1]]
    n_dq = n_tau = 0
    for i in range(2):
        over = abs(dq[i]) - p.dq_max[i]
        if over > 0.0:
            out[i] -= p.dq_damping[i] * over * (1.0 if dq[i] > 0 else -1.0)
            n_dq += 1
        m = p.tau_max[i]
        if out[i] > m or out[i] < -m:
            out[i] = m if out[i] > 0 else -m
            n_tau += 1
        elif out[i] != out[i]:  # NaN from a diverged controller: command nothing
            out[i] = 0.0
            n_tau += 1
    return (out[0], out[1]), n_dq, n_tau
