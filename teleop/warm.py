"""``teleop warm``: compile (or load from numba's cache) every kernel a run uses,
and write the project's Python bytecode.

The parent of a run calls it before it starts processes, so that none of them
compiles on its own first tick: a cold compile takes 10-20 s on this 2-core
VM, a warm load a fraction of a second (``common.jit``). Bytecode: Python
writes ``__pycache__`` on import, except under ``PYTHONDONTWRITEBYTECODE``
(set on this VM), where every process start compiled the project's ~11,000
lines again: 0.3-0.7 s of the 1.7 s a side took to import its modules (measured). ``compileall`` writes
it explicitly; an import only reads it, and recompiles a file edited since.
"""

from __future__ import annotations

import compileall
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from common.arm import elbow_position
from common.codec import encode, fields
from common.config import Config
from common.controller import CONTROLLERS
from common.lockstep import make_sides, simulate
from common.side import ROW_WIDTH
from common.sidehandle import Side

PACKAGES = ("common", "teleop", "master", "slave", "channel", "benchmarks")  # what the processes import


def write_bytecode(root: Path | None = None) -> bool:
    """Compile the project's packages (under ``root``, default: this checkout) to
    ``__pycache__`` where stale or missing; False if some could not be written (a read-only
    install: imports then compile in memory, as before)."""
    root = root or Path(__file__).resolve().parent.parent
    ok = True
    for name in PACKAGES:
        if (root / name).is_dir():
            ok = bool(compileall.compile_dir(root / name, quiet=2, maxlevels=0)) and ok
    return ok


def warm(cfg: Config | None = None) -> float:
    """Write the bytecode and run every compiled path once on ``cfg`` (default config); the
    wall time [s]."""
    from common.metrics import compute  # here: the processes import this module for prime()

    t0 = time.perf_counter()
    write_bytecode()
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
    elbow_position(scratch.k.plant.arm, scratch.y[:2])  # the Rerun arm strip
    tick = scratch.control(3 * dt, None)  # the two-call path of tools and tests
    scratch.advance()
    encode(tick.msg)
