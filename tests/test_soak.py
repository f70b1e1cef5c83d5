"""``teleop soak`` end to end: the default profile's one-minute cycle, and soaks that must fail.

Timing figures (lateness, overruns, release error) are printed, not asserted:
they depend on how busy this shared machine is (docs/soak.md). Everything
else the soak judges is asserted here.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.live
ROOT = Path(__file__).resolve().parents[1]
TELEOP = [sys.executable, "-m", "teleop"]
TIMING = ("lateness p99", "overruns", "release error")


@pytest.fixture(scope="module")
def default_soak(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, subprocess.CompletedProcess]:
    out = tmp_path_factory.mktemp("soak")
    r = subprocess.run([*TELEOP, "soak", "--rerun", f"save:{out / 'soak-all.rrd'}", "--out", str(out)], cwd=ROOT,
                       capture_output=True, text=True, timeout=400)  # fmt: skip
    print(r.stdout[-6000:])
    return out, r


def test_the_default_soak_holds_every_invariant_but_timing_which_is_reported(default_soak) -> None:
    out, r = default_soak
    doc = json.loads((out / "soak.json").read_text())
    assert r.returncode == (0 if doc["verdict"] == "pass" else 1), r.stderr[-3000:]
    functional = [v for v in doc["violations"] if not any(t in v for t in TIMING)]
    assert functional == [], functional
    assert len(doc["phases"]) == 9 and doc["duration_s"] == 60.0
    assert doc["host"]["kernel"] == os.uname().release and doc["host"]["cores"] == os.cpu_count()  # what timing ran on
    for p in doc["phases"]:
        m, s = p["master"]["lateness_us"]["p99"], p["slave"]["lateness_us"]["p99"]
        ovr = f"{p['master']['overruns']}/{p['slave']['overruns']}"
        print(f"{p['name']}: lateness p99 {m:.0f}/{s:.0f} us, overruns {ovr}, "
              f"release p99 {p['channel']['release_error_burst_heads_us']['p99']:.0f} us")  # fmt: skip


def test_every_packet_is_accounted_for_across_kills(default_soak) -> None:
    out, _ = default_soak
    doc = json.loads((out / "soak.json").read_text())
    for d in ("m2s", "s2m"):
        lg = doc["ledger"][d]
        assert lg["unaccounted"] == 0, lg
        # outside the faults (whose length is the restarts' start-up: checked below), the channel's
        # own losses are the loss phase's ~20 % of 6 s and a few corrupted and late packets
        outside = lg["published"] - sum(lg["lost_in_fault"].values())
        assert lg["published"] > 50_000 and lg["arrived"] > 0.9 * outside, lg
        assert lg["dropped"].get("loss", 0) > 500  # the loss phase's bursts
        assert lg["corrupted"] > 50  # the impairment phase's bit flips, caught by the checksum
        assert lg["lost_in_fault"].get("channel killed", 0) > 1000  # ~3 s without a network
    assert doc["ledger"]["m2s"]["lost_in_fault"].get("slave killed", 0) > 1000  # nobody listening


def test_killed_processes_came_back_and_the_others_rode_it_out(default_soak) -> None:
    out, _ = default_soak
    doc = json.loads((out / "soak.json").read_text())
    assert {k["name"] for k in doc["kills"]} == {"channel", "slave"}
    for k in doc["kills"]:
        assert k["outage_s"] is not None and k["outage_s"] < 10.0, k
        # the survivors saw it through liveliness, fast: the master always (it outlives every kill)
        assert "master-0" in k["detected_s"] and all(v is not None and v < 1.5 for v in k["detected_s"].values()), k
    names = [(i["name"], i["instance"]) for i in doc["instances"]]
    assert sorted(names) == [("channel", 0), ("channel", 1), ("master", 0), ("slave", 0), ("slave", 1)]
    master = next(i for i in doc["instances"] if i["name"] == "master")
    assert master["exit"] == "exit code 0" and master["killed_t"] is None
    kill_phases = [p for p in doc["phases"] if any(f.startswith("kill") for f in p["faults"])]
    for p in kill_phases:  # the master's loop never stopped: every tick of both kill phases ran, or was
        m = p["master"]  # skipped by the overrun policy with the clock kept (a busy machine skips some)
        assert m["ticks"] + m["skipped"] >= m["ticks_due"] - 2 and m["ticks"] > 0.8 * m["ticks_due"], m
        assert p["master"]["watchdog_trips"] >= 1  # and it noticed: force reflection off, then back


def test_every_hostile_packet_was_rejected_for_its_own_reason(default_soak) -> None:
    out, _ = default_soak
    doc = json.loads((out / "soak.json").read_text())
    for target in ("slave", "master"):
        h = doc["hostile"][target]
        assert h["from_final_stats"]
        sent = sum(x["sent"] for x in h["per_reason"].values())
        # The profile's 200 Hz for 3 s is 600. On a starved 2-core host the supervisor sent 246-539
        # (its puts wait for the GIL and the CPU the real-time processes leave): a known shortfall,
        # reported in soak.json. What is judged here is that every reason was sent often enough
        # to count and that each packet was rejected for its own reason.
        assert sent > 100 and all(x["sent"] >= 10 for x in h["per_reason"].values()), sent
        for reason, x in h["per_reason"].items():
            assert x["sent"] > 0 and x["rejected"] >= x["sent"], (target, reason, x)


def test_tracking_stayed_within_bound_outside_kill_phases(default_soak) -> None:
    out, _ = default_soak
    doc = json.loads((out / "soak.json").read_text())
    bound = doc["bounds"]["slave_impedance_rmse_m"]
    judged = [p for p in doc["phases"] if p["slave_impedance_rmse_m"] is not None]
    assert len(judged) == 7
    assert all(p["slave_impedance_rmse_m"] < bound for p in judged)


def test_memory_was_sampled_and_the_recording_holds_the_soak(default_soak) -> None:
    from rerun.chunk import RrdReader

    out, _ = default_soak
    doc = json.loads((out / "soak.json").read_text())
    first = {(m["name"], m["instance"]): m for m in doc["memory"]["instances"]}
    assert first[("master", 0)]["samples"] >= 55 and first[("master", 0)]["growth_after_warmup_mb"] is not None
    paths: dict[str, int] = {}
    for ch in RrdReader(str(out / "soak-all.rrd")).stream():
        if not ch.is_static:
            paths[ch.entity_path] = paths.get(ch.entity_path, 0) + ch.to_record_batch().num_rows
    assert paths.get("/soak/events", 0) >= 9  # one text log entry per phase at least
    # both slave instances' rows: as many as their trace files hold, but for the one batch of each
    # stream that the killed instance lost (its .rrd and its trace lose their last batches independently)
    ticks = sum(i["ticks"] for i in _slave_ticks(out))
    assert ticks > 50_000 and abs(paths["/x/slave"] - ticks) <= 400, (paths["/x/slave"], ticks)


def _slave_ticks(out: Path) -> list[dict]:
    from common.runtime.sideloop import load_side_trace

    dirs = [out, *sorted((out / "restarts").glob("slave-*"))]
    return [{"dir": d, "ticks": len(load_side_trace(d, "slave")["k"])} for d in dirs]


def test_a_bad_profile_stops_the_soak_before_anything_starts(tmp_path: Path) -> None:
    prof = tmp_path / "bad.toml"
    prof.write_text("[[phase]]\nduration_s = 5\nfault = [{ kind = 'kill', target = 'router', at_s = 1 }]\n")
    t = time.monotonic()
    r = subprocess.run([*TELEOP, "soak", "--profile", str(prof), "--rerun", "off", "--out", str(tmp_path / "o")],
                       cwd=ROOT, capture_output=True, text=True, timeout=60)  # fmt: skip
    assert r.returncode == 2 and "phase[0].fault[0].target" in r.stderr, r.stderr
    assert time.monotonic() - t < 20 and not (tmp_path / "o").exists()


def test_a_soak_fails_on_a_violated_bound_and_on_an_unexpected_death(default_soak, tmp_path: Path) -> None:
    # the default soak's files, judged again against an impossible tracking bound, must fail, naming it
    first = json.loads((default_soak[0] / "soak.json").read_text())
    assert first["phases"][0]["slave_impedance_rmse_m"] < 0.005
    strict = tmp_path / "strict.toml"  # its phase list is ignored: only its bounds count
    strict.write_text("[bounds]\nslave_impedance_rmse_m = 1e-9\n[[phase]]\nname = 'other'\nduration_s = 99\n")
    shutil.copytree(default_soak[0], tmp_path / "moved")  # the judge finds the files where they are now
    r = subprocess.run([*TELEOP, "soak", "--rejudge", str(tmp_path / "moved"), "--profile", str(strict)], cwd=ROOT,
                       capture_output=True, text=True, timeout=200)  # fmt: skip
    doc = json.loads((tmp_path / "moved" / "soak.json").read_text())
    assert [p["name"] for p in doc["phases"]] == [p["name"] for p in first["phases"]]
    assert r.returncode == 1 and doc["verdict"] == "fail", r.stderr
    assert any("slave impedance RMSE" in v for v in doc["violations"]), doc["violations"]
    for judged, ran in zip(doc["phases"], first["phases"]):
        assert judged["slave_impedance_rmse_m"] == ran["slave_impedance_rmse_m"]

    long = tmp_path / "long.toml"
    long.write_text("[[phase]]\nname = 'long'\nduration_s = 60\n")
    out = tmp_path / "b"
    p = subprocess.Popen([*TELEOP, "soak", "--profile", str(long), "--rerun", "off", "--out", str(out)], cwd=ROOT,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        for line in p.stdout:
            if "phase 0" in line:
                break
        time.sleep(1.0)
        os.kill(json.loads((out / "session.json").read_text())["pids"]["master"], signal.SIGKILL)
        p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
    doc = json.loads((out / "soak.json").read_text())
    assert p.returncode == 1 and doc["verdict"] == "fail"
    assert any(v.startswith("master died") for v in doc["violations"]), doc["violations"]
    assert doc["phases"][0]["t1"] == 60.0  # judged over what ran; the failure is named first
