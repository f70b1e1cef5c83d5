"""``teleop warm``: compile (or load from numba's cache) every kernel a run uses.

The parent of a run calls it before it starts processes, so that none of them
compiles on its own first tick: a cold compile takes 10-20 s on this 2-core
VM, a warm load a fraction of a second (``common.jit``).
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from common.arm import elbow_position
from common.codec import encode, fields
from common.config import Config
from common.controller import CONTROLLERS
from common.lockstep import make_sides, simulate
from common.side import ROW_WIDTH
from common.sidehandle import Side


def warm(cfg: Config | None = None) -> float:
    """Run every compiled path once on ``cfg`` (default config); the wall time [s]."""
    from common.metrics import compute  # here: the processes import this module for prime()

    t0 = time.perf_counter()
    c = cfg or Config()
    short = replace(c, sim=replace(c.sim, duration=10 * c.sim.dt))
    for name in CONTROLLERS:
        compute(short, simulate(short, name, seed=0))
    for side in make_sides(c, CONTROLLERS[0], 0):
        prime(side)
    return time.perf_counter() - t0


def prime(scratch: Side) -> None:
    """Call every kernel a side process's loop calls, once, on a scratch side.

    A process does this before its clock starts (and again in the loop's own
    thread): numba loads each function from its cache at the first call,
    milliseconds each, which must not land inside the 1 kHz loop.
    """
    dt = scratch.dt
    row = np.zeros(ROW_WIDTH)
    scratch.step(0.0, None, row, 1.0, 1.0)
    sent = scratch.packet.seal(0)
    scratch.hold()
    scratch.step(2 * dt, (fields(sent), dt), row, 1.0, 1.0)
    elbow_position(scratch.k.plant.arm, (row[0], row[1]))  # the Rerun arm strip
    tick = scratch.control(3 * dt, None)  # the two-call path of tools and tests
    scratch.advance()
    encode(tick.msg)
