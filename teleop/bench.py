"""``teleop bench``: per-side step cost and the offline real-time factor.

Per-side step = ``Side.control`` + ``Side.advance`` (controller, sensors and
one RK4 plant step), timed one call at a time with ``perf_counter_ns`` while
both sides run with a fixed 100-tick delay between them. Medians and p99 are
printed; on a shared 2-core VM expect run-to-run spread of 10-20 %.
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


def main(cfg: Config, steps: int, duration: float, repeats: int, as_json: bool) -> int:
    doc: dict[str, Any] = {
        "machine": {"python": platform.python_version(), "cpu": platform.processor() or platform.machine()},
        "step_cost": {c: step_costs(cfg, c, steps) for c in ALL},
        "offline": realtime_factor(cfg, "anfis-dob", duration, repeats),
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
    return 0
