"""Real processes, real Zenoh on loopback, real files: ``teleop run`` end to end."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from channel.fates import CAUSES, load_channel_trace
from common.config import Config
from common.runtime.sideloop import ARM_EVERY, load_side_trace
from common.runtime.tracefile import read_trace, trace_path
from common.sim.lockstep import simulate
from common.sim.metrics import compute
from tests.test_sim import _read_scalars

pytestmark = pytest.mark.live
ROOT = Path(__file__).resolve().parents[1]
TELEOP = [sys.executable, "-m", "teleop"]
LAW = stats.foldnorm(0.1 / 0.01, scale=0.01)
PERIODS = 10_000  # the live run's 10 s at 1 kHz
# Periods a side runs rather than skips (overrun policy) are the host's timing, a figure the soak
# judges: a fresh-clone CI run on a loaded 2-GHz VM (2026-12-15) ran 67 % of them. These tests
# check that nothing is lost of what ran, and ask only that most of it ran.
MOST = 0.5 * PERIODS


@pytest.fixture(scope="module")
def live_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, subprocess.CompletedProcess]:
    out = tmp_path_factory.mktemp("live")
    r = subprocess.run([*TELEOP, "run", "--duration", "10", "--rerun", f"save:{out / 'all.rrd'}", "--out", str(out)],
                       cwd=ROOT, capture_output=True, text=True, timeout=180)  # fmt: skip
    return out, r


def test_run_exits_zero_and_every_process_exits_zero(live_run) -> None:
    out, r = live_run
    assert r.returncode == 0, r.stderr[-3000:]
    doc = json.loads((out / "run.json").read_text())
    assert doc["ok"] is True and doc["failure"] is None
    for name in ("master", "slave"):
        p = doc["processes"][name]
        assert p["exit_code"] == 0
        assert p["ticks"] + p["skipped"] == PERIODS  # every period was run or skipped, counted
        assert p["ticks"] > MOST
        assert p["published"] == p["ticks"]
        assert set(p["lateness_us"]) >= {"p50", "p99", "max"}
        assert p["packets"]["accepted"] > 500
        assert p["packets"]["received"] == p["packets"]["accepted"] + sum(p["packets"]["rejected"].values())
    ch = doc["processes"]["channel"]
    assert set(ch["release_error_us"]) >= {"p50", "p99", "max"}
    for d in ("m2s", "s2m"):
        v = ch["directions"][d]
        assert v["in"] > MOST and v["delivered"] + sum(v["dropped"].values()) <= v["in"]


def test_every_packet_is_accounted_for(live_run) -> None:
    out, _ = live_run
    acc = json.loads((out / "run.json").read_text())["accounting"]
    for d in ("m2s", "s2m"):
        a = acc[d]
        assert a["published"] > MOST
        assert a["lost_before_channel"] == 0  # reliable, BLOCK: Zenoh lost nothing on the way in
        assert a["unaccounted"] == {"channel": 0, "channel_to_receiver": 0, "receiver": 0}, a


def test_delays_the_slave_measured_follow_the_injected_law(live_run) -> None:
    out, _ = live_run
    slave, ch = load_side_trace(out, "slave"), load_channel_trace(out)
    measured = slave["rx_delay"]
    sent = json.loads((out / "run.json").read_text())["processes"]["master"]["published"]
    assert len(measured) > 0.95 * sent  # all but the last ~100 ms in flight at the end
    applied = ch["m2s_delay"]
    assert stats.kstest(applied, LAW.cdf).pvalue > 0.01  # the channel's draws themselves, all of them
    assert stats.kstest(applied + 0.01, LAW.cdf).pvalue < 1e-6  # and the test can tell a wrong law
    # What the slave measured is, packet by packet, that delay plus the transport: two Zenoh
    # hops and the channel's release error, sub-millisecond but with a tail when the machine
    # is loaded (which is why a KS test of the received delays themselves was flaky). The tail
    # is the host's timing, a figure (printed; the soak judges it), not a pass/fail here: its
    # p99 was under 10 ms in earlier sessions' runs and 10.7 and 12.3 ms in two runs on
    # 2026-12-15, with the transport code unchanged.
    by_seq = dict(zip(ch["m2s_seq"].tolist(), applied.tolist()))
    extra = np.array([d - by_seq[q] for q, d in zip(slave["rx_seq"].tolist(), measured.tolist()) if q in by_seq])
    assert len(extra) > 0.99 * len(measured)
    assert extra.min() > -1e-4  # never before the channel let it go
    assert np.median(extra) < 2e-3, np.percentile(extra, [50, 99, 100])
    print("transport beyond the channel's delay: p50/p99/max [ms]", np.percentile(extra, [50, 99, 100]) * 1e3)


def test_tracking_metrics_match_the_offline_simulator(live_run) -> None:
    out, _ = live_run
    live = json.loads((out / "run.json").read_text())["metrics"]
    cfg = Config()
    off = compute(cfg, simulate(replace(cfg, sim=replace(cfg.sim, duration=10.0)), "anfis-dob", 1))
    assert live["diverged"] is False
    for key in ("slave_impedance_rmse_m", "master_impedance_rmse_m", "master_slave_rmse_m", "force_rmse_n"):
        assert np.isfinite(live[key])
        assert 0.33 * off[key] < live[key] < 3.0 * off[key], (key, live[key], off[key])
    sent = json.loads((out / "run.json").read_text())["processes"]["master"]["published"]
    assert live["transport_extra_latency_us"]["m2s"]["count"] > 0.95 * sent
    # beyond the paper: the same drift and energy metrics as offline
    assert 0.2 * off["position_drift_m"] < live["position_drift_m"] < 5.0 * off["position_drift_m"]
    assert np.isfinite(live["channel_energy_j"]) and np.isfinite(live["operator_energy_j"])


def test_teleop_report_shows_a_live_run_in_its_own_table(live_run, tmp_path: Path) -> None:
    out, _ = live_run
    doc = json.loads((out / "run.json").read_text())
    assert doc["config"]["sim"]["dt"] == 0.001 and doc["config"]["coupling"]["architecture"] == "paper"
    page = tmp_path / "report.html"
    r = subprocess.run([*TELEOP, "report", str(out), "--out", str(page)], cwd=ROOT, capture_output=True, text=True,
                       timeout=120)  # fmt: skip
    assert r.returncode == 0 and "1 runs, 0 sweeps" in r.stdout, r.stderr
    html = page.read_text()
    assert ": paper, live run</h3>" in html
    slave_imp = f"{doc['metrics']['slave_impedance_rmse_m'] * 1e3:.3f}"
    assert f"<td>{slave_imp}</td>" in html


def test_recording_holds_one_recording_with_all_three_processes(live_run) -> None:
    from rerun.chunk import RrdReader

    out, _ = live_run
    reader = RrdReader(str(out / "all.rrd"))
    recs = reader.recordings()
    assert len(recs) == 1 and recs[0].application_id == "teleop"
    rows: dict[str, int] = {}
    for ch in RrdReader(str(out / "all.rrd")).stream():
        if not ch.is_static:
            rows[ch.entity_path] = rows.get(ch.entity_path, 0) + ch.to_record_batch().num_rows
    doc = json.loads((out / "run.json").read_text())
    ticks = {n: doc["processes"][n]["ticks"] for n in ("master", "slave")}
    ch = doc["processes"]["channel"]["directions"]
    assert rows["/x/master"] == ticks["master"]  # every tick reached the recording
    assert rows["/x/slave"] == ticks["slave"]
    assert rows["/delay/channel_m2s"] == ch["m2s"]["in"] > MOST  # every packet's fate, as it arrived
    assert rows["/timing/channel_release_error"] > 0.95 * (ch["m2s"]["delivered"] + ch["s2m"]["delivered"])
    k = np.asarray(read_trace(trace_path(out, "slave", "ticks"))["k"]).astype(np.int64)
    assert rows["/arms/slave"] == np.count_nonzero(k % ARM_EVERY == 0) > 0.5 * MOST / ARM_EVERY  # every drawing
    assert rows["/timing/master_lateness"] == ticks["master"]
    # and each entity holds its own column of the ticks trace, value for value
    master = read_trace(trace_path(out, "master", "ticks"))
    for entity, cols in (
        ("/x/master", ("x.0", "x.1")),
        ("/x/desired", ("xd.0", "xd.1")),
        ("/force/f_h", ("f_meas.0", "f_meas.1")),
        ("/timing/master_lateness", ("lateness_us",)),
    ):
        want = np.column_stack([master[c] for c in cols])
        assert np.array_equal(_read_scalars(out / "all.rrd", entity), want), entity


def test_killing_a_child_fails_the_run_fast_and_names_it(tmp_path: Path) -> None:
    proc = subprocess.Popen([*TELEOP, "run", "--duration", "120", "--rerun", "off", "--out", str(tmp_path)],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        deadline = time.monotonic() + 90
        while not (tmp_path / "session.json").exists() or not (tmp_path / "slave.log").exists():
            assert time.monotonic() < deadline and proc.poll() is None
            time.sleep(0.1)
        line = proc.stdout.readline()  # "... connected; ..." once all three are up
        assert "connected" in line, line
        time.sleep(1.0)
        pids = json.loads((tmp_path / "session.json").read_text())["pids"]
        t_kill = time.monotonic()
        os.kill(pids["slave"], signal.SIGKILL)
        _, err = proc.communicate(timeout=30)
        assert time.monotonic() - t_kill < 15
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1
    assert "slave died" in err and "SIGKILL" in err
    doc = json.loads((tmp_path / "run.json").read_text())
    assert doc["ok"] is False and "slave" in doc["failure"]
    for name in ("master", "channel"):  # the survivors were stopped cleanly and reported
        assert "error" not in doc["processes"][name]


def test_sigterm_stops_the_run_cleanly_and_everything_is_written(tmp_path: Path) -> None:
    proc = subprocess.Popen([*TELEOP, "run", "--duration", "120", "--rerun", f"save:{tmp_path / 'r.rrd'}",
                             "--out", str(tmp_path)], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)  # fmt: skip
    try:
        line = proc.stdout.readline()
        assert "connected" in line, line + proc.stderr.read()[-2000:] if proc.poll() is not None else line
        time.sleep(3.0)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    doc = json.loads((tmp_path / "run.json").read_text())
    assert proc.returncode == 0, f"{doc['failure']}\n{err[-3000:]}"  # the supervisor's reason, and its stderr
    assert doc["ok"] is True
    for name in ("master", "slave"):
        assert doc["processes"][name]["exit_code"] == 0
        assert 1500 < doc["processes"][name]["ticks"] < 20000
    assert (tmp_path / "r.rrd").stat().st_size > 100_000


def test_the_link_is_changed_while_running(tmp_path: Path) -> None:
    duration = 12.0  # long enough that both link calls land while it runs, even on a loaded machine
    proc = subprocess.Popen([*TELEOP, "run", "--duration", str(duration), "--rerun", "off", "--out", str(tmp_path)],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        line = proc.stdout.readline()
        assert "connected" in line, line
        session = json.loads((tmp_path / "session.json").read_text())
        time.sleep(2.0)
        link = [*TELEOP, "link", "--run-id", session["run_id"], "--connect", session["zenoh_endpoint"],
                "--connect-timeout", "5"]  # fmt: skip
        r = subprocess.run([*link, "--set", "m2s.loss=1.0", "s2m.delay.mean=0.2"], cwd=ROOT, capture_output=True,
                           text=True, timeout=30)  # fmt: skip
        assert r.returncode == 0, r.stderr
        assert json.loads(r.stdout)["m2s"]["loss"] == 1.0
        bad = subprocess.run([*link, "--set", "m2s.limit=-3"], cwd=ROOT, capture_output=True, text=True, timeout=30)
        assert bad.returncode == 1 and "channel.m2s.limit" in bad.stdout
        time.sleep(3.0)  # seconds of the changed link, then a clean stop (the duration is the upper bound)
        proc.send_signal(signal.SIGTERM)
        proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0
    ch = json.loads((tmp_path / "run.json").read_text())["processes"]["channel"]["directions"]
    assert ch["m2s"]["changes"] == 1 and ch["m2s"]["params"]["loss"] == 1.0
    events = json.loads((tmp_path / "run.json").read_text())["processes"]["channel"]["events"]
    t_change = next(e["t"] for e in events if e["text"].startswith("link m2s"))
    assert t_change < duration - 1.0, events
    # every packet that reached the channel after the change is dropped for loss (timed from the
    # channel's own note, not from our sleep; 5 ms for the note to be taken after the change)
    fates = read_trace(trace_path(tmp_path, "channel", "m2s"))
    arrival = np.asarray(fates["arrival_s"])
    after = arrival > t_change + 5e-3
    assert after.sum() > 0.5 * (arrival.max() - t_change) / 1e-3 > 1000, (t_change, arrival.max(), after.sum())
    assert (np.asarray(fates["cause"])[after] == CAUSES.index("loss")).all()
    assert ch["m2s"]["dropped"]["loss"] >= after.sum()
    assert ch["s2m"]["delay_s"]["p99"] > 0.18  # the later delays come from the new mean


def test_bad_config_stops_the_run_before_any_process_starts(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[channel.m2s.delay]\nstd = -1.0\n")
    r = subprocess.run([*TELEOP, "run", "--config", str(bad), "--out", str(tmp_path / "o"), "--rerun", "off"],
                       cwd=ROOT, capture_output=True, text=True, timeout=60)  # fmt: skip
    assert r.returncode == 2
    assert "channel.m2s.delay.std" in r.stderr
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("tokens,expected", [
    (["serve"], ("serve", None)), (["off"], ("off", None)), (["save:/x/y.rrd"], ("save", "/x/y.rrd")),
    (["save", "f.rrd"], ("save", "f.rrd")), (["connect", "rerun+http://h:1/proxy"], ("connect", "rerun+http://h:1/proxy")),
])  # fmt: skip
def test_rerun_sink_choices_parse(tokens, expected) -> None:
    from teleop.live.supervisor import parse_rerun

    assert parse_rerun(tokens) == expected


@pytest.mark.parametrize("tokens", [["save"], ["spawn", "x"], ["bogus"], ["connect"], ["off", "a", "b"]])
def test_bad_rerun_sink_choices_are_explained(tokens) -> None:
    from teleop.live.supervisor import parse_rerun

    with pytest.raises(ValueError, match="--rerun"):
        parse_rerun(tokens)
