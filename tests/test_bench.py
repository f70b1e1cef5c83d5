"""``teleop bench --json`` prints every figure it promises, each in the order of magnitude it must have
against the naive reference (the figures themselves are the machine's: benchmarks/results/)."""

from __future__ import annotations

import importlib.util
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from teleop.warm import PACKAGES, write_bytecode

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_bench_json_has_every_figure() -> None:
    r = subprocess.run([sys.executable, "-m", "teleop", "bench", "--json", "--steps", "200", "--duration", "1",
                        "--repeats", "1", "--sweep-runs", "3", "--startup-repeats", "1", "--startup-window", "4",
                        "--no-cold-start"],
                       cwd=ROOT, capture_output=True, text=True, timeout=300)  # fmt: skip
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert set(doc["step_cost"]) == {"anfis-dob", "anfis", "dob", "rbf", "pid", "nominal"}
    for c, cost in doc["step_cost"].items():
        for side in ("master", "slave"):
            kernel, process, naive = (cost[path][side]["median_us"] for path in ("kernel", "process", "naive"))
            # the compiled step is two orders of magnitude under the naive one, the process's call in between
            assert 0 < kernel < process < naive and naive > 10 * kernel, (c, side, kernel, process, naive)
    rtf = {run: doc["offline"][run]["realtime_factor"] for run in ("compiled", "lanes", "stepwise", "naive")}
    assert rtf["compiled"] > rtf["stepwise"] > rtf["naive"] > 0, rtf
    assert doc["offline"]["lanes"]["per_side_step_us"] > 0
    for run in ("compiled", "naive"):
        assert doc["sweep"][run]["sim_s_per_s"] > 0 and doc["sweep"][run]["cores"] >= 1, run
    assert doc["sweep"]["compiled"]["sim_s_per_s"] > doc["sweep"]["naive"]["sim_s_per_s"]
    for role in ("master", "slave"):
        assert 0 < doc["startup_s"][role]["warm"] < 4  # the process started and ticked within its window
        assert 0 < doc["startup_s"][role]["warm_rerun"] < 4  # also with Rerun and its .rrd tee
    assert "first_contact" not in doc  # --no-cold-start


@pytest.mark.live
def test_command_start_times_the_first_tick_and_the_peak_rss(tmp_path: Path) -> None:
    """The first-contact figures' measurement, on this session's warm kernel cache (a cold one
    is the same code on an empty folder, half a minute on 2 cores): a live run's first tick comes
    after its start and before its end; the peak RSS is the tree's, more than Python's own."""
    from common.jit import cache_dir
    from teleop.bench import FIRST_CONTACT, command_start

    warm_cache = cache_dir().parent  # what TELEOP_NUMBA_CACHE names: the folder of numba-<hash>
    argv = [str(tmp_path / "run") if a == "OUT" else a for a in FIRST_CONTACT["run"]]
    r = command_start(argv, warm_cache)
    assert r["ok"], r
    assert 0 < r["first_tick_s"] < r["wall_s"] - 2.0, r  # 2 s of ticks after the first
    assert (tmp_path / "run" / "run.json").exists()
    assert 100 < r["peak_rss_mb"] < 4096, r
    sim = command_start(["sim", "--controller", "pid", "--duration", "0.5", "--no-figures", "--quiet", "--out",
                         str(tmp_path / "sim")], warm_cache)  # fmt: skip
    assert sim["ok"] and "first_tick_s" not in sim and sim["wall_s"] > 0, sim
    assert json.loads((tmp_path / "sim" / "metrics.json").read_text())["results"]["pid"]["steps"] == 500


def test_the_naive_baseline_is_the_same_computation() -> None:
    """benchmarks.naive must stay the core's step written naively, or its timing says nothing."""
    import math

    import numpy as np

    from benchmarks.naive import NaiveSide
    from common.build import make_sides
    from common.config import Config
    from common.net.codec import StateMsg

    cfg = Config()
    for c in ("anfis-dob", "anfis", "dob", "rbf", "pid", "nominal"):
        for side in make_sides(cfg, c, 0):
            naive = NaiveSide(cfg, side.role, c)
            for k in range(400):
                t = k * cfg.sim.dt
                r = (0.1 * math.sin(t), 0.05 * math.cos(3 * t))
                z = (0.0, 0.0)
                dx, ddx = (r, z) if side.role == "slave" else (z, r)
                tick = side.control(t, StateMsg(1, k, t, z, z, z, dx, ddx, z, z), t)  # fresh: no watchdog trip
                side.advance()
                y = naive.step(t, np.array(r))
                assert np.allclose(side.y, y, rtol=0, atol=1e-9), (c, side.role, k)
                assert np.allclose(tick.msg.dx, naive.dx, rtol=0, atol=1e-9), (c, side.role, k)
                assert np.allclose(tick.msg.ddx, naive.ddx, rtol=0, atol=1e-9), (c, side.role, k)


def test_warm_writes_the_bytecode_a_process_then_reads(tmp_path: Path) -> None:
    """Under PYTHONDONTWRITEBYTECODE (set on the CI VM) an import never writes __pycache__,
    so every process start compiled the project again; ``warm`` writes it, imports read it."""
    pkg = tmp_path / "common"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "m.py").write_text("X = 1\n")
    assert write_bytecode(tmp_path)
    assert Path(importlib.util.cache_from_source(str(pkg / "m.py"))).exists()
    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1", "PYTHONPATH": str(tmp_path)}
    r = subprocess.run([sys.executable, "-v", "-c", "import common.m"], env=env, cwd=tmp_path, capture_output=True,
                       text=True, timeout=60)  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert re.search(r"code object from '.*m\.cpython-\d+\.pyc'", r.stderr), r.stderr[-2000:]
    # This checkout: the session's warm-up (conftest) wrote every module the processes import.
    for name in PACKAGES:
        for src in (ROOT / name).rglob("*.py"):
            assert Path(importlib.util.cache_from_source(str(src))).exists(), src
