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
import contextlib
import multiprocessing
import time
from dataclasses import replace
from multiprocessing.process import BaseProcess
from pathlib import Path

import numpy as np

from common.build import make_side, make_sides
from common.config import Config
from common.control.controller import CONTROLLERS
from common.coupling.select import force_source_error
from common.jit import ENABLED, cache_dir
from common.runtime.compiling import Compiling
from common.runtime.configfile import delay_traces
from common.side.handle import Side, prime
from common.side.step import side_advance_lanes
from common.sim.lockstep import simulate
from common.sim.result import LANES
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


def compile_control_elsewhere(scratch: Side) -> BaseProcess | None:
    """Start compiling ``side_control`` (a side's controller tick, the largest kernel: about
    half of what a live tick or the offline loop compiles) in a forked process, the same call
    as ``Side.control``; None without numba. Both the live tick and the offline loop call that
    one compiled function, and numba's cache hands it over: when this process's own kernels
    reach their call, numba loads it from the cache instead of compiling it again, so join
    the process first. A cold compile on two cores takes about half as long; a warm one
    loses a fork."""
    if not ENABLED:
        return None
    proc = multiprocessing.get_context("fork").Process(target=scratch.control, args=(scratch.dt, None), daemon=True)
    proc.start()
    return proc


def compile_advance_lanes(scratch: Side) -> None:
    """Compile (or load) ``side_advance_lanes``, the offline loop's other large part, with the
    loop's argument types: a side's LANES state rows and scratch of ``common.sim.lockstep``."""
    rows = np.stack([scratch.st.s] * LANES)
    side_advance_lanes(scratch.k, rows, 0.0, np.zeros(LANES, dtype=bool), np.empty((4, LANES)), np.empty((2, LANES)))


def warm(
    cfg: Config | None = None, need: str = "all", who: str = "teleop warm", quiet: bool = False, here: bool = False
) -> float:
    """Write the bytecode and run the compiled paths of ``need`` (one of NEEDS) once on ``cfg``
    (default config), unless done before on this cache; the wall time [s]. ``who``: the
    command, for the progress line on stderr while numba compiles (none with ``quiet``).
    ``here``: and have them loaded in this process even then (with what the metrics import),
    for a parent whose forked workers should inherit them rather than each load its own."""
    from common.sim.metrics import compute

    if need not in NEEDS:
        raise ValueError(f"need: one of {', '.join(NEEDS)}, got {need!r}")
    t0 = time.perf_counter()
    write_bytecode()
    done = any(p.exists() for p in (done_marker(need), done_marker("all")))
    if done and not here:
        return time.perf_counter() - t0  # nothing to compile: each kernel loads at its first call
    c = cfg or Config()
    short = replace(c, sim=replace(c.sim, duration=10 * c.sim.dt))
    usable = [n for n in CONTROLLERS if not force_source_error(c.coupling, n)]  # the ones this coupling can run
    first = usable[0]

    sides = make_sides(c, first, 0)
    scratch = make_side(c, "slave", first, 0)  # for the parts: a side no run uses

    def parts() -> None:  # what does not call side_control, while another process compiles it
        if need != "sim":
            scratch.advance()  # side_advance
            scratch.hold()
        if need != "live":
            compile_advance_lanes(scratch)

    def live() -> None:
        for side in sides:
            prime(side)
        compute(short, simulate_stepwise(short, first, seed=0, traces=delay_traces(c)))  # the metrics

    def offline() -> None:
        for name in usable:  # one compiled loop serves them all: the rest are calls
            compute(short, simulate(short, name, seed=0, traces=delay_traces(c)))

    if done:  # load only: what a worker runs
        (offline if need != "live" else live)()
        return time.perf_counter() - t0
    todo = [("the parts, in two processes", parts)]
    todo += [("a side's tick", live)] if need != "sim" else []
    todo += [("the offline loop", offline)] if need != "live" else []
    other = compile_control_elsewhere(scratch)  # forked before Compiling starts its thread
    with Compiling(who, quiet=quiet) as progress:
        for i, (label, run) in enumerate(todo, 1):
            progress.stage(label, i, len(todo))
            run()
            if other is not None:
                other.join()  # before anything here calls side_control
                other = None
    if ENABLED:
        with contextlib.suppress(OSError):  # a read-only cache: the next command loads again
            done_marker(need).touch()
    return time.perf_counter() - t0


def done_marker(need: str) -> Path:
    """The file that says ``warm(need)`` ran to its end on this cache, for this source of the
    core (the cache folder's hash), numba, Python and CPU (the keys of numba's own entries)."""
    import platform
    import sys

    tag = "nojit"
    if ENABLED:
        import llvmlite.binding as llvm
        import numba

        tag = f"numba{numba.__version__}-py{sys.version_info[0]}{sys.version_info[1]}-{llvm.get_host_cpu_name()}"
    return cache_dir() / f"warm-{need}-{tag}-{platform.machine()}.done"
