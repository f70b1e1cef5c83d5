"""``teleop bench``: per-side step cost, the offline real-time factor, sweep throughput, start-up.

Per-side step = ``Side.control`` + ``Side.advance`` (controller, sensors and
one RK4 plant step), timed one call at a time with ``perf_counter_ns`` while
both sides run with a fixed 100-tick delay between them. Medians and p99 are
printed; on a shared 2-core VM expect run-to-run spread of 10-20 %.
Sweep throughput: simulated seconds per wall second of ``teleop sweep``'s
own runner over a process pool, overall and per core. Start-up: a master
and a slave process started with the origin at their spawn time (``--t0``),
as Zenoh peers with nothing to connect to; the first tick they run is their
start-up time (twice: cold, then warm file cache).
"""

from __future__ import annotations

import json
import platform
import statistics
import time
from collections import deque
from dataclasses import replace
from typing import Any

import numpy as np

from common.config import Config
from common.lockstep import make_sides, simulate
from teleop.simcmd import ALL


def step_costs(cfg: Config, controller: str, steps: int, lag: int = 100) -> dict[str, dict[str, float]]:
    """Median and p99 [us] of one control+plant step for each side."""
    master, slave = make_sides(cfg, controller, 0)
    dt = cfg.sim.dt
    past_m: deque = deque(maxlen=lag)
    past_s: deque = deque(maxlen=lag)
    cost = {"master": [], "slave": []}
    clock = time.perf_counter_ns
    for k in range(steps):
        t = k * dt
        rm = past_s[0] if len(past_s) == lag else None
        rs = past_m[0] if len(past_m) == lag else None
        a = clock()
        tm = master.control(t, rm)
        master.advance()
        b = clock()
        ts = slave.control(t, rs)
        slave.advance()
        c = clock()
        cost["master"].append(b - a)
        cost["slave"].append(c - b)
        past_m.append(tm.msg)
        past_s.append(ts.msg)
    return {
        side: {"median_us": float(np.median(v)) / 1e3, "p99_us": float(np.percentile(v, 99)) / 1e3}
        for side, v in cost.items()
    }


def realtime_factor(cfg: Config, controller: str, duration: float, repeats: int) -> dict[str, float]:
    """Simulated seconds per wall second of the whole lockstep run (median of repeats)."""
    c = replace(cfg, sim=replace(cfg.sim, duration=duration))
    walls = []
    for i in range(repeats):
        t0 = time.perf_counter()
        simulate(c, controller, seed=i + 1)
        walls.append(time.perf_counter() - t0)
    w = statistics.median(walls)
    return {"duration_s": duration, "median_wall_s": w, "realtime_factor": duration / w}


def sweep_throughput(cfg: Config, runs: int = 8, duration: float = 5.0) -> dict[str, float]:
    """Simulated seconds per wall second of the sweep runner (anfis-dob, pid; all cores)."""
    import os
    from concurrent.futures import ProcessPoolExecutor

    from common.grid import Run
    from teleop.sweep import run_one

    c = replace(cfg, sim=replace(cfg.sim, duration=duration))
    todo = [Run(("anfis-dob", "pid")[i % 2], (), i + 1) for i in range(runs)]
    cores = os.cpu_count() or 1
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=cores) as pool:
        list(pool.map(run_one, [c] * runs, [[]] * runs, todo))
    wall = time.perf_counter() - t0
    rate = runs * duration / wall
    return {"runs": runs, "duration_s": duration, "wall_s": wall, "sim_s_per_s": rate,
            "sim_s_per_s_per_core": rate / cores, "cores": cores}  # fmt: skip


def startup_s(role: str, dt: float) -> float | None:
    """Seconds from spawning a side process to its first tick (origin = spawn time)."""
    import subprocess
    import sys
    import tempfile
    from pathlib import Path

    from teleop.tracefile import read_trace, trace_path

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.time()
        argv = [sys.executable, "-m", role, "--mode", "peer", "--no-multicast-scouting", "--no-rerun",
                "--t0", repr(t0), "--duration", "4", "--out", tmp]  # fmt: skip
        r = subprocess.run(argv, capture_output=True, timeout=60)
        path = trace_path(Path(tmp), role, "ticks")
        if r.returncode != 0 or not path.exists():
            return None
        k = read_trace(path)["k"]
        return float(k[0]) * dt if len(k) else None


def main(cfg: Config, steps: int, duration: float, repeats: int, as_json: bool) -> int:
    doc: dict[str, Any] = {
        "machine": {"python": platform.python_version(), "cpu": platform.processor() or platform.machine()},
        "step_cost": {c: step_costs(cfg, c, steps) for c in ALL},
        "offline": realtime_factor(cfg, "anfis-dob", duration, repeats),
        "sweep": sweep_throughput(cfg),
        "startup_s": {
            r: {"cold": startup_s(r, cfg.sim.dt), "warm": startup_s(r, cfg.sim.dt)} for r in ("master", "slave")
        },
    }
    if as_json:
        print(json.dumps(doc, indent=2))
        return 0
    print(f"per-side step cost (control + plant), {steps} steps, python {doc['machine']['python']}")
    print(f"{'controller':<10} {'master p50':>11} {'master p99':>11} {'slave p50':>10} {'slave p99':>10}  [us]")
    for c, d in doc["step_cost"].items():
        m, s = d["master"], d["slave"]
        print(f"{c:<10} {m['median_us']:>11.1f} {m['p99_us']:>11.1f} {s['median_us']:>10.1f} {s['p99_us']:>10.1f}")
    o = doc["offline"]
    print(
        f"offline anfis-dob: {o['duration_s']:.0f} s simulated in {o['median_wall_s']:.2f} s wall "
        f"(median of {repeats}): {o['realtime_factor']:.1f}x real time"
    )
    w = doc["sweep"]
    print(f"sweep runner: {w['runs']} runs of {w['duration_s']:g} s on {w['cores']} cores in {w['wall_s']:.1f} s: "
          f"{w['sim_s_per_s']:.0f} simulated s per s ({w['sim_s_per_s_per_core']:.0f} per core)")  # fmt: skip
    for role, v in doc["startup_s"].items():
        f = lambda x: "failed" if x is None else f"{x:.2f} s"  # noqa: E731
        print(f"start-up to the first tick, {role}: cold {f(v['cold'])}, warm {f(v['warm'])}")
    return 0
