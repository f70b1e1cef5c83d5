"""``teleop warm``: compile (or load from numba's cache) every kernel a run uses,
and write the project's Python bytecode.

The parent of a run calls it before it starts processes, so that none of them
compiles on its own first tick: a cold compile takes minutes on a 2-core machine,
a warm load a fraction of a second (``common.jit``). Bytecode: Python writes
``__pycache__`` on import, except under ``PYTHONDONTWRITEBYTECODE``, where every
process start would compile the project's sources again (a few tenths of a second of
a side's start-up); ``compileall`` writes it explicitly, and an import only reads it
(and recompiles a file edited since).
"""

from __future__ import annotations

import compileall
import time
from dataclasses import replace
from pathlib import Path

from common.build import make_sides
from common.config import Config
from common.control.controller import CONTROLLERS
from common.runtime.configfile import delay_traces
from common.side.handle import prime
from common.sim.lockstep import simulate

PACKAGES = ("common", "teleop", "master", "slave", "channel", "benchmarks")  # what the processes import


def write_bytecode(root: Path | None = None) -> bool:
    """Compile the project's packages (under ``root``, default: this checkout) to
    ``__pycache__`` where stale or missing; False if some could not be written (a read-only
    install: imports then compile in memory, as before)."""
    root = root or Path(__file__).resolve().parent.parent
    ok = True
    for name in PACKAGES:
        if (root / name).is_dir():
            ok = bool(compileall.compile_dir(root / name, quiet=2)) and ok
    return ok


def warm(cfg: Config | None = None) -> float:
    """Write the bytecode and run every compiled path once on ``cfg`` (default config); the
    wall time [s]."""
    from common.sim.metrics import compute

    t0 = time.perf_counter()
    write_bytecode()
    c = cfg or Config()
    short = replace(c, sim=replace(c.sim, duration=10 * c.sim.dt))
    for name in CONTROLLERS:
        compute(short, simulate(short, name, seed=0, traces=delay_traces(c)))
    for side in make_sides(c, next(iter(CONTROLLERS)), 0):
        prime(side)
    return time.perf_counter() - t0
