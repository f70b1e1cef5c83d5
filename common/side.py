"""One side of the teleoperator (master or slave): its arm, its controller, its coupling.

This is *the* step function. The offline simulator and the real-time
processes both call, once per tick at run time ``t``::

    tick = side.control(t, remote)   # remote: newest StateMsg from the other side, or None
    ...publish encode(tick.msg)...
    side.advance()                   # integrate the plant over [t, t + dt]

Coupling (SPEC section 3, the paper's): the master feels the human force and
the reflected force F_s_hat = k_fs * (delayed slave task acceleration); the
slave meets f_e = -k_fe * (delayed master task velocity). The ANFIS input is
the side's own q and that delayed signal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal, NamedTuple

from common.arm import ArmParams, Vec2, task_acceleration, transpose_times
from common.codec import KIND_MASTER, KIND_SLAVE, StateMsg
from common.controller import ControllerParams, ImpedanceController
from common.plant import DisturbanceParams, Plant, WaterParams
from common.safety import SafetyParams, Watchdog, hold_torque, limit
from common.scenario import DesiredPath, HumanForceParams, human_force

Role = Literal["master", "slave"]

# Per-side log columns: (name, width). Units in the README's trace table.
LOG_COLUMNS: tuple[tuple[str, int], ...] = (
    ("q", 2), ("dq", 2), ("x", 2), ("dx", 2), ("ddx", 2), ("tau", 2),
    ("f_ext", 2), ("f_meas", 2), ("f_coupling", 2), ("d_hat", 2), ("d_true", 2),
    ("d_ext", 2), ("f_comp", 2), ("w_norm", 1), ("remote_age", 1), ("safe", 1), ("limited", 1),
)  # fmt: skip


@dataclass(frozen=True)
class SideParams:
    """One arm: true plant, the controller's nominal model, initial state, disturbance, water."""

    arm: ArmParams = field(default_factory=ArmParams)
    nominal: ArmParams = field(default_factory=lambda: ArmParams(m1=0.8, m2=0.8))
    q0: tuple[float, float] = (math.pi / 3, math.pi / 3)
    dq0: tuple[float, float] = (0.0, 0.0)
    disturbance: DisturbanceParams = field(default_factory=DisturbanceParams)
    water: WaterParams = field(default_factory=WaterParams)
    safety: SafetyParams = field(default_factory=SafetyParams)


@dataclass(frozen=True)
class CouplingParams:
    """The paper's signals between the sides: k_fs [kg], k_fe [N s/m], f_h(t)."""

    k_fs: float = 1.0
    k_fe: float = 5.0
    human: HumanForceParams = field(default_factory=HumanForceParams)


class Tick(NamedTuple):
    """What one control tick produced."""

    msg: StateMsg  # the side's state to send to the other side
    log: tuple[float, ...]  # one row of LOG_COLUMNS
    xd: Vec2  # desired position at this tick [m]
    dxd: Vec2  # desired velocity at this tick [m/s]
    event: str | None = None  # "watchdog tripped: ..." / "watchdog recovered: ..." on a transition


class Side:
    """The pure per-side step: plant + controller + coupling on the run's time."""

    def __init__(
        self,
        role: Role,
        params: SideParams,
        coupling: CouplingParams,
        path: DesiredPath,
        controller: str,
        ctrl: ControllerParams,
        dt: float,
        substeps: int = 1,
        run_tag: int = 0,
    ) -> None:
        self.role = role
        self.params = params
        self.coupling = coupling
        self.path = path
        self.dt = dt
        self.run_tag = run_tag
        self.kind = KIND_MASTER if role == "master" else KIND_SLAVE
        self.plant = Plant(params.arm, params.disturbance, params.water, substeps)
        self.controller = ImpedanceController(controller, params.nominal, ctrl, dt)
        self.y = (params.q0[0], params.q0[1], params.dq0[0], params.dq0[1])
        self._t = 0.0
        self._u: Vec2 = (0.0, 0.0)
        self.watchdog = Watchdog(params.safety.watchdog_s)
        self._q_hold: Vec2 = (params.q0[0], params.q0[1])
        self.dq_limited = 0  # joint-ticks under the joint-speed damper
        self.tau_clipped = 0  # joint-ticks with a clipped torque

    def control(self, t: float, remote: StateMsg | None, arrived: float | None = None) -> Tick:
        """Run the controller at time ``t`` [s] against the newest ``remote`` state.

        ``arrived`` [s]: when that state arrived (default: its send time); the
        watchdog trips when nothing newer arrived for ``safety.watchdog_s``.
        """
        self._t = t
        y = self.y
        q, dq = (y[0], y[1]), (y[2], y[3])
        k = self.coupling
        if remote is not None and arrived is None:
            arrived = remote.t
        event = self.watchdog.update(t, arrived)
        safe = self.watchdog.tripped
        if event == "tripped":
            self._q_hold = q
            what = "holding position" if self.role == "slave" else "force reflection off"
            event = f"watchdog tripped: nothing from the {'master' if self.role == 'slave' else 'slave'} " \
                    f"for {self.watchdog.timeout:.3f} s; {what}"  # fmt: skip
        elif event == "recovered":
            event = "watchdog recovered: fresh packets again"
        if safe:
            remote = None  # never act on, or reflect, a stale state
        if self.role == "master":
            f_h = human_force(k.human, t)
            r = remote.ddx if remote is not None else (0.0, 0.0)
            f_coupling = (k.k_fs * r[0], k.k_fs * r[1])
            f_ext = (f_h[0] + f_coupling[0], f_h[1] + f_coupling[1])
            f_meas = f_h
        else:
            r = remote.dx if remote is not None else (0.0, 0.0)
            f_coupling = (-k.k_fe * r[0], -k.k_fe * r[1])
            f_ext = f_meas = f_coupling
        xd, dxd, ddxd = self.path(t)
        out = self.controller.update(q, dq, xd, dxd, ddxd, f_ext, (q[0], q[1], r[0], r[1]))
        nom = self.controller.last_terms
        tau_cmd = out.tau
        sp = self.params.safety
        if safe and self.role == "slave":
            tau_cmd = hold_torque(sp, q, dq, self._q_hold, nom.G)
        tau, n_dq, n_tau = limit(sp, tau_cmd, dq)
        self.dq_limited += n_dq
        self.tau_clipped += n_tau
        if tau != out.tau:
            self.controller.applied(tau, nom.J, f_ext)  # the DOB must see what was really applied

        # What the sensors see, from the true plant: x, dx, and ddx under this torque.
        true = self.plant.terms(q, dq)
        u = self.plant.generalized_force(t, true, tau, f_ext)
        self._u = u
        ddq = self.plant.acceleration(t, true, dq, u)
        x, dx, j = true.x, true.dx, true.J
        ddx = task_acceleration(j, true.dJ, dq, ddq)
        jtf = transpose_times(nom.J, f_ext)
        m, cdq, g = nom.M, nom.Cdq, nom.G
        # What a DOB on the nominal model should see: d plus every model error [N m].
        d_true = (
            m[0] * ddq[0] + m[1] * ddq[1] + cdq[0] + g[0] - tau[0] - jtf[0],
            m[2] * ddq[0] + m[3] * ddq[1] + cdq[1] + g[1] - tau[1] - jtf[1],
        )
        f_est = _solve_transposed(j, out.d_hat)
        # The sequence number is the tick index: monotonic across a restart of
        # the process within one run, so receivers never lock out a newcomer.
        msg = StateMsg(self.kind, round(t / self.dt), t, q, dq, x, dx, ddx, f_meas, f_est, self.run_tag)
        age = t - remote.t if remote is not None else math.nan
        d_ext = self.plant.disturbance(t)
        log = (
            *q, *dq, *x, *dx, *ddx, *tau, *f_ext, *f_meas, *f_coupling, *out.d_hat, *d_true,
            *d_ext, *out.f_comp, out.w_norm, age, float(safe), float(n_dq + n_tau),
        )  # fmt: skip
        return Tick(msg, log, xd, dxd, event)

    def advance(self) -> None:
        """Integrate the plant over one period with the last tick's inputs held.

        Called once after each ``control``; a real-time shell that missed a
        deadline calls it again per missed period (the torque stays held, as
        on a real actuator) before it resumes control.
        """
        self.y = self.plant.step(self._t, self.y, self._u, self.dt)
        self._t += self.dt

    def hold(self) -> None:
        """A missed period (real-time overrun): the plant moves on under the held
        torque and the controller is told, so its filters span the right time."""
        self.advance()
        self.controller.hold(1)

    def finite(self) -> bool:
        return all(math.isfinite(v) for v in self.y)

    def divergence(self, x: Vec2, xd: Vec2, max_joint_speed: float, max_task_error: float) -> str | None:
        """Why this side must stop, or None; ``x``, ``xd`` at the last tick [m].

        The same test offline and live. Comparisons are False for NaN, hence
        the negated forms.
        """
        y = self.y
        if not (abs(y[2]) <= max_joint_speed and abs(y[3]) <= max_joint_speed):
            if not self.finite():
                return f"{self.role} state is not finite"
            return f"{self.role} joint speed above {max_joint_speed} rad/s"
        if not math.isfinite(y[0] + y[1]):
            return f"{self.role} state is not finite"
        if not (x[0] - xd[0]) ** 2 + (x[1] - xd[1]) ** 2 <= max_task_error * max_task_error:
            return f"{self.role} task error above {max_task_error} m"
        return None


def _solve_transposed(j: tuple[float, float, float, float], v: Vec2) -> Vec2:
    """J^-T v (0 at a singularity): a joint disturbance as a task-space force [N]."""
    det = j[0] * j[3] - j[1] * j[2]
    if abs(det) < 1e-9:
        return (0.0, 0.0)
    # J^T = [[j0, j2], [j1, j3]]
    return ((j[3] * v[0] - j[2] * v[1]) / det, (j[0] * v[1] - j[1] * v[0]) / det)
