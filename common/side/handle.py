"""The handle the real-time processes (and the stepped simulator) drive one side through.

``Side`` owns a side's kernel parameters and state (``common.side.step``) and
calls them through numba entry points, one compiled call per tick at run
time ``t``::

    event, code = side.step(t, receiver.newest, row, max_joint_speed, max_task_error)
    ...publish side.packet.seal(seq)...   # the state to send, written in place

``Side.control`` and ``Side.advance`` are the same kernels as two calls with
Python values (a ``StateMsg`` in, a ``Tick`` out), for tools and tests; a test
holds the two paths equal bit for bit.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from common.control.controller import ControllerParams
from common.control.safety import RECOVERED_EVENT, TRIPPED_EVENT, Watchdog
from common.coupling.base import COUPLING_STATE, CouplingParams, Remote, no_remote, remote_of, set_operator_input
from common.coupling.scenario import DesiredPath
from common.jit import entry, handle
from common.model.arm import Vec2, elbow_position
from common.net.codec import KIND_MASTER, KIND_SLAVE, N_FIELDS, Packet, StateMsg, fields
from common.side.step import (
    COUPLING,
    DQ_LIMITED,
    LOG_WIDTH,
    ROW_WIDTH,
    TAU_CLIPPED,
    WATCHDOG,
    Role,
    SideK,
    SideParams,
    SideState,
    TickOut,
    Y,
    divergence_code,
    divergence_reason,
    log_views,
    safety_of,
    side_advance,
    side_control,
    side_hold,
    side_params,
    side_step,
)


class Tick(NamedTuple):
    """What one control tick produced."""

    msg: StateMsg  # the side's state to send to the other side
    log: tuple[float, ...]  # one row of LOG_COLUMNS
    xd: Vec2  # desired position at this tick [m]
    dxd: Vec2  # desired velocity at this tick [m/s]
    event: str | None = None  # "watchdog tripped: ..." / "watchdog recovered: ..." on a transition


# Entry points for a caller outside compiled code: the parameters and the state come as
# one pair in a one-element list (a numba typed list when compiled), which crosses into
# compiled code as one pointer, where a nested NamedTuple costs ~25 us. One list type for
# every entry: numba compiles each list type's methods once (~7 s cold on 2 cores).
Pair = list[tuple[SideK, SideState]]


@entry
def control_entry(h: Pair, t: float, has: bool, r: Remote, r_t: float, at: float, log: np.ndarray) -> TickOut:
    k, st = h[0]
    metric, trace = log_views(log)
    return side_control(k, st, t, has, r, r_t, at, metric, trace)


@entry
def step_entry(
    h: Pair, t: float, has: bool, f: np.ndarray, at: float, row: np.ndarray,
    tx: np.ndarray, vmax: float, emax: float,
) -> tuple[int, int]:  # fmt: skip
    k, st = h[0]
    return side_step(k, st, t, has, f, at, row, tx, vmax, emax)


@entry
def advance_entry(h: Pair) -> None:
    k, st = h[0]
    side_advance(k, st)


@entry
def hold_entry(h: Pair) -> None:
    k, st = h[0]
    side_hold(k, st)


NO_FIELDS = np.zeros(N_FIELDS)  # the fields ``side_step`` gets when there is no remote state
NO_FIELDS.flags.writeable = False  # read-only like a received packet's, so one compiled version serves both


class Side:
    """A handle on one side's kernels, parameters and state, for the real-time processes."""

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
        self.k, self.st = side_params(role, params, coupling, path, controller, ctrl, dt, substeps)
        self.watchdog = Watchdog(params.safety.watchdog_s, self.st.s[WATCHDOG:])
        self._log = np.zeros(LOG_WIDTH)
        self.handle: Pair = handle((self.k, self.st))  # what the entry points take (sharing ``st``'s arrays)
        self.packet = Packet(self.kind, run_tag)  # the state ``step`` sends, written in place

    @property
    def y(self) -> tuple[float, float, float, float]:
        """Plant state (q, dq) [rad, rad/s]."""
        s = self.st.s
        return (float(s[Y]), float(s[Y + 1]), float(s[Y + 2]), float(s[Y + 3]))

    @property
    def dq_limited(self) -> int:
        """Joint-ticks under the joint-speed damper."""
        return int(self.st.s[DQ_LIMITED])

    @property
    def tau_clipped(self) -> int:
        """Joint-ticks with a clipped torque."""
        return int(self.st.s[TAU_CLIPPED])

    def control(self, t: float, remote: StateMsg | None, arrived: float | None = None) -> Tick:
        """Run the controller at time ``t`` [s] against the newest ``remote`` state.

        ``arrived`` [s]: when that state arrived (default: its send time); the
        watchdog trips when nothing newer arrived for ``safety.watchdog_s``.
        """
        if remote is None:
            has, r, r_t, at = False, no_remote(), 0.0, 0.0
        else:
            has, r, r_t = True, remote_of(remote), remote.t
            at = remote.t if arrived is None else arrived
        o = control_entry(self.handle, t, has, r, r_t, at, self._log)
        event = self.event_text(o.event)
        msg = StateMsg(self.kind, self.seq(t), t, o.q, o.dq, o.x, o.dx, o.ddx, o.f_meas, o.f_est, self.run_tag,
                       o.wave, o.energy)  # fmt: skip
        return Tick(msg, tuple(self._log.tolist()), o.xd, o.dxd, event)

    def step(self, t: float, newest: tuple[np.ndarray, float] | None, row: np.ndarray, max_joint_speed: float,
             max_task_error: float) -> tuple[int, int]:  # fmt: skip
        """One period in one compiled call (``side_step``): control at ``t`` [s] against
        ``newest`` (a ``Receiver.newest``: the remote packet's fields and its arrival [s], or
        None), the state to send into ``packet`` (seal it with ``seq(t)``), the plant over
        [t, t + dt]. ``row`` (ROW_WIDTH,) gets LOG_COLUMNS, x_d, dx_d. Returns (watchdog
        event, divergence code): see ``event_text`` and ``common.side.step.divergence_reason``."""
        if newest is None:
            f, at, has = NO_FIELDS, 0.0, False
        else:
            (f, at), has = newest, True
        return step_entry(self.handle, t, has, f, at, row, self.packet.fields, max_joint_speed,  # type: ignore[no-any-return]
                          max_task_error)  # fmt: skip

    def seq(self, t: float) -> int:
        """The sequence number of the packet sent at ``t`` [s]: the tick index. Monotonic across
        a restart of the process within one run, so receivers never lock out a newcomer."""
        return round(t / self.dt)

    def safety_stats(self) -> dict[str, object]:
        """Watchdog trips, time spent tripped [s], joint-ticks speed-limited and torque-clipped."""
        return safety_of(self.st.s, self.dt)

    def event_text(self, event: int) -> str | None:
        """What a watchdog event code means for this side, or None."""
        if event == TRIPPED_EVENT:
            what = "holding position" if self.role == "slave" else "force reflection off"
            other = "master" if self.role == "slave" else "slave"
            return f"watchdog tripped: nothing from the {other} for {self.watchdog.timeout:.3f} s; {what}"
        if event == RECOVERED_EVENT:
            return "watchdog recovered: fresh packets again"
        return None

    def set_operator_input(self, u: Vec2 | None) -> None:
        """The live operator's device reading for the next ticks, (2,) in [-1, 1] (master,
        ``coupling.human.model = "device"``); None: no live input, the hand model drives."""
        set_operator_input(self.st.s[COUPLING : COUPLING + COUPLING_STATE], u)

    def advance(self) -> None:
        """Integrate the plant over one period with the last tick's inputs held.

        Called once after each ``control``; a real-time shell that missed a
        deadline calls ``hold`` per missed period (the torque stays held, as
        on a real actuator) before it resumes control.
        """
        advance_entry(self.handle)

    def hold(self) -> None:
        """A missed period (real-time overrun): the plant moves on under the held
        torque and the controller is told, so its filters span the right time."""
        hold_entry(self.handle)

    def finite(self) -> bool:
        return all(math.isfinite(v) for v in self.y)

    def divergence(self, x: Vec2, xd: Vec2, max_joint_speed: float, max_task_error: float) -> str | None:
        """Why this side must stop, or None; ``x``, ``xd`` at the last tick [m] (the
        same test offline and live)."""
        code = divergence_code(self.st.s[Y : Y + 4], x, xd, max_joint_speed, max_task_error)
        return divergence_reason(self.role, code, max_joint_speed, max_task_error)


def prime(scratch: Side) -> None:
    """Call every kernel a side process's loop calls, once, on a scratch side.

    A process does this before its clock starts (and again in the loop's own
    thread): numba loads each function from its cache at the first call,
    milliseconds each, which must not land inside the 1 kHz loop. Only the loop's
    own entry points: ``Side.control`` and ``Side.advance``, the two-call path of
    tools and tests, compile (or load) at their first call.
    """
    dt = scratch.dt
    row = np.zeros(ROW_WIDTH)
    scratch.step(0.0, None, row, 1.0, 1.0)
    sent = scratch.packet.seal(0)
    scratch.hold()
    scratch.step(2 * dt, (fields(sent), dt), row, 1.0, 1.0)
    elbow_position(scratch.k.plant.arm, scratch.y[:2])  # the Rerun arm strip
