"""Crashes mid-run: kill -9 and restart of the channel, then of the slave."""

from __future__ import annotations

import itertools
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from common.runtime.sideloop import load_side_trace
from common.runtime.tracefile import read_trace, trace_path
from teleop.live.supervisor import free_port, wait_port

pytestmark = pytest.mark.live
ROOT = Path(__file__).resolve().parents[1]


def _wait_for(log: Path, text: str, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while text not in (log.read_text() if log.exists() else ""):
        assert time.monotonic() < deadline, f"{text!r} not in {log}"
        time.sleep(0.05)


def _events(doc: dict) -> list[str]:
    return [e["text"] for e in doc["events"]]


def test_channel_and_slave_killed_and_restarted_mid_run(tmp_path: Path) -> None:
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    common = ["--run-id", "faults", "--duration", "16", "--no-multicast-scouting", "--no-rerun"]
    logs: list = []

    def start(name: str, out: Path, *extra: str) -> subprocess.Popen:
        out.mkdir(exist_ok=True)
        log = (out / f"{name}.log").open("w")
        logs.append(log)
        return subprocess.Popen([sys.executable, "-m", name, *extra, *common, "--out", str(out)], cwd=ROOT,
                                stderr=log, stdout=subprocess.DEVNULL)  # fmt: skip

    channel_args = ("--listen", endpoint, "--mode", "router")
    side_args = ("--connect", endpoint, "--mode", "client")
    a, b = tmp_path / "first", tmp_path / "second"
    procs = {"channel": start("channel", a, *channel_args)}
    assert wait_port(port, 30, procs["channel"])
    procs["slave"] = start("slave", a, *side_args)
    procs["master"] = start("master", a, *side_args)
    try:
        _wait_for(a / "channel.log", "origin set", 40)
        time.sleep(3.5)
        os.kill(procs["channel"].pid, signal.SIGKILL)  # the network dies with it
        procs["channel"].wait()
        time.sleep(1.5)
        # same endpoint, no --t0: it must adopt the origin. No start-up probe either (--adopt-timeout 0):
        # the sides reconnect when they will, and the channel must ask them before it fixes an origin.
        procs["channel"] = start("channel", b, *channel_args, "--adopt-timeout", "0")
        _wait_for(b / "channel.log", "slave present", 30)  # the sides are back on the restarted channel
        time.sleep(1.0)
        os.kill(procs["slave"].pid, signal.SIGKILL)
        procs["slave"].wait()
        procs["slave"] = start("slave", b, *side_args)
        for name in ("master", "slave", "channel"):
            assert procs[name].wait(timeout=60) == 0, name
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
        for log in logs:
            log.close()
    master = json.loads((a / "master.json").read_text())
    slave = json.loads((b / "slave.json").read_text())
    channel = json.loads((b / "channel.json").read_text())
    ev = _events(master)
    # the master kept its loop on time through both crashes and noticed each one
    # (every one of its 16,000 periods run or skipped under the overrun policy; how many it had to skip
    # is the host's timing: a loaded CI run of the live test skipped a third)
    assert master["exit_code"] == 0 and master["ticks"] + master["skipped"] == 16_000 and master["ticks"] > 8_000
    assert master["lateness_us"]["p99"] < 5_000
    assert any("channel gone" in e for e in ev) and any("slave gone" in e for e in ev)
    assert master["safety"]["watchdog_trips"] >= 2
    assert any("watchdog recovered" in e for e in ev)
    # the restarted channel joined the same run instead of starting a new clock
    assert channel["t0_unix"] == master["t0_unix"] == slave["t0_unix"]
    assert any("adopted its origin" in e for e in _events(channel))
    assert channel["directions"]["m2s"]["delivered"] > 3000
    # the restarted slave joined late, on the same time base, and was accepted by the master
    assert any("joined late" in e for e in _events(slave))
    assert 3000 < slave["ticks"] < 12_000 and slave["packets"]["accepted"] > 300
    # and the master took the restarted slave's packets: it received them (sequence numbers from its
    # first tick on) and its watchdog recovered on them
    first = int(read_trace(trace_path(b, "slave", "ticks"))["k"][0])
    seq = np.asarray(read_trace(trace_path(a, "master", "rx"))["seq"])
    assert np.sum(seq >= first) > 0.8 * slave["ticks"]
    assert any("watchdog recovered" in e["text"] and e["t"] > first * 1e-3 for e in master["events"])


@pytest.mark.filterwarnings("ignore:RRD file has no footer")  # a killed writer cannot write one
def test_a_killed_side_loses_at_most_the_last_batch_of_its_recording(tmp_path: Path) -> None:
    """SIGKILL gives no chance to flush: what reached the .rrd tee before it is all there is."""
    from rerun.chunk import RrdReader

    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    common = ["--run-id", "killrec", "--duration", "8", "--no-multicast-scouting", "--out", str(tmp_path)]
    procs = {}
    with (tmp_path / "logs.txt").open("w") as log:
        procs["channel"] = subprocess.Popen([sys.executable, "-m", "channel", "--listen", endpoint, "--mode", "router",
                                             *common], cwd=ROOT, stderr=log)  # fmt: skip
        try:
            assert wait_port(port, 30, procs["channel"])
            for name in ("slave", "master"):
                procs[name] = subprocess.Popen([sys.executable, "-m", name, "--connect", endpoint, "--mode", "client",
                                                *common], cwd=ROOT, stderr=log)  # fmt: skip
            _wait_for(tmp_path / "logs.txt", "origin set", 40)
            time.sleep(3.3)
            os.kill(procs["slave"].pid, signal.SIGKILL)
            killed_at = time.time()
            assert procs["master"].wait(timeout=60) == 0
        finally:
            for p in procs.values():
                if p.poll() is None:
                    p.kill()
                    p.wait()
    t0 = json.loads((tmp_path / "master.json").read_text())["t0_unix"]
    times: list[float] = []
    for ch in RrdReader(str(tmp_path / "slave.rrd")).stream():
        if ch.entity_path == "/x/slave" and not ch.is_static:
            times += [v / 1e9 for v in ch.to_record_batch().column("sim_time").cast("int64").to_pylist()]
    times.sort()
    last = times[-1]
    lost = (killed_at - t0) - last
    print(f"killed side lost the last {lost * 1e3:.0f} ms of its recording")
    assert 0.0 <= lost < 0.5, lost  # one 200 ms batch, plus one 0.1 s hand-over to the relay
    # and nothing missing before that: a lost batch would leave a 200-tick hole; the
    # overrun policy's skipped ticks leave holes of a few ms at most
    assert max(b - a for a, b in itertools.pairwise(times)) < 0.05
    assert times[0] < 0.01
    # The killed side's trace files and status checkpoint: the same bound, no holes.
    trace = load_side_trace(tmp_path, "slave")
    k_last = int(trace["k"][-1])
    lost_trace = (killed_at - t0) - k_last * 1e-3
    print(f"killed side lost the last {lost_trace * 1e3:.0f} ms of its trace file")
    assert 0.0 <= lost_trace < 0.3, lost_trace  # one batch of 200 ticks, plus the kill's own latency
    # from the start (within 10 ms, as the recording: the overrun policy skips a late first tick
    # as it skips any; seen once here, k = 1), with no hole
    assert trace["k"][0] < 10 and np.diff(trace["k"]).max() < 50 and len(trace["rx_seq"]) > 2000, trace["k"][:3]
    status = json.loads((tmp_path / "slave.status.json").read_text())
    # built after the tick's record is committed: every tick it counts is published and recorded
    assert k_last - 1100 <= status["ticks"] <= k_last + 1 and status["published"] == status["ticks"]
    assert not (tmp_path / "slave.json").exists()  # a SIGKILL writes no final stats: the checkpoint is all
