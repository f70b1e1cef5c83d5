"""The offline simulator: determinism, the paper's claim, and the command's files."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from common.config import Config
from common.sim.lockstep import simulate
from common.sim.metrics import compute

ROOT = Path(__file__).resolve().parents[1]


def _short(seconds: float) -> Config:
    c = Config()
    return replace(c, sim=replace(c.sim, duration=seconds))


def test_same_seed_gives_bit_identical_runs_and_another_seed_does_not() -> None:
    cfg = _short(3.0)
    a, b, c = simulate(cfg, "anfis-dob", 4), simulate(cfg, "anfis-dob", 4), simulate(cfg, "anfis-dob", 5)
    for side in ("master", "slave"):
        for col in a.master:
            assert np.array_equal(getattr(a, side)[col], getattr(b, side)[col], equal_nan=True), col
    assert np.array_equal(a.delays_m2s, b.delays_m2s)
    assert not np.array_equal(a.delays_m2s, c.delays_m2s)
    assert not np.array_equal(a.slave["x"], c.slave["x"])


def test_applied_delays_in_a_run_match_the_configured_law() -> None:
    r = simulate(_short(10.0), "pid", 2)
    for d in (r.delays_m2s[:, 1], r.delays_s2m[:, 1]):
        assert len(d) == 10_000
        assert stats.kstest(d, stats.foldnorm(10.0, scale=0.01).cdf).pvalue > 0.01
    # independent per direction: the two streams are not the same draws
    assert not np.allclose(r.delays_m2s[:, 1], r.delays_s2m[:, 1])


def test_every_packet_is_accounted_for() -> None:
    r = simulate(_short(2.0), "dob", 3)
    for link, rx in (("m2s", "slave"), ("s2m", "master")):
        ch, st = r.channel[link], r.receivers[rx]
        assert ch["sent"] == r.steps
        assert ch["delivered"] + ch["in_flight_at_end"] + sum(ch["dropped"].values()) == ch["sent"] + ch["duplicated"]
        assert st["received"] == ch["delivered"]
        assert st["accepted"] + sum(st["rejected"].values()) == st["received"]


def test_divergence_is_detected_and_reported() -> None:
    c = _short(5.0)
    c = replace(c, impedance=replace(c.impedance, K=(1e7, 1e7), B=(1e-3, 1e-3)))
    r = simulate(c, "nominal", 1)
    m = compute(c, r)
    assert m["diverged"] is True and m["diverged_reason"]
    assert r.steps < 5000


@pytest.fixture(scope="module")
def paper_runs() -> dict[str, list[float]]:
    cfg = Config()  # the default scenario, 20 s
    out: dict[str, list[float]] = {"anfis-dob": [], "pid": [], "rbf": []}
    for seed in range(1, 6):
        for name in out:
            m = compute(cfg, simulate(cfg, name, seed))
            assert not m["diverged"]
            out[name].append(m["slave_impedance_rmse_m"])
    return out


@pytest.mark.parametrize("baseline", ["pid", "rbf"])
def test_papers_claim_anfis_dob_beats_the_baselines(paper_runs: dict[str, list[float]], baseline: str) -> None:
    for seed, (ours, theirs) in enumerate(zip(paper_runs["anfis-dob"], paper_runs[baseline]), start=1):
        assert ours < theirs, f"seed {seed}: anfis-dob {ours:.3e} m vs {baseline} {theirs:.3e} m"


@pytest.mark.slow
def test_sim_command_writes_everything_and_repeats_exactly(tmp_path: Path) -> None:
    from rerun.chunk import RrdReader

    def start(out: Path) -> subprocess.Popen:
        return subprocess.Popen(
            [sys.executable, "-m", "teleop", "sim", "--controller", "all", "--duration", "1.5", "--seed", "3",
             "--out", str(out), "--rrd", str(out / "run.rrd")],
            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip

    runs = [start(tmp_path / "a"), start(tmp_path / "b")]  # side by side: one command each
    done = [p.communicate(timeout=300) for p in runs]
    assert [p.returncode for p in runs] == [0, 0], [err[-2000:] for _, err in done]
    r1 = subprocess.CompletedProcess(runs[0].args, 0, *done[0])
    for name in ("anfis-dob", "anfis", "dob", "rbf", "pid", "nominal"):
        assert any(line.startswith(name + " ") for line in r1.stdout.splitlines()), r1.stdout
    m1 = json.loads((tmp_path / "a" / "metrics.json").read_text())
    m2 = json.loads((tmp_path / "b" / "metrics.json").read_text())
    assert m1["config"] == m2["config"]
    for name, res in m1["results"].items():
        for key in ("slave_impedance_rmse_m", "master_impedance_rmse_m", "master_slave_rmse_m", "force_rmse_n",
                    "dob_rmse_nm", "diverged", "steps", "wall_s", "delay_m2s_s", "delay_s2m_s"):  # fmt: skip
            assert key in res, (name, key)
        assert res["steps"] == 1500
        assert set(res["delay_m2s_s"]) >= {"mean", "std", "p50", "p99", "count"}
        assert (res["dob_rmse_nm"] is None) == (name not in ("anfis-dob", "dob"))
        same = {k: v for k, v in res.items() if k not in ("wall_s", "realtime_factor")}
        assert same == {k: v for k, v in m2["results"][name].items() if k not in ("wall_s", "realtime_factor")}

    trace = np.load(tmp_path / "a" / "trace.npz")
    assert trace["anfis-dob/slave/x"].shape == (1500, 2)
    assert trace["pid/master/tau"].shape == (1500, 2)
    figs = sorted(p.name for p in (tmp_path / "a" / "figures").glob("*.png"))
    assert figs == ["fig07_position_tracking.png", "fig08_velocity_and_dob.png", "fig09_weights_and_force.png",
                    "fig10_inputs_and_comparison.png"]  # fmt: skip
    assert all((tmp_path / "a" / "figures" / f).stat().st_size > 20_000 for f in figs)

    reader = RrdReader(str(tmp_path / "a" / "run.rrd"))
    rows = {}
    for ch in reader.stream():
        if ch.is_static:
            continue
        rows[ch.entity_path] = rows.get(ch.entity_path, 0) + ch.to_record_batch().num_rows
    assert rows["/anfis-dob/x/slave"] == 1500
    assert rows["/pid/force/F_s_hat"] == 1500
    assert rows["/rbf/arms/master"] > 30
    assert rows["/pid/passivity/slave_energy"] == rows["/pid/passivity/master_damper"] == 1500  # tdpa's, zero here
    assert np.allclose(_read_scalars(tmp_path / "a" / "run.rrd", "/dob/q/slave"), trace["dob/slave/q"])


def _read_scalars(path: Path, entity: str) -> np.ndarray:
    from rerun.chunk import RrdReader

    out = []
    for ch in RrdReader(str(path)).stream():
        if ch.entity_path != entity or ch.is_static:
            continue
        rb = ch.to_record_batch()
        col = next(c for c in rb.schema.names if c.endswith("Scalars:scalars"))
        t = next(c for c in rb.schema.names if c == "sim_time")
        ns = rb.column(t).cast("int64").to_pylist()
        out += list(zip(ns, rb.column(col).to_pylist()))
    out.sort(key=lambda r: r[0])
    return np.array([v for _, v in out])


def test_ks_of_sorted_delays_equals_scipy_kstest() -> None:
    """The metrics' KS test (one sort, no re-checks) gives scipy's statistic and p-value exactly."""
    from common.sim.metrics import ks_sorted

    law = stats.foldnorm(10.0, scale=0.01)
    rng = np.random.default_rng(3)
    for n, shift in ((7, 0.0), (500, 0.0), (20000, 0.0), (20000, 0.002)):
        x = np.abs(rng.normal(0.1, 0.01, n)) + shift
        ref = stats.kstest(x, law.cdf)
        assert ks_sorted(np.sort(x), law.cdf) == (ref.statistic, ref.pvalue)


def test_the_metrics_search_and_running_sum_are_numpys() -> None:
    """``last_at_or_before`` is ``np.searchsorted(t, x, "right") - 1`` on ascending ticks (ties,
    gaps, and x before the first and after the last tick included); ``running_sum`` is
    ``np.cumsum((a + b) * w)``, bit for bit (the channel energy's sign at 0 included)."""
    from common.sim.metrics import last_at_or_before, running_sum

    rng = np.random.default_rng(8)
    t = np.cumsum(rng.integers(1, 4, 3000)) * 1e-3  # ticks with gaps
    for x in (np.sort(rng.uniform(-0.5, t[-1] + 0.5, 1000)), t[500:900] - 0.1 + 1e-9, t.copy(), t[:0]):
        assert np.array_equal(last_at_or_before(t, x), np.searchsorted(t, x, side="right") - 1)
    assert last_at_or_before(t[:0], np.array([1.0])).tolist() == [-1]
    z = np.zeros(5)
    for a, b in ((rng.normal(size=5000), rng.normal(size=5000)), (-z, z), (z[:1], -z[:1]), (-z, -z), (z[:0], z[:0])):
        w = rng.uniform(0.5, 2.0, len(a))
        out, ref = running_sum(a, b, w), np.cumsum((a + b) * w)
        assert np.array_equal(out, ref) and np.array_equal(np.signbit(out), np.signbit(ref))
    assert np.all(np.signbit(running_sum(-z, -z, np.ones(5))))  # -0 + -0 stays -0, as in numpy
    with pytest.raises(ValueError, match="lengths"):
        running_sum(z, z, np.ones(4))


def test_weighted_sum_adds_in_index_order() -> None:
    """``weighted_sum`` is the plain in-order sum of p[i] * w[i], bit for bit (what makes it the
    same in every process: BLAS's dot would split a long one among threads)."""
    from common.sim.metrics import weighted_sum

    rng = np.random.default_rng(9)
    for n in (0, 1, 7, 20_000):
        p, w = rng.normal(size=n) * 10.0 ** rng.integers(-8, 8, n), rng.uniform(0.5, 2.0, n)
        acc = 0.0
        for a, b in zip(p.tolist(), w.tolist()):
            acc += a * b
        assert weighted_sum(p, w) == acc
    with pytest.raises(ValueError, match="lengths"):
        weighted_sum(np.ones(3), np.ones(2))


_METRICS_OF_A_RUN = """
import json, sys
import numpy  # first, so that teleop's one-BLAS-thread default does not apply
import teleop
from dataclasses import replace
from common.config import Config
from common.sim.lockstep import simulate
from common.sim.metrics import compute
cfg = Config()
cfg = replace(cfg, sim=replace(cfg.sim, duration=20.0))  # 20,000 ticks: BLAS threads a dot this long
print(json.dumps(compute(cfg, simulate(cfg, sys.argv[1], 3)), sort_keys=True))
"""


@pytest.mark.slow
def test_metrics_are_the_same_bits_whatever_blas_threads_the_process_has() -> None:
    """A sweep's rows are bit-identical to ``teleop sim`` in any worker: a Dask worker or a
    script that imports numpy before ``teleop`` keeps OpenBLAS's default of a thread per core,
    which split the energies' dots (their last bits differed before ``weighted_sum``)."""
    out = {}
    for threads in ("1", "4"):
        env = {**os.environ, "OPENBLAS_NUM_THREADS": threads}
        r = subprocess.run([sys.executable, "-c", _METRICS_OF_A_RUN, "pid"], cwd=ROOT, env=env,
                           capture_output=True, text=True, timeout=300)  # fmt: skip
        assert r.returncode == 0, r.stderr
        out[threads] = json.loads(r.stdout)
    assert out["1"]["operator_energy_j"] is not None
    assert out["1"] == out["4"]


def test_tick_periods_are_the_default_exactly_when_every_tick_held_one_period() -> None:
    """``tick_periods`` is None (one period each) for an offline run's ticks and any run
    without a gap, and numpy's rounded gaps otherwise: a gap of 1.5 periods rounds to 2, a NaN
    never passes for one period; ``impedance_error`` gives the same bits either way."""
    from common.sim.metrics import impedance_error, tick_periods

    def numpys(t: np.ndarray, dt: float) -> np.ndarray:
        return np.append(np.maximum(1, np.round(np.diff(t) / dt)), 1).astype(int)

    dt = 1e-3
    for t in (np.arange(20_000) * dt, 3.7 + np.arange(5000) * dt, np.arange(2) * dt, np.arange(40) * 0.0014):
        assert np.all(numpys(t, dt) == 1) and tick_periods(t, dt) is None
    assert tick_periods(np.zeros(1), dt) is None and tick_periods(np.zeros(0), dt) is None
    for t in (np.array([0.0, 1.5 * dt]), np.array([0.0, dt, 2 * dt, 5 * dt]), np.array([0.0, np.nan, 2 * dt]),
              np.cumsum(np.random.default_rng(3).integers(1, 4, 500)) * dt):  # fmt: skip
        with np.errstate(invalid="ignore"):  # NaN's cast to int
            ref, out = numpys(t, dt), tick_periods(t, dt)
        assert out is not None and np.array_equal(out, ref)
    assert tick_periods(np.array([0.0, 1.5 * dt]), dt).tolist() == [2, 1]
    cfg = Config()
    r = simulate(cfg, "pid", 3)
    assert tick_periods(r.t, cfg.sim.dt) is None
    ones = np.ones(r.steps, dtype=int)
    for side in (r.master, r.slave):
        a = impedance_error(cfg, side, side["xd"], side["dxd"], None)
        assert np.array_equal(a, impedance_error(cfg, side, side["xd"], side["dxd"], ones))
