"""A run's parts from its ``Config``: the two sides and the channel's generators.

The real-time processes and the offline simulators build a run the same way, here, so
that a live run and an offline one of the same config, controller and seed start from
the same parameters and draw the same channel.
"""

from __future__ import annotations

import numpy as np

from common.config import Config
from common.coupling.scenario import DesiredPath
from common.model.arm import forward_kinematics
from common.side.handle import Side
from common.side.step import Role


def make_side(cfg: Config, role: Role, controller: str, tag: int) -> Side:
    """One side of a run. Both sides get the same path x_d(t), anchored at the master's initial
    end-effector position; ``tag`` is the run's tag (``common.net.codec.run_tag``)."""
    path = DesiredPath(cfg.path, forward_kinematics(cfg.master.arm.k, cfg.master.q0))
    params = cfg.master if role == "master" else cfg.slave
    return Side(role, params, cfg.coupling, path, controller, cfg.controller_params(controller), cfg.sim.dt,
                cfg.sim.plant_substeps, tag)  # fmt: skip


def make_sides(cfg: Config, controller: str, tag: int) -> tuple[Side, Side]:
    """The two sides of a run, (master, slave)."""
    return make_side(cfg, "master", controller, tag), make_side(cfg, "slave", controller, tag)


def channel_rngs(seed: int) -> tuple[np.random.Generator, np.random.Generator]:
    """Independent generators for the m2s and s2m directions of a seeded run."""
    a, b = np.random.SeedSequence(seed).spawn(2)
    return np.random.default_rng(a), np.random.default_rng(b)
