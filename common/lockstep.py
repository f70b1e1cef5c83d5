"""The offline lockstep simulator: master, both channel directions and slave on simulated time.

It drives the same ``Side`` step functions, the same codec and receiver policy
and the same impairment model as the real-time processes; only the transport
(an in-process ``SimLink``) and the clock (k * dt) differ. Deterministic: the
same config, controller and seed give bit-identical arrays.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from common.arm import forward_kinematics
from common.channel import LinkParams, load_delay_trace
from common.codec import KIND_MASTER, KIND_SLAVE, encode, run_tag
from common.config import Config
from common.link import SimLink
from common.receiver import Receiver
from common.scenario import DesiredPath
from common.side import LOG_COLUMNS, Role, Side


def split_columns(rows: np.ndarray) -> dict[str, np.ndarray]:
    """Per-side log rows (N, sum of widths) into named arrays (N,) or (N, w)."""
    out: dict[str, np.ndarray] = {}
    i = 0
    for name, w in LOG_COLUMNS:
        out[name] = rows[:, i] if w == 1 else rows[:, i : i + w]
        i += w
    return out


@dataclass
class SimResult:
    """Everything one offline run logged. Arrays have one row per control tick."""

    controller: str
    seed: int
    t: np.ndarray  # (N,) [s]
    xd: np.ndarray  # (N, 2) [m]
    dxd: np.ndarray  # (N, 2) [m/s]
    master: dict[str, np.ndarray]
    slave: dict[str, np.ndarray]
    delays_m2s: np.ndarray  # (P, 2): send time [s], applied delay [s] of each packet not lost
    delays_s2m: np.ndarray
    channel: dict[str, dict[str, object]]
    receivers: dict[str, dict[str, object]]
    safety: dict[str, dict[str, object]]
    diverged: bool
    diverged_reason: str | None
    steps: int


def make_side(cfg: Config, role: Role, controller: str, tag: int) -> Side:
    """One side of a run, built the same way offline and in the real-time processes.

    Both sides get the same path x_d(t), anchored at the master's initial
    end-effector position.
    """
    path = DesiredPath(cfg.path, forward_kinematics(cfg.master.arm, cfg.master.q0))
    params = cfg.master if role == "master" else cfg.slave
    return Side(role, params, cfg.coupling, path, controller, cfg.controller_params(), cfg.sim.dt,
                cfg.sim.plant_substeps, tag)  # fmt: skip


def make_sides(cfg: Config, controller: str, tag: int) -> tuple[Side, Side]:
    """The two sides of a run."""
    return make_side(cfg, "master", controller, tag), make_side(cfg, "slave", controller, tag)


def channel_rngs(seed: int) -> tuple[np.random.Generator, np.random.Generator]:
    """Independent generators for the m2s and s2m directions of a seeded run."""
    a, b = np.random.SeedSequence(seed).spawn(2)
    return np.random.default_rng(a), np.random.default_rng(b)


def simulate(cfg: Config, controller: str, seed: int, run_id: str = "offline") -> SimResult:
    """Run one controller for ``cfg.sim.duration`` seconds of simulated time."""
    tag = run_tag(run_id)
    master, slave = make_sides(cfg, controller, tag)
    rng_m2s, rng_s2m = channel_rngs(seed)
    m2s = SimLink(cfg.channel.m2s, rng_m2s, delay_trace(cfg.channel.m2s))
    s2m = SimLink(cfg.channel.s2m, rng_s2m, delay_trace(cfg.channel.s2m))
    dt = cfg.sim.dt
    rx_master, rx_slave = Receiver(KIND_SLAVE, tag, dt), Receiver(KIND_MASTER, tag, dt)
    n = round(cfg.sim.duration / dt)
    vmax, emax = cfg.sim.max_joint_speed, cfg.sim.max_task_error
    log_m: list[tuple[float, ...]] = []
    log_s: list[tuple[float, ...]] = []
    xds: list[tuple[float, float, float, float]] = []
    reason: str | None = None
    for k in range(n):
        t = k * dt
        for at, pkt in s2m.deliver(t):
            rx_master.offer(pkt, at)
        for at, pkt in m2s.deliver(t):
            rx_slave.offer(pkt, at)
        tm = master.control(t, rx_master.latest, rx_master.latest_arrival)
        ts = slave.control(t, rx_slave.latest, rx_slave.latest_arrival)
        m2s.send(encode(tm.msg), t)
        s2m.send(encode(ts.msg), t)
        log_m.append(tm.log)
        log_s.append(ts.log)
        xd = tm.xd
        xds.append((*xd, *tm.dxd))
        master.advance()
        slave.advance()
        reason = master.divergence(tm.msg.x, xd, vmax, emax) or slave.divergence(ts.msg.x, xd, vmax, emax)
        if reason is not None:
            break
    steps = len(log_m)
    return SimResult(
        controller=controller,
        seed=seed,
        t=np.arange(steps) * dt,
        xd=np.array(xds, dtype=float).reshape(steps, 4)[:, :2],
        dxd=np.array(xds, dtype=float).reshape(steps, 4)[:, 2:],
        master=split_columns(np.array(log_m, dtype=float).reshape(steps, -1)),
        slave=split_columns(np.array(log_s, dtype=float).reshape(steps, -1)),
        delays_m2s=np.column_stack([m2s.send_times, m2s.delays]).reshape(-1, 2),
        delays_s2m=np.column_stack([s2m.send_times, s2m.delays]).reshape(-1, 2),
        channel={name: _link_stats(link) for name, link in (("m2s", m2s), ("s2m", s2m))},
        receivers={"master": rx_master.stats(), "slave": rx_slave.stats()},
        safety={side.role: safety_stats(side) for side in (master, slave)},
        diverged=reason is not None,
        diverged_reason=reason,
        steps=steps,
    )


def safety_stats(side: Side) -> dict[str, object]:
    """Watchdog trips, time spent tripped [s], joint-ticks speed-limited and torque-clipped."""
    w = side.watchdog
    return {"watchdog_trips": w.trips, "watchdog_tripped_s": w.tripped_ticks * side.dt,
            "dq_limited": side.dq_limited, "tau_clipped": side.tau_clipped}  # fmt: skip


def delay_trace(p: LinkParams) -> np.ndarray | None:
    """The recorded delays of a ``trace`` model (read from its file), else None."""
    return load_delay_trace(p.delay.trace_file) if p.delay.model == "trace" else None


def _link_stats(link: SimLink) -> dict[str, object]:
    return {
        "sent": link.sent,
        "delivered": link.delivered,
        "duplicated": link.duplicated,
        "corrupted": link.corrupted,
        "in_flight_at_end": link.in_flight,
        "dropped": dict(sorted(link.dropped.items())),
    }
