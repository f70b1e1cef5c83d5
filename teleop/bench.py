"""``teleop bench``: per-side step cost, the offline real-time factor, sweep throughput, start-up,
each beside a naive reference measured in the same run.

Per-side step = control + one RK4 plant step, three ways:

- ``kernel``: the compiled ``side_control`` + ``side_advance`` in a compiled
  loop (the offline simulator's and the sweep's path), timed over chunks of
  100 ticks (no clock inside compiled code): median and p99 of the chunks'
  per-tick means;
- ``process``: one period as the real-time processes run it: ``Side.step`` (one
  Python-to-compiled crossing: control, the packet's fields written in place,
  the plant, the divergence test) and sealing the packet (sequence number and
  CRC), timed per period with ``perf_counter_ns``;
- ``naive``: ``benchmarks.naive.NaiveSide``, the straightforward numpy-on-2x2
  version of the same step (checked against the core to 1e-9).

Both sides run with the other side's state 100 ticks late and fresh, so no
watchdog trips. The offline real-time factor is one ``simulate`` run (the
compiled loop), one ``simulate_stepwise`` run (the processes' Python parts
stepped tick by tick) and one naive run (two ``NaiveSide`` with a fixed lag).
Sweep throughput: simulated seconds per wall second of ``teleop sweep``'s
local runner itself (``teleop.offline.sweep.run_local``: its pool on every core, the
batches of LANES seeds, the groups whose controllers share the channel's
draws), over 64 seeds of anfis-dob, pid and rbf by default (eight groups, so
that 1, 2, 4 or 8 cores finish together), without writing the rows; and the
naive pair on a pool of its own.
Start-up: a master and a slave process started with the origin at their spawn
time (``--t0``), as Zenoh peers with nothing to connect to; the first tick they
run is their start-up time (twice: cold, then warm file cache; numba's cache is
warm in both). Medians throughout; on a shared 2-core VM expect 10-20 % spread.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import threading
import time
from collections import deque
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.naive import NaiveSide
from common.build import make_sides
from common.config import Config
from common.coupling.base import Remote
from common.jit import entry
from common.net.codec import fields
from common.net.delays import Traces
from common.runtime.configfile import delay_traces
from common.side.handle import Pair
from common.side.step import LOG_WIDTH, ROW_WIDTH, log_views, side_advance, side_control
from common.sim.lockstep import NO_TRACES, simulate, simulate_lanes
from common.sim.result import LANES
from common.sim.stepwise import simulate_stepwise
from teleop.args import add_config_args, add_quiet_arg, positive_float
from teleop.hostinfo import host_facts
from teleop.offline.sim import ALL

CHUNK = 100  # ticks per timed chunk of the compiled loop
ALL_SWEPT = ("anfis-dob", "pid", "rbf")  # the controllers of the sweep


def add_parser(sub: argparse._SubParsersAction) -> None:
    b = sub.add_parser(
        "bench",
        help="measure step cost, offline real-time factor, sweep throughput and start-up, beside a naive baseline",
        description="Per-side control+plant step cost (median, p99) for every controller, the offline "
        "real-time factor, the sweep throughput and the processes' start-up time, each beside the naive "
        "numpy reference (benchmarks/naive.py) measured in the same run.",
    )
    b.add_argument(
        "--steps", type=positive_float, default=5000, metavar="N", help="timed steps per controller (default: 5000)"
    )
    b.add_argument(
        "--duration",
        type=positive_float,
        default=20.0,
        metavar="S",
        help="simulated seconds for the real-time factor (default: 20)",
    )
    b.add_argument(
        "--repeats", type=positive_float, default=3, metavar="N", help="offline runs to take the median of (default: 3)"
    )
    b.add_argument(
        "--sweep-runs",
        type=positive_float,
        default=192,
        metavar="N",
        help="runs of --duration seconds in the sweep throughput figure, a third per controller (default: 192)",
    )
    b.add_argument(
        "--startup-repeats",
        type=positive_float,
        default=3,
        metavar="N",
        help="warm spawns of each side to take the start-up's median of (default: 3)",
    )
    b.add_argument(
        "--startup-window",
        type=positive_float,
        default=8.0,
        metavar="S",
        help="how long each spawned side may take to tick, and runs (default: 8)",
    )
    b.add_argument(
        "--no-cold-start",
        action="store_true",
        help="skip the first-contact figures (teleop run's first tick and teleop sim --controller all, each with an "
        "empty kernel cache and then warm: minutes on 2 cores)",
    )
    add_config_args(b)
    add_quiet_arg(b)
    b.add_argument("--json", action="store_true", help="print JSON instead of a table")  # fmt: skip


def _stats_us(ns: list[float] | np.ndarray) -> dict[str, float]:
    return {"median_us": float(np.median(ns)) / 1e3, "p99_us": float(np.percentile(ns, 99)) / 1e3}


@entry
def _side_ticks(h: Pair, k0: int, n: int, dt: float, log: np.ndarray) -> None:
    k, st = h[0]
    metric, trace = log_views(log)  # once: every tick writes the same row
    for i in range(k0, k0 + n):
        t = i * dt
        r = (0.01 * math.sin(t), 0.01)
        remote = Remote((1.0, 1.0), r, r, r, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
        side_control(k, st, t, True, remote, t - 0.1, t, metric, trace)
        side_advance(k, st)


def kernel_costs(cfg: Config, controller: str, steps: int) -> dict[str, dict[str, float]]:
    """Per-tick cost [us] of each side's kernels inside a compiled loop (chunks of CHUNK ticks)."""
    out = {}
    log = np.zeros(LOG_WIDTH)
    for side in make_sides(cfg, controller, 0):
        _side_ticks(side.handle, 0, 1, cfg.sim.dt, log)  # compiled before the clock starts
        chunks = []
        for c in range(max(1, steps // CHUNK)):
            a = time.perf_counter_ns()
            _side_ticks(side.handle, 1 + c * CHUNK, CHUNK, cfg.sim.dt, log)
            chunks.append((time.perf_counter_ns() - a) / CHUNK)
        out[side.role] = _stats_us(chunks)
    return out


def step_costs(cfg: Config, controller: str, steps: int, lag: int = 100) -> dict[str, dict[str, float]]:
    """Median and p99 [us] of one period of each side as the processes run it: ``Side.step``
    (one compiled call) and sealing the packet it wrote, against the other side's packets."""
    master, slave = make_sides(cfg, controller, 0)
    dt, vmax, emax = cfg.sim.dt, cfg.sim.max_joint_speed, cfg.sim.max_task_error
    row_m, row_s = np.zeros(ROW_WIDTH), np.zeros(ROW_WIDTH)
    past_m: deque = deque(maxlen=lag)
    past_s: deque = deque(maxlen=lag)
    cost: dict[str, list[int]] = {"master": [], "slave": []}
    clock = time.perf_counter_ns
    for k in range(steps):
        t = k * dt
        rm = (fields(past_s[0]), t) if len(past_s) == lag else None
        rs = (fields(past_m[0]), t) if len(past_m) == lag else None
        a = clock()
        master.step(t, rm, row_m, vmax, emax)
        pm = master.packet.seal(k)
        b = clock()
        slave.step(t, rs, row_s, vmax, emax)
        ps = slave.packet.seal(k)
        c = clock()
        cost["master"].append(b - a)
        cost["slave"].append(c - b)
        past_m.append(pm)
        past_s.append(ps)
    return {side: _stats_us(v) for side, v in cost.items()}


def _naive_pair(cfg: Config, controller: str, steps: int, lag: int = 100) -> dict[str, list[int]]:
    master, slave = NaiveSide(cfg, "master", controller), NaiveSide(cfg, "slave", controller)
    past_m: deque = deque(maxlen=lag)
    past_s: deque = deque(maxlen=lag)
    cost: dict[str, list[int]] = {"master": [], "slave": []}
    clock = time.perf_counter_ns
    zero = np.zeros(2)
    for k in range(steps):
        t = k * cfg.sim.dt
        a = clock()
        master.step(t, past_s[0] if len(past_s) == lag else zero)
        b = clock()
        slave.step(t, past_m[0] if len(past_m) == lag else zero)
        c = clock()
        cost["master"].append(b - a)
        cost["slave"].append(c - b)
        past_m.append(master.dx.copy())
        past_s.append(slave.ddx.copy())
    return cost


def naive_costs(cfg: Config, controller: str, steps: int) -> dict[str, dict[str, float]]:
    """Median and p99 [us] of the naive reference's step for each side."""
    return {side: _stats_us(v) for side, v in _naive_pair(cfg, controller, steps).items()}


def _naive_run(cfg: Config, controller: str, seed: int) -> None:
    _naive_pair(cfg, controller, round(cfg.sim.duration / cfg.sim.dt))


def realtime_factor(
    cfg: Config, controller: str, duration: float, repeats: int, run: Any = simulate
) -> dict[str, float]:
    """Simulated seconds per wall second of one offline run by ``run`` (median of repeats)."""
    c = replace(cfg, sim=replace(cfg.sim, duration=duration))
    run(replace(c, sim=replace(c.sim, duration=0.01)), controller, 0)  # compiled (or loaded) first
    walls = []
    for i in range(repeats):
        t0 = time.perf_counter()
        run(c, controller, i + 1)
        walls.append(time.perf_counter() - t0)
    w = statistics.median(walls)
    return {"duration_s": duration, "median_wall_s": w, "realtime_factor": duration / w}


def lanes_factor(cfg: Config, controller: str, duration: float, repeats: int, traces: Traces = NO_TRACES
                 ) -> dict[str, float]:  # fmt: skip
    """LANES runs in one ``simulate_lanes`` loop (the sweep's path): simulated seconds per wall
    second over all of them, and the per-side step that works out to (median of repeats)."""
    c = replace(cfg, sim=replace(cfg.sim, duration=duration))
    simulate_lanes(replace(c, sim=replace(c.sim, duration=0.01)), controller, [0], traces=traces)
    walls = []
    for i in range(repeats):
        t0 = time.perf_counter()
        simulate_lanes(c, controller, list(range(1 + i * LANES, 1 + (i + 1) * LANES)), trace=False, traces=traces)
        walls.append(time.perf_counter() - t0)
    w = statistics.median(walls)
    steps = LANES * 2 * round(duration / cfg.sim.dt)
    return {"duration_s": duration, "runs": LANES, "median_wall_s": w, "realtime_factor": LANES * duration / w,
            "per_side_step_us": w / steps * 1e6}  # fmt: skip


def sweep_throughput(cfg: Config, runs: int = 192, duration: float = 20.0, naive: bool = False) -> dict[str, float]:
    """Simulated seconds per wall second of ``teleop sweep``'s local runner (``run_local``: its
    pool on every core started inside the clock, the batches of LANES seeds, the groups that
    share the channel's draws) over anfis-dob, pid and rbf with ceil(``runs`` / 3) seeds each,
    without writing the rows; or of the naive pair (``naive``) on a pool started before the clock."""
    from teleop.offline.grid import runs as grid_runs
    from teleop.offline.sweep import batches, groups, run_local

    c = replace(cfg, sim=replace(cfg.sim, duration=duration))
    cores = os.cpu_count() or 1
    if naive:
        with ProcessPoolExecutor(max_workers=cores) as pool:
            list(pool.map(time.sleep, [0.01] * cores))
            t0 = time.perf_counter()
            list(pool.map(_naive_run, [c] * runs, [ALL_SWEPT[i % 3] for i in range(runs)], range(1, runs + 1)))
            wall = time.perf_counter() - t0
    else:
        todo = grid_runs(list(ALL_SWEPT), [], list(range(1, -(-runs // 3) + 1)))
        runs = len(todo)
        t0 = time.perf_counter()
        run_local(c, [], groups(batches(todo, LANES)), cores, lambda g, rows: None)
        wall = time.perf_counter() - t0
    rate = runs * duration / wall
    return {"runs": runs, "duration_s": duration, "wall_s": wall, "sim_s_per_s": rate,
            "sim_s_per_s_per_core": rate / cores, "cores": cores}  # fmt: skip


def startup_s(role: str, dt: float, rerun: bool = False, window: float = 8.0) -> float | None:
    """Seconds from spawning a side process to its first tick (origin = spawn time); None
    when it did not tick within the ``window`` [s] it was given. ``rerun``: with its .rrd tee file
    (its Rerun relay started: it imports Rerun beside the side), as in ``teleop run``;
    else ``--no-rerun``. The process is stopped (SIGTERM) once its first tick is on disk."""
    import signal
    import subprocess
    import sys
    import tempfile

    from common.runtime.tracefile import trace_path

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.time()
        argv = [sys.executable, "-m", role, "--mode", "peer", "--no-multicast-scouting",
                *(() if rerun else ("--no-rerun",)), "--t0", repr(t0), "--duration", repr(window),
                "--out", tmp]  # fmt: skip
        path = trace_path(Path(tmp), role, "ticks")
        proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        first = None
        deadline = time.monotonic() + window + 60
        while first is None and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
            first = _first_tick(path)
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)  # the first tick is all this measures
        try:
            proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        if first is None and proc.returncode == 0:
            first = _first_tick(path)  # ticked only in its last batch
        return None if first is None else first * dt


def _first_tick(path: Path) -> int | None:
    """The first tick index in a side's ticks trace, None if none is on disk yet (nor a whole header)."""
    from common.runtime.tracefile import read_trace

    try:
        k = read_trace(path)["k"]
    except (OSError, ValueError):
        return None
    return int(k[0]) if len(k) else None


def _startup(role: str, dt: float, repeats: int = 3, window: float = 8.0) -> dict[str, float | None]:
    """The first spawn (``cold``), then the median of ``repeats`` spawns without and with Rerun."""

    def median(xs: list[float | None]) -> float | None:
        return None if None in xs else float(np.median(xs))

    cold = startup_s(role, dt, window=window)
    warm = [startup_s(role, dt, window=window) for _ in range(repeats)]
    rerun = [startup_s(role, dt, rerun=True, window=window) for _ in range(repeats)]
    return {"cold": cold, "warm": median(warm), "warm_rerun": median(rerun), "repeats": repeats}


def command_start(argv: list[str], cache: Path, timeout: float = 1800.0) -> dict[str, Any]:
    """``teleop ARGV`` run as a user runs it, with ``cache`` as its ``TELEOP_NUMBA_CACHE`` (the
    folder of the kernels' ``numba-<hash>`` folders; an empty one: cold): its wall time [s],
    its peak RSS [MB] (the largest of the command and every process it started), and for
    ``teleop run`` the time to the first tick [s] (the origin it announces; both sides tick
    from there)."""
    import re
    import signal
    import subprocess
    import sys

    env = {**os.environ, "TELEOP_NUMBA_CACHE": str(cache)}
    t0 = time.monotonic()
    proc = subprocess.Popen([sys.executable, "-m", "teleop", *argv], stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True, env=env)  # fmt: skip
    first: float | None = None
    timer = threading.Timer(timeout, proc.send_signal, (signal.SIGINT,))
    timer.start()
    try:
        for line in proc.stdout or ():
            m = re.search(r"origin in (-?[0-9.]+) s", line)
            if m and first is None:
                first = time.monotonic() + float(m.group(1)) - t0
        _, status, usage = os.wait4(proc.pid, 0)  # the rusage of the command's whole tree
    finally:
        timer.cancel()
    proc.returncode = os.waitstatus_to_exitcode(status)
    out: dict[str, Any] = {"wall_s": time.monotonic() - t0, "peak_rss_mb": usage.ru_maxrss / 1024,
                           "ok": proc.returncode == 0}  # fmt: skip
    if argv[0] == "run":
        out["first_tick_s"] = first
    return out


FIRST_CONTACT = {  # what a new user runs first (the default config), as ``teleop`` arguments; OUT: a folder
    "run": ["run", "--duration", "2", "--rerun", "off", "--quiet", "--out", "OUT"],
    "sim_all": ["sim", "--controller", "all", "--duration", "20", "--no-figures", "--quiet", "--out", "OUT"],
}


def first_contact(fresh: bool = True, cache: Path | None = None) -> dict[str, dict[str, Any]]:
    """Each FIRST_CONTACT command twice on one kernel cache: ``cold`` (an empty one, or ``cache``
    as it is when not ``fresh``) and then ``warm``. Cold, a command compiles what it needs:
    minutes on a 2-core machine."""
    import tempfile

    doc: dict[str, dict[str, Any]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, argv in FIRST_CONTACT.items():
            kernels = Path(tmp, f"kernels-{name}") if fresh or cache is None else cache
            runs = {}
            for phase in ("cold", "warm"):
                args = [str(Path(tmp, f"{name}-{phase}")) if a == "OUT" else a for a in argv]
                runs[phase] = command_start(args, kernels)
            doc[name] = {"argv": argv, **runs}
    return doc


def _step_costs(cfg: Config, c: str, steps: int) -> dict[str, Any]:
    return {"kernel": kernel_costs(cfg, c, steps), "process": step_costs(cfg, c, steps),
            "naive": naive_costs(cfg, c, min(steps, 2000))}  # fmt: skip


def _commit() -> str | None:
    """The checkout's commit (with ``+`` when it has local changes), or None outside a git checkout."""
    import subprocess

    root = Path(__file__).resolve().parents[1]
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True,
                              timeout=10)  # fmt: skip
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True, timeout=10)  # fmt: skip
    except (OSError, subprocess.TimeoutExpired):
        return None
    if head.returncode != 0:
        return None
    return head.stdout.strip() + ("+" if dirty.stdout.strip() else "")


def main(cfg: Config, steps: int, duration: float, repeats: int, as_json: bool, sweep_runs: int = 192,
         startup_repeats: int = 3, startup_window: float = 8.0, quiet: bool = False,
         cold_start: bool = True) -> int:  # fmt: skip
    from teleop.warm import warm

    contact = first_contact() if cold_start else None  # first: its cold runs compile in processes of their own
    warm(cfg, "all", "teleop bench", quiet, here=True)  # loaded here: the sweep runner's workers fork from it
    traces = delay_traces(cfg)
    doc: dict[str, Any] = {
        "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "commit": _commit(),
        "machine": {"arch": platform.machine(), **host_facts()},  # CPU model, cores, kernel, preemption, python
        "step_cost": {c: _step_costs(cfg, c, steps) for c in ALL},
        "offline": {
            "compiled": realtime_factor(cfg, "anfis-dob", duration, repeats, partial(simulate, traces=traces)),
            "lanes": lanes_factor(cfg, "anfis-dob", duration, repeats, traces),
            "stepwise": realtime_factor(
                cfg, "anfis-dob", min(duration, 5.0), 1, partial(simulate_stepwise, traces=traces)
            ),
            "naive": realtime_factor(cfg, "anfis-dob", min(duration, 5.0), 1, _naive_run),
        },
        "sweep": {
            "compiled": sweep_throughput(cfg, sweep_runs, duration),
            "naive": sweep_throughput(cfg, max(2, os.cpu_count() or 1), min(duration, 2.0), naive=True),
        },
        "startup_s": {r: _startup(r, cfg.sim.dt, startup_repeats, startup_window) for r in ("master", "slave")},
    }
    if contact is not None:
        doc["first_contact"] = contact
    if as_json:
        print(json.dumps(doc, indent=2))
        return 0
    m = doc["machine"]
    pre = m["preemption"]
    print(
        f"host: {m['cpu']} ({m['arch']}), kernel {m['kernel']}, preemption {pre['model']} "
        f"(from {pre['source']}{', dynamic' if pre['dynamic'] else ''}), cpuidle {m['cpuidle_driver']}"
    )
    print(f"per-side step cost (control + plant) [us], python {m['python']}, {m['cores']} cores; "
          f"median / p99 over {steps} steps")  # fmt: skip
    print(f"{'controller':<10} {'side':<7} {'kernel':>15} {'process':>15} {'naive':>15} {'naive/kernel':>13}")
    for c, d in doc["step_cost"].items():
        for side in ("master", "slave"):
            k, p, n = d["kernel"][side], d["process"][side], d["naive"][side]
            cells = " ".join(f"{v['median_us']:>7.2f} /{v['p99_us']:>6.1f}" for v in (k, p, n))
            print(f"{c:<10} {side:<7} {cells} {n['median_us'] / k['median_us']:>12.0f}x")
    for name, o in doc["offline"].items():
        runs = f"{o['runs']} runs of " if "runs" in o else ""
        per = f" ({o['per_side_step_us']:.2f} us per side-step)" if "per_side_step_us" in o else ""
        print(f"offline anfis-dob, {name:<8}: {runs}{o['duration_s']:g} s simulated in {o['median_wall_s']:.3f} s "
              f"wall: {o['realtime_factor']:.1f}x real time{per}")  # fmt: skip
    for name, w in doc["sweep"].items():
        print(
            f"sweep, {name:<8}: {w['runs']} runs of {w['duration_s']:g} s on {w['cores']} cores in "
            f"{w['wall_s']:.2f} s: {w['sim_s_per_s']:.0f} simulated s per s "
            f"({w['sim_s_per_s_per_core']:.0f} per core)"
        )
    for role, v in doc["startup_s"].items():
        f = lambda x: "failed" if x is None else f"{x:.2f} s"  # noqa: E731
        print(f"start-up to the first tick, {role}: cold {f(v['cold'])}, warm {f(v['warm'])} (median of "
              f"{v['repeats']}; {f(v['warm_rerun'])} with its .rrd tee)")  # fmt: skip
    for v in doc.get("first_contact", {}).values():
        cells = []
        for phase in ("cold", "warm"):
            r = v[phase]
            tick = f"first tick {r['first_tick_s']:.1f} s, " if r.get("first_tick_s") is not None else ""
            cells.append(f"{phase} {tick}{r['wall_s']:.1f} s wall, peak {r['peak_rss_mb']:.0f} MB"
                         f"{'' if r['ok'] else ' (FAILED)'}")  # fmt: skip
        print(f"teleop {' '.join(v['argv'][:3])}...: " + "; ".join(cells))
    return 0
