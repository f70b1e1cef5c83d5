"""Architectures beyond the paper's coupling: position-force, wave variables, and the slave's viscous environment.

Offline runs check the signals sample by sample (a constant delay makes the lag exact);
a live run checks that the real processes couple the same way through Zenoh and the codec.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from common.config import ConfigError, from_dict, from_toml
from common.runtime.sideloop import COLUMN, load_side_trace
from common.side.step import LOG_COLUMNS
from common.sim.lockstep import simulate
from common.sim.metrics import compute
from common.sim.result import SimResult

ROOT = Path(__file__).resolve().parents[1]
TELEOP = [sys.executable, "-m", "teleop"]
PF = {"architecture": "position-force", "environment": "viscous", "k_f": 0.8}
CONSTANT = {"delay": {"model": "constant", "mean": 0.1}}


def _run(coupling: dict, controller: str = "anfis-dob", channel: dict | None = None) -> SimResult:
    cfg = from_dict({"sim": {"duration": 4.0}, "coupling": coupling, "channel": channel or {}})
    return simulate(cfg, controller, seed=3)


def _lags(ref: np.ndarray, sent: np.ndarray) -> set[int]:
    """The shifts L with ref[k] == sent[k - L], k over the run's second half: each row must
    match the row sent 100 or 101 ticks before (0.1 s at 1 kHz; whether k dt + 0.1 is due
    at tick k + 100 depends on the rounding of both sides)."""
    used = set()
    for k in range(len(ref) // 2, len(ref)):
        hits = [L for L in (100, 101) if np.array_equal(ref[k], sent[k - L])]
        assert hits, (k, ref[k])
        used.add(hits[0])
    return used


def test_position_force_slave_follows_the_delayed_master_and_the_master_feels_the_slave() -> None:
    r = _run(PF, channel={"m2s": CONSTANT, "s2m": CONSTANT})
    m, s = r.master, r.slave
    assert _lags(s["xd"], m["x"]) and _lags(s["dxd"], m["dx"])
    # Before the first packet the slave holds where the master starts, at rest.
    first = int(np.argmax(np.isfinite(s["remote_age"])))  # the tick the first packet is used
    assert first in (100, 101)
    assert np.array_equal(s["xd"][:first], np.repeat(r.xd[:1], first, axis=0))
    assert not np.any(s["dxd"][:first])
    # The master's reflected force is k_f times the force the slave measured, as delayed.
    assert _lags(m["f_coupling"], 0.8 * s["f_meas"])
    assert np.array_equal(m["f_ext"], m["f_meas"] + m["f_coupling"])  # f_h plus the reflection
    # The master still follows the planned path.
    assert np.array_equal(m["xd"], r.xd)


def test_viscous_environment_opposes_the_slaves_own_motion() -> None:
    for arch in ("paper", "position-force"):
        s = _run({"architecture": arch, "environment": "viscous", "k_fe": 3.0}, "pid").slave
        assert np.array_equal(s["f_coupling"], -3.0 * s["dx"]), arch  # f_e, acting on the slave
        assert np.array_equal(s["f_meas"], s["f_coupling"]) and np.array_equal(s["f_ext"], s["f_coupling"])


def test_paper_environment_stays_the_delayed_master_velocity() -> None:
    r = _run({}, "pid", channel={"m2s": CONSTANT, "s2m": CONSTANT})
    assert _lags(r.slave["f_ext"], -5.0 * r.master["dx"])
    assert np.array_equal(r.slave["xd"], r.xd)  # both sides follow the planned path


def test_position_force_keeps_master_and_slave_together_where_the_paper_coupling_does_not() -> None:
    paper = compute(from_dict({"sim": {"duration": 4.0}}), _run({}))
    pf = compute(from_dict({"sim": {"duration": 4.0}, "coupling": PF}), _run(PF))
    assert not paper["diverged"] and not pf["diverged"]
    # Paper: each side follows x_d(t) under its own force, so they drift apart by
    # the impedance's compliance; position-force: the slave trails the master by the delay.
    assert pf["master_slave_rmse_m"] < 0.25 * paper["master_slave_rmse_m"]
    assert pf["slave_impedance_rmse_m"] < 2e-3


@pytest.mark.parametrize("key,value,match", [
    ("architecture", "waves", r"coupling\.architecture: must be one of 'paper', 'position-force', 'wave', 'pd-dampi"),
    ("environment", "mud", r"coupling\.environment: must be one of 'paper', 'viscous'"),
    ("k_f", -1.0, r"coupling\.k_f: must be >= 0"),
])  # fmt: skip
def test_bad_coupling_config_names_the_key(key: str, value: object, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        from_dict({"coupling": {key: value}})


def _wave(drift: float, channel: dict | None = None) -> SimResult:
    coupling = {"architecture": "wave", "environment": "viscous", "wave_drift": drift}
    cfg = from_dict({"sim": {"duration": 10.0}, "coupling": coupling, "channel": channel or {}})
    return simulate(cfg, "anfis-dob", seed=3)


def _channel_energy(r: SimResult) -> np.ndarray:
    """Energy into the wave channel [J] over time: F_m . dx_m - F_s . dx_s,d integrated."""
    f_m, f_s = -r.master["f_coupling"], -r.slave["f_coupling"]
    power = np.sum(f_m * r.master["dx"], axis=1) - np.sum(f_s * r.slave["dxd"], axis=1)
    return np.cumsum(power) * 1e-3


def test_wave_variables_follow_their_definitions() -> None:
    r = _wave(0.0)
    m, s, b = r.master, r.slave, 10.0
    f_m, f_s = -m["f_coupling"], -s["f_coupling"]
    # u = (b dx_m + F_m) / sqrt(2b) on the master; v = (b dx_w - F_s) / sqrt(2b) on the slave.
    assert np.allclose(m["wave"], (b * m["dx"] + f_m) / math.sqrt(2 * b), rtol=0, atol=1e-12)
    assert np.allclose(s["wave"], (b * s["dxd"] - f_s) / math.sqrt(2 * b), rtol=0, atol=1e-12)
    assert np.any(m["wave"]) and np.any(s["wave"])
    # The slave's reference is the integral of its reference velocity.
    assert np.allclose(np.diff(s["xd"], axis=0), 1e-3 * s["dxd"][:-1], rtol=0, atol=1e-15)


def test_the_pure_wave_channel_is_passive_under_a_constant_delay() -> None:
    constant = {"delay": {"model": "constant", "mean": 0.1}}
    e = _channel_energy(_wave(0.0, {"m2s": constant, "s2m": constant}))
    assert e.min() >= -1e-12 and e[-1] > 0.0  # it stores energy in flight, never gives out more than it got


def test_drift_compensation_pulls_the_slave_reference_back_to_the_delayed_master() -> None:
    lossy = {"m2s": {"loss": 0.2}}
    gaps = []
    for drift in (0.0, 1.0):
        r = _wave(drift, lossy)
        assert not r.diverged
        gaps.append(float(np.linalg.norm(r.slave["xd"][-1] - r.master["x"][-101])))
    assert gaps[1] < 0.7 * gaps[0], gaps


@pytest.mark.live
@pytest.mark.parametrize("architecture", ["position-force", "wave", "pd-damping", "tdpa"])
def test_the_architecture_runs_live_as_three_processes(tmp_path: Path, architecture: str) -> None:
    """The real processes couple the same way: under position-force every slave reference
    after the first packet is exactly a position the master published earlier (f64 through
    the codec); under waves, both sides send a live wave and stay together."""
    cfg = tmp_path / "arch.toml"
    cfg.write_text(
        f'[coupling]\narchitecture = "{architecture}"\nenvironment = "viscous"\n'
        '[coupling.human]\nmodel = "spring-damper"\n'
    )
    from_toml(cfg.read_text())  # valid
    out = tmp_path / "run"
    r = subprocess.run([*TELEOP, "run", "--duration", "3", "--config", str(cfg), "--rerun", "off", "--out", str(out)],
                       cwd=ROOT, capture_output=True, text=True, timeout=180)  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    m, s = load_side_trace(out, "master"), load_side_trace(out, "slave")
    if architecture == "position-force":
        sent = {tuple(row) for row in m["rows"][:, COLUMN["x"] : COLUMN["x"] + 2]}  # the master's x
        refs = s["refs"][:, :2]
        moving = ~np.all(refs == refs[0], axis=1)
        assert moving.sum() > 0.8 * len(refs)
        assert all(tuple(x) in sent for x in refs[moving])
    elif architecture == "tdpa":  # passive live too: a port never puts out what the other has not yet put in
        energy = [n for n, _ in LOG_COLUMNS].index("energy")
        col = sum(w for _, w in LOG_COLUMNS[:energy])
        lag = 50  # ticks: no packet arrives sooner than 0.05 s after it was sent under |N(0.1, 0.01)|
        for a, b in ((m, s), (s, m)):  # a's output against b's input as of 50 ticks before (ticks may be missed)
            e_out, e_in = a["rows"][:, col + 1], b["rows"][:, col]
            j = np.searchsorted(b["k"], a["k"] - lag, side="right") - 1
            e_in_then = np.where(j >= 0, e_in[np.maximum(j, 0)], 0.0)
            assert np.all(e_out <= e_in_then + 1e-12)
            assert e_in[-1] > 0.0
    elif architecture == "wave":
        wave = [n for n, _ in LOG_COLUMNS].index("wave")
        col = sum(w for _, w in LOG_COLUMNS[:wave])
        for side in (m, s):
            assert np.all(np.isfinite(side["rows"][:, col : col + 2])) and np.any(side["rows"][:, col])
    doc = json.loads((out / "run.json").read_text())
    # tdpa pays for passivity in transparency: its damper slows the slave (32.6 mm offline over 20 s)
    assert doc["metrics"]["master_slave_rmse_m"] < (0.1 if architecture == "tdpa" else 0.05)


@pytest.mark.slow
def test_a_sweep_compares_architectures_row_for_row_with_single_runs(tmp_path: Path) -> None:
    out = tmp_path / "sweep"
    r = subprocess.run([*TELEOP, "sweep", "--controllers", "anfis-dob", "--set",
                        "coupling.architecture=paper,position-force", "coupling.environment=viscous",
                        "--seeds", "2", "--duration", "1", "--no-figures", "--workers", "2", "--out", str(out)],
                       cwd=ROOT, capture_output=True, text=True, timeout=300)  # fmt: skip
    assert r.returncode == 0, r.stderr
    doc = json.loads((out / "summary.json").read_text())
    assert sorted(c["coupling.architecture"] for c in doc["cells"]) == ["paper", "position-force"]
    import csv

    with (out / "sweep.csv").open() as f:
        rows = list(csv.DictReader(f))
    for row in rows:
        cfg = from_dict({"sim": {"duration": 1.0}, "coupling": {"architecture": row["coupling.architecture"],
                                                                "environment": "viscous"}})  # fmt: skip
        single = compute(cfg, simulate(cfg, "anfis-dob", int(row["seed"])))
        assert float(row["master_slave_rmse_m"]) == single["master_slave_rmse_m"]


def _pd(controller: str, extra: dict | None = None, channel: dict | None = None) -> SimResult:
    coupling = {"architecture": "pd-damping", "human": {"model": "spring-damper", "offset": [0.0, 0.0],
                                                         "amplitude": [0.0, 0.0]}}  # fmt: skip
    cfg = from_dict({"sim": {"duration": 8.0}, "coupling": coupling, "channel": channel or {}, **(extra or {})})
    return simulate(cfg, controller, seed=3)


def test_pd_damping_law_pulls_each_side_toward_the_others_delayed_joints() -> None:
    from common.config import Config
    from common.model.arm import gravity

    constant = {"delay": {"model": "constant", "mean": 0.1}}
    r = _pd("nominal", channel={"m2s": constant, "s2m": constant})
    assert r.safety["master"]["tau_clipped"] == 0 and not r.diverged
    m, s = r.master, r.slave
    g = np.array([gravity(Config().master.nominal.k, tuple(q)) for q in m["q"]])
    law = g - 10.0 * m["dq"]  # B = 10 N m s/rad
    for k in range(len(m["q"]) // 2, len(m["q"]), 97):
        hits = [L for L in (100, 101) if np.allclose(m["tau"][k], law[k] - 50.0 * (m["q"][k] - s["q"][k - L]),
                                                     rtol=0, atol=1e-9)]  # fmt: skip
        assert hits, k
    assert not np.any(m["f_coupling"])  # nothing is reflected but through the joints


def test_pd_damping_converges_and_the_dob_removes_the_slaves_offset() -> None:
    """With the operator holding still, the arms settle together. The slave's constant
    disturbance d = [1, 1] N m and the nominal model's light gravity leave an offset of
    a few hundredths of a radian under the plain law (0.042 here, against K = 50 N m/rad),
    which the DOB inner loop takes away."""
    hold = {"path": {"kind": "hold"}}
    gaps = {}
    for c in ("nominal", "dob"):
        r = _pd(c, hold)
        assert not r.diverged
        gaps[c] = float(np.max(np.abs(r.master["q"][-1] - r.slave["q"][-1])))
    assert 0.005 < gaps["nominal"] < 0.05  # d and the 20 % light nominal gravity, against K = 50 N m/rad
    assert gaps["dob"] < 0.2 * gaps["nominal"], gaps


@pytest.mark.live
def test_the_pd_damping_gain_condition_is_checked_at_start_up(tmp_path: Path) -> None:
    cases = {
        "bad": ("pd_damping = 5.0\n", "stability needs 4 B_m B_s > (T*_m^2 + T*_s^2) K_m K_s"),
        "unbounded": ('[channel.m2s.delay]\nmodel = "pareto"\n', "channel.m2s: its delay model has no bound"),
        "slow": ("[channel.s2m.delay]\nmean = 0.3\n", "channel.s2m: delays reach 0.34 s"),
        "good": ("", None),
    }
    procs = {}
    for name, (extra, _) in cases.items():  # the four commands side by side
        f = tmp_path / f"{name}.toml"
        head = '[coupling]\narchitecture = "pd-damping"\n'
        f.write_text(head + extra)
        procs[name] = subprocess.Popen([*TELEOP, "sim", "--config", str(f), "--controller", "pid", "--duration",
                                        "0.2", "--no-figures", "--out", str(tmp_path / name)], cwd=ROOT,
                                       stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)  # fmt: skip
    for name, (_, expect) in cases.items():
        _, err = procs[name].communicate(timeout=120)
        assert procs[name].returncode == 0, err
        warned = [line for line in err.splitlines() if line.startswith("teleop: warning:")]
        assert (expect is None and not warned) or any(expect in w for w in warned), (name, err)


def test_force_sensorless_slave_reflects_its_dob_estimate() -> None:
    """Without a force sensor the slave's law and DOB know no external force, so d_hat takes
    in J^T f_e and the master feels J^-T d_hat. With an exact nominal model and no other
    disturbance, that estimate follows f_e nearly as well as the sensor does."""
    exact = {"slave": {"disturbance": {"constant": [0.0, 0.0]}, "nominal": {"m1": 1.0, "m2": 1.0}}}
    out = {}
    for source in ("measured", "estimated"):
        cfg = from_dict({"sim": {"duration": 10.0}, **exact,
                         "coupling": {"architecture": "position-force", "environment": "viscous",
                                      "force_source": source}})  # fmt: skip
        r = simulate(cfg, "dob", seed=1)
        out[source] = compute(cfg, r)["force_rmse_n"]
        if source == "estimated":
            assert not np.any(r.slave["f_meas"]) and not np.any(r.slave["f_ext"])  # no sensor, nothing known
            assert np.any(r.slave["f_coupling"])  # while the environment still pushes
    assert out["estimated"] < 0.4 and out["estimated"] < 2.0 * out["measured"], out


def test_force_sensorless_needs_a_dob_and_says_so(tmp_path: Path) -> None:
    cfg = tmp_path / "sensorless.toml"
    cfg.write_text('[coupling]\narchitecture = "tdpa"\nforce_source = "estimated"\n')
    with pytest.raises(ValueError, match="needs a controller with a DOB"):
        simulate(from_toml(cfg.read_text()), "pid", seed=1)
    for argv in (["sim", "--controller", "pid"], ["sweep", "--controllers", "anfis-dob,rbf", "--seeds", "1"]):
        r = subprocess.run([*TELEOP, *argv, "--config", str(cfg), "--out", str(tmp_path / "o")], cwd=ROOT,
                           capture_output=True, text=True, timeout=120)  # fmt: skip
        assert r.returncode == 2 and "coupling.force_source = 'estimated'" in r.stderr, (argv, r.stderr)
        assert not (tmp_path / "o").exists()
