"""``teleop warm``: compile (or load from numba's cache) every kernel a run uses.

The parent of a run calls it before it starts processes, so that none of them
compiles on its own first tick: a cold compile takes 10-20 s on this 2-core
VM, a warm load a fraction of a second (``common.jit``).
"""

from __future__ import annotations

import time
from dataclasses import replace

from common.config import Config
from common.controller import CONTROLLERS
from common.lockstep import make_sides, simulate
from common.metrics import compute


def warm(cfg: Config | None = None) -> float:
    """Run every compiled path once on ``cfg`` (default config); the wall time [s]."""
    t0 = time.perf_counter()
    c = cfg or Config()
    short = replace(c, sim=replace(c.sim, duration=10 * c.sim.dt))
    for name in CONTROLLERS:
        compute(short, simulate(short, name, seed=0))
    master, slave = make_sides(c, CONTROLLERS[0], 0)
    for side in (master, slave):
        tick = side.control(0.0, None)
        side.advance()
        side.hold()
        side.control(2 * c.sim.dt, tick.msg, c.sim.dt)
    return time.perf_counter() - t0
