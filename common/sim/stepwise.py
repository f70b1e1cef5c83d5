"""The offline run stepped from Python with the real-time processes' own parts.

``simulate_stepwise`` advances the same ``Side`` handles as the master and
slave processes, with the same call a tick (``Side.step``), sends the
packets they write through ``SimLink`` (the channel
process's ``LinkModel`` on simulated time) and receives them with the
processes' ``Receiver``. ``common.sim.lockstep.simulate`` must give bit-identical
results; the tests hold it to that, which is what makes the compiled loop's
replay of the channel and of the receiver policy trustworthy. It is also the
slow baseline of ``teleop bench``.
"""

from __future__ import annotations

import numpy as np

from common.build import channel_rngs, make_sides
from common.config import Config
from common.net.codec import KIND_MASTER, KIND_SLAVE, run_tag
from common.net.delays import Traces, trace_of
from common.net.receiver import Receiver
from common.side.step import LOG_WIDTH, ROW_WIDTH, divergence_reason
from common.sim.lockstep import NO_TRACES
from common.sim.result import SimResult, split_columns
from common.sim.simlink import SimLink


def simulate_stepwise(
    cfg: Config, controller: str, seed: int, run_id: str = "offline", traces: Traces = NO_TRACES
) -> SimResult:
    """Run one controller for ``cfg.sim.duration`` seconds of simulated time (``traces``: as
    ``common.sim.lockstep.simulate``'s)."""
    tag = run_tag(run_id)
    master, slave = make_sides(cfg, controller, tag)
    rng_m2s, rng_s2m = channel_rngs(seed)
    m2s = SimLink(cfg.channel.m2s, rng_m2s, trace_of(traces, "m2s", cfg.channel.m2s.delay))
    s2m = SimLink(cfg.channel.s2m, rng_s2m, trace_of(traces, "s2m", cfg.channel.s2m.delay))
    dt = cfg.sim.dt
    rx_master, rx_slave = Receiver(KIND_SLAVE, tag, dt), Receiver(KIND_MASTER, tag, dt)
    n = round(cfg.sim.duration / dt)
    vmax, emax = cfg.sim.max_joint_speed, cfg.sim.max_task_error
    rows_m, rows_s = np.empty((n, ROW_WIDTH)), np.empty((n, ROW_WIDTH))
    reason: str | None = None
    steps = 0
    for k in range(n):
        t = k * dt
        for at, pkt in s2m.deliver(t):
            rx_master.offer(pkt, at)
        for at, pkt in m2s.deliver(t):
            rx_slave.offer(pkt, at)
        _, code_m = master.step(t, rx_master.newest, rows_m[k], vmax, emax)
        _, code_s = slave.step(t, rx_slave.newest, rows_s[k], vmax, emax)
        m2s.send(master.packet.seal(master.seq(t)), t)
        s2m.send(slave.packet.seal(slave.seq(t)), t)
        steps = k + 1
        reason = divergence_reason("master", code_m, vmax, emax) or divergence_reason("slave", code_s, vmax, emax)
        if reason is not None:
            break
    log_m, log_s = rows_m[:steps, :LOG_WIDTH], rows_s[:steps, :LOG_WIDTH]
    ref = np.concatenate([rows_m[:steps, LOG_WIDTH:], rows_s[:steps, LOG_WIDTH:]], axis=1)
    return SimResult(
        controller=controller,
        seed=seed,
        t=np.arange(steps) * dt,
        xd=ref[:, 0:2],
        dxd=ref[:, 2:4],
        master=split_columns(log_m, ref[:, 0:4]),
        slave=split_columns(log_s, ref[:, 4:8]),
        delays_m2s=np.column_stack([m2s.send_times, m2s.delays]).reshape(-1, 2),
        delays_s2m=np.column_stack([s2m.send_times, s2m.delays]).reshape(-1, 2),
        channel={name: _link_stats(link) for name, link in (("m2s", m2s), ("s2m", s2m))},
        receivers={"master": rx_master.stats(), "slave": rx_slave.stats()},
        safety={side.role: side.safety_stats() for side in (master, slave)},
        diverged=reason is not None,
        diverged_reason=reason,
        steps=steps,
    )


def _link_stats(link: SimLink) -> dict[str, object]:
    return {
        "sent": link.sent,
        "delivered": link.delivered,
        "duplicated": link.duplicated,
        "corrupted": link.corrupted,
        "in_flight_at_end": link.in_flight,
        "dropped": dict(sorted(link.dropped.items())),
    }
