"""``teleop warm``: compile (or load from numba's cache) the kernels a command uses,
and write the project's Python bytecode.

What a command needs (``NEEDS``): a live run, ``"live"``, the sides' tick
(``Side.step``, ``Side.hold``) and the metrics; an offline one, ``"sim"``, the
lockstep loop and the metrics; ``teleop warm``, ``"all"``. The parent of a run
calls it before it starts processes, so that none of them compiles on its own
first tick: a cold compile takes a minute or more on a 2-core machine (and says
so on stderr, ``common.runtime.compiling``), a warm load a fraction of a second
(``common.jit``). Bytecode: Python writes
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
from common.coupling.select import force_source_error
from common.runtime.compiling import Compiling
from common.runtime.configfile import delay_traces
from common.side.handle import prime
from common.sim.lockstep import simulate
from common.sim.stepwise import simulate_stepwise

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


NEEDS = ("live", "sim", "all")


def warm(cfg: Config | None = None, need: str = "all", who: str = "teleop warm", quiet: bool = False) -> float:
    """Write the bytecode and run the compiled paths of ``need`` (one of NEEDS) once on ``cfg``
    (default config); the wall time [s]. ``who``: the command, for the progress line on stderr
    while numba compiles (none with ``quiet``)."""
    from common.sim.metrics import compute

    if need not in NEEDS:
        raise ValueError(f"need: one of {', '.join(NEEDS)}, got {need!r}")
    t0 = time.perf_counter()
    write_bytecode()
    c = cfg or Config()
    short = replace(c, sim=replace(c.sim, duration=10 * c.sim.dt))
    usable = [n for n in CONTROLLERS if not force_source_error(c.coupling, n)]  # the ones this coupling can run
    first = usable[0]

    def live() -> None:
        compute(short, simulate_stepwise(short, first, seed=0, traces=delay_traces(c)))  # Side.step, the metrics
        for side in make_sides(c, first, 0):
            prime(side)

    def offline() -> None:
        for name in usable:  # one compiled loop serves them all: the rest are calls
            compute(short, simulate(short, name, seed=0, traces=delay_traces(c)))

    stages = {"live": [("a side's tick", live)], "sim": [("the offline loop", offline)]}
    todo = stages[need] if need != "all" else stages["live"] + stages["sim"]
    with Compiling(who, quiet=quiet) as progress:
        for i, (label, run) in enumerate(todo, 1):
            progress.stage(label, i, len(todo))
            run()
    return time.perf_counter() - t0
