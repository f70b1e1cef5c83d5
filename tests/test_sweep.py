"""``teleop sweep``: rows identical to single ``teleop sim`` runs, resumable, local and Dask alike."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from common.config import ConfigError
from common.runtime.configfile import load
from common.sim import metrics
from common.sim.lockstep import channel_plans, simulate
from common.sim.metrics import _delay_stats, compute, delay_stats
from common.sim.result import KEEP_TICKS
from teleop.offline.grid import Axis, apply, config_of, parse_values, runs
from teleop.offline.sweep import batches, flatten, groups

ROOT = Path(__file__).resolve().parents[1]
TELEOP = [sys.executable, "-m", "teleop"]
ARGS = ["--controllers", "anfis-dob,pid", "--delay-mean", "0.05:0.25:2", "--delay-std", "0.01", "--seeds", "2",
        "--duration", "1.5", "--no-figures"]  # fmt: skip


def test_value_specs() -> None:
    assert parse_values("0:0.5:11", "x")[1] == 0.05 and len(parse_values("0:0.5:11", "x")) == 11
    assert parse_values("0.1,0.2", "x") == (0.1, 0.2) and parse_values("3", "x") == (3,)
    assert parse_values("fifo,independent", "x") == ("fifo", "independent")
    assert parse_values("0:1e-9:4", "x")[1] == pytest.approx(3.333333333333e-10, rel=1e-12)
    for bad in ("0:1:x", "0:1:0", "", "1,,2", "0.1,0.1", "1:1:3"):
        with pytest.raises(ValueError):
            parse_values(bad, "--delay-mean")


def test_a_grid_sets_any_config_key_and_refuses_unknown_ones() -> None:
    base = load(None)
    assert apply(base, {"coupling.k_fe": 2.5}).coupling.k_fe == 2.5
    with pytest.raises(ConfigError, match=r"coupling\.k_fee: unknown config key"):
        apply(base, {"coupling.k_fee": 1.0})
    with pytest.raises(ConfigError, match=r"channel\.m2s\.loss"):
        apply(base, {"channel.m2s.loss": 2.0})
    axes = [Axis("delay_mean", ("channel.m2s.delay.mean", "channel.s2m.delay.mean"), (0.1, 0.3))]
    rs = runs(["pid"], axes, [1, 2])
    assert len(rs) == 4 and len({r.cell for r in rs}) == 2
    cfg = config_of(base, axes, rs[-1])
    assert cfg.channel.m2s.delay.mean == cfg.channel.s2m.delay.mean == 0.3


@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sweep") / "local"
    r = subprocess.run([*TELEOP, "sweep", *ARGS, "--workers", "2", "--out", str(out)], cwd=ROOT,
                       capture_output=True, text=True, timeout=600)  # fmt: skip
    assert r.returncode == 0, r.stderr
    return out


def _strip(rows: list[dict]) -> list[dict]:
    """Rows without the wall-clock column (the only one that may differ between two executions)."""
    return [{k: v for k, v in row.items() if k != "wall_s"} for row in rows]


def _rows(out: Path) -> list[dict]:
    with (out / "sweep.csv").open() as f:
        return list(csv.DictReader(f))


def test_sweep_rows_are_bit_identical_to_single_runs(local_sweep: Path) -> None:
    rows = _rows(local_sweep)
    assert len(rows) == 8
    base = load(None)
    base = replace(base, sim=replace(base.sim, duration=1.5))
    for row in (rows[0], rows[-1]):  # a sample: first and last
        cfg = apply(base, {"channel.m2s.delay.mean": float(row["delay_mean"]),
                           "channel.s2m.delay.mean": float(row["delay_mean"]),
                           "channel.m2s.delay.std": 0.01, "channel.s2m.delay.std": 0.01})  # fmt: skip
        single = flatten(compute(cfg, simulate(cfg, row["controller"], int(row["seed"]))))
        for key in ("slave_impedance_rmse_m", "master_slave_rmse_m", "force_rmse_n", "delay_m2s_s.mean"):
            assert float(row[key]) == single[key], key  # repr() round-trips a float exactly


def test_summary_has_median_p90_and_divergence_per_cell(local_sweep: Path) -> None:
    doc = json.loads((local_sweep / "summary.json").read_text())
    assert len(doc["cells"]) == 4
    for c in doc["cells"]:
        assert c["runs"] == 2 and c["divergence_rate"] == 0.0
        m = c["metrics"]["slave_impedance_rmse_m"]
        assert m["median"] <= m["p90"] and m["n"] == 2


def test_an_interrupted_sweep_resumes_without_rerunning_finished_runs(local_sweep: Path, tmp_path: Path) -> None:
    import shutil

    out = tmp_path / "resume"
    shutil.copytree(local_sweep, out)
    runs_dir = out / "runs"
    victims = sorted(runs_dir.glob("*/*.json"))[:3]
    kept = {p: p.stat().st_mtime_ns for p in sorted(runs_dir.glob("*/*.json"))[3:]}
    for p in victims:
        p.unlink()
    r = subprocess.run([*TELEOP, "sweep", *ARGS, "--workers", "1", "--out", str(out)], cwd=ROOT,
                       capture_output=True, text=True, timeout=600)  # fmt: skip
    assert r.returncode == 0 and "5 already done" in r.stdout, r.stdout
    assert all(p.exists() for p in victims)
    assert all(p.stat().st_mtime_ns == t for p, t in kept.items())  # finished runs were not redone
    assert _strip(_rows(out)) == _strip(_rows(local_sweep))


def test_a_diverging_run_is_a_recorded_result(tmp_path: Path) -> None:
    cfg = tmp_path / "wild.toml"
    cfg.write_text("[impedance]\nK = [1e7, 1e7]\nB = [1e-3, 1e-3]\n")  # as test_sim's divergence test
    out = tmp_path / "wild"
    r = subprocess.run([*TELEOP, "sweep", "--config", str(cfg), "--controllers", "nominal", "--seeds", "1",
                        "--duration", "5", "--no-figures", "--out", str(out)], cwd=ROOT, capture_output=True,
                       text=True, timeout=300)  # fmt: skip
    assert r.returncode == 0, r.stderr
    (row,) = _rows(out)
    assert row["diverged"] == "True"


def test_a_bad_grid_is_refused_before_anything_runs(tmp_path: Path) -> None:
    r = subprocess.run([*TELEOP, "sweep", "--set", "channel.m2s.loss=0:2:3", "--out", str(tmp_path / "x")], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)  # fmt: skip
    assert r.returncode == 2 and "channel.m2s.loss" in r.stderr and not (tmp_path / "x").exists()
    both = ["--delay-mean", "0.1,0.2", "--set", "channel.m2s.delay.mean=0.3", "--out", str(tmp_path / "y")]
    r = subprocess.run([*TELEOP, "sweep", *both], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "set by two axes" in r.stderr, r.stderr


@pytest.mark.slow
def test_a_dask_cluster_gives_the_same_rows(local_sweep: Path, tmp_path: Path) -> None:
    distributed = pytest.importorskip("dask.distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as lc:
        out = tmp_path / "dask"
        r = subprocess.run([*TELEOP, "sweep", *ARGS, "--executor", "dask", "--scheduler", lc.scheduler_address,
                            "--out", str(out)], cwd=ROOT, capture_output=True, text=True, timeout=600)  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert _strip(_rows(out)) == _strip(_rows(local_sweep))


def test_groups_put_the_runs_that_differ_only_in_the_controller_together() -> None:
    axes = [Axis("delay_mean", ("channel.m2s.delay.mean",), (0.1, 0.3))]
    work = batches(runs(["pid", "rbf", "dob"], axes, [1, 2, 3]), 2)
    got = groups(work)
    assert sorted(id(b) for g in got for b in g) == sorted(id(b) for b in work)  # each batch once
    assert len(got) == 4  # 2 delay means x 2 seed batches ([1, 2] and [3])
    for g in got:
        assert [b[0].controller for b in g] == ["pid", "rbf", "dob"]
        assert len({(b[0].params, tuple(r.seed for r in b)) for b in g}) == 1


def test_the_channel_draw_is_kept_read_only_and_not_for_a_trace(tmp_path: Path) -> None:
    cfg = load(None)
    a = channel_plans(cfg.channel.m2s, cfg.channel.s2m, 5, 300, 1e-3)
    assert channel_plans(cfg.channel.m2s, cfg.channel.s2m, 5, 300, 1e-3) is a
    assert channel_plans(cfg.channel.m2s, cfg.channel.s2m, 6, 300, 1e-3) is not a
    assert not any(arr.flags.writeable for p in a for arr in p)
    trace = tmp_path / "d.txt"
    trace.write_text("0.1\n0.12\n")
    link = replace(cfg.channel.m2s, delay=replace(cfg.channel.m2s.delay, model="trace", trace_file=str(trace)))
    traces = {"m2s": np.array([0.1, 0.12])}
    b = channel_plans(link, cfg.channel.s2m, 5, 300, 1e-3, traces)
    assert channel_plans(link, cfg.channel.s2m, 5, 300, 1e-3, traces) is not b  # the delays are not in the key
    c = channel_plans(link, cfg.channel.s2m, 5, 300, 1e-3, {"m2s": np.array([0.1, 0.13])})
    assert not np.array_equal(b[0].due, c[0].due)  # other recorded delays, other plan
    with pytest.raises(ValueError, match=r"channel\.m2s\.delay\.trace_file: the trace law"):
        channel_plans(link, cfg.channel.s2m, 5, 300, 1e-3)  # none given
    n = KEEP_TICKS + 1  # too long to keep
    assert channel_plans(cfg.channel.m2s, cfg.channel.s2m, 5, n, 1e-3) is not channel_plans(
        cfg.channel.m2s, cfg.channel.s2m, 5, n, 1e-3
    )


def test_kept_delay_stats_are_the_computed_ones_and_not_shared() -> None:
    law = load(None).channel.m2s.delay
    d = np.abs(np.random.default_rng(3).normal(law.mean, law.std, 2000))
    first = delay_stats(d, law)
    assert first == _delay_stats(d, law)
    first["mean"] = -1.0  # a caller's change stays its own
    assert delay_stats(d, law) == _delay_stats(d, law)
    e = d.copy()
    e[7] += 1e-3  # another sample: computed afresh, not taken for the first
    assert delay_stats(e, law) == _delay_stats(e, law) != _delay_stats(d, law)
    kept = metrics._kept_delay_stats.cache_info().currsize
    long = np.abs(np.random.default_rng(4).normal(law.mean, law.std, KEEP_TICKS + 1))
    assert delay_stats(long, law) == _delay_stats(long, law)
    assert metrics._kept_delay_stats.cache_info().currsize == kept  # not kept


def test_a_batchs_links_are_kept_for_the_same_plans_only_and_equal_the_computed_ones() -> None:
    """The runs of a cell's controllers share their batch's deliveries, ring and per-run delays and
    counts (``common.sim.lanelinks.links``): kept for the very same plan objects only (not for equal
    ones, other seeds, lengths or lane counts, nor where the plans are not kept), and equal to
    what each run's plan gives, for runs that end early too."""
    from common.sim import lanelinks as ll
    from common.sim.lockstep import _channel_plans, keeps_plans

    cfg = load(None)
    lossy = replace(cfg.channel.m2s, loss=0.1, duplicate=0.05, corrupt=0.05)
    n, dt = 400, 1e-3
    plans = [channel_plans(lossy, cfg.channel.s2m, seed, n, dt) for seed in (1, 2)]
    kept = ll.links(plans, n, dt, 8)
    assert ll.links([channel_plans(lossy, cfg.channel.s2m, s, n, dt) for s in (1, 2)], n, dt, 8) is kept
    equal = [plans[0], _channel_plans(lossy, cfg.channel.s2m, 2, n, dt)]  # drawn again: equal, not the same
    assert all(np.array_equal(x, y, equal_nan=True) for x, y in zip(equal[1][0], plans[1][0]))
    others = [(plans[:1], n), (plans[::-1], n), ([plans[0], channel_plans(lossy, cfg.channel.s2m, 3, n, dt)], n),
              (equal, n), (plans, n - 1)]  # fmt: skip
    for other, m in others:
        first = ll.links(plans, n, dt, 8)
        assert ll.links(other, m, dt, 8) is not first
    first = ll.links(plans, n, dt, 8)
    assert ll.links(plans, n, dt, 4) is not first
    unkept = ll.links(plans, n, dt, 8, keep=False)
    assert ll.links(plans, n, dt, 8) is not unkept
    trace = replace(lossy, delay=replace(lossy.delay, model="trace", trace_file="d.txt"))
    assert keeps_plans(lossy, cfg.channel.s2m, n) and not keeps_plans(trace, cfg.channel.s2m, n)
    assert not keeps_plans(lossy, cfg.channel.s2m, KEEP_TICKS + 1)
    for b, pair in enumerate(plans):
        for way, p in enumerate(pair):
            for steps in (n, 123):
                d = kept.delays(b, way, steps)
                assert np.array_equal(d, ll.delays(p, steps, dt)) and not d.flags.writeable
                assert kept.stats(b, way, steps, 300) == ll.link_stats(steps, 300, ll.plan_counts(p, steps))
            kept.stats(b, way, n, 300)["dropped"]["loss"] = -1  # a caller's change stays its own
            assert kept.stats(b, way, n, 300)["dropped"] == ll.plan_counts(p, n).dropped
    counts = ll.plan_counts(plans[0][ll.M2S], n)
    assert counts.dropped["loss"] > 0 and counts.copies > 0 and counts.corrupted > 0
