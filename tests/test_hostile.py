"""Hostile and broken packets thrown at a live slave: rejected, counted, never fatal."""

from __future__ import annotations

import json
import signal
import struct
import subprocess
import sys
import threading
import time
import zlib
from pathlib import Path

import pytest
import zenoh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from common.net.codec import KIND_MASTER, KIND_SLAVE, StateMsg, encode, run_tag

pytestmark = pytest.mark.live
ROOT = Path(__file__).resolve().parents[1]


class LiveRun:
    """A ``teleop run`` in the background, with a client session next to it."""

    def __init__(self, out: Path) -> None:
        self.out = out
        self.proc = subprocess.Popen([sys.executable, "-m", "teleop", "run", "--duration", "90", "--rerun", "off",
                                      "--out", str(out)], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True)  # fmt: skip
        line = self.proc.stdout.readline()
        assert "connected" in line, line
        info = json.loads((out / "session.json").read_text())
        self.run_id, self.tag = info["run_id"], run_tag(info["run_id"])
        cfg = zenoh.Config()
        cfg.insert_json5("mode", '"client"')
        cfg.insert_json5("connect/endpoints", json.dumps([info["zenoh_endpoint"]]))
        cfg.insert_json5("scouting/multicast/enabled", "false")
        self.session = zenoh.open(cfg)
        self.pub = self.session.declare_publisher(f"teleop/{self.run_id}/m2s/delayed")
        self.status: dict = {}
        self.lock = threading.Lock()
        self.sub = self.session.declare_subscriber(f"teleop/{self.run_id}/status/slave", self._on_status)
        time.sleep(2.5)

    def _on_status(self, sample: zenoh.Sample) -> None:
        with self.lock:
            self.status = json.loads(sample.payload.to_bytes())

    def rx(self) -> dict:
        with self.lock:
            return dict(self.status.get("rx", {}))

    def wait_for_status(self, after: float) -> dict:
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            with self.lock:
                if self.status.get("t", -1) > after:
                    return dict(self.status["rx"])
            time.sleep(0.05)
        raise AssertionError("no status from the slave")

    def stop(self) -> dict:
        self.sub.undeclare()
        self.session.close()
        self.proc.send_signal(signal.SIGTERM)
        self.proc.communicate(timeout=60)
        return json.loads((self.out / "run.json").read_text())


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory):
    run = LiveRun(tmp_path_factory.mktemp("hostile"))
    yield run
    if run.proc.poll() is None:
        run.proc.kill()


def _msg(tag: int, seq: int, t: float, kind: int = KIND_MASTER) -> StateMsg:
    z = (0.0, 0.0)
    return StateMsg(kind, seq, t, (1.0, 1.0), z, (0.0, 1.7), z, z, z, z, tag)


def _recrc(b: bytes) -> bytes:
    return b[:-4] + struct.pack("<I", zlib.crc32(b[:-4]))


@settings(max_examples=3, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.binary(min_size=0, max_size=400), min_size=200, max_size=200))
def test_random_bytes_at_a_live_slave(live: LiveRun, payloads: list[bytes]) -> None:
    before = live.wait_for_status(0.0)
    t_sent = live.status["t"]
    for p in payloads:
        live.pub.put(p)
    after = live.wait_for_status(t_sent + 1.0)
    assert after["received"] - before["received"] >= len(payloads)
    assert sum(after["rejected"].values()) - sum(before["rejected"].values()) >= len(payloads)
    assert after["accepted"] > before["accepted"]  # the genuine packets still get through


def test_targeted_bad_packets_are_rejected_by_reason(live: LiveRun) -> None:
    t = live.wait_for_status(0.0)
    now = live.status["t"]
    good = encode(_msg(live.tag, round(now / 1e-3), now))
    # The receiver looks at a payload only if the packet is its newest (an older one is rejected
    # as stale unread), and the status's ``t`` may lag: the NaN packet is sent 0.5 s ahead,
    # inside the receiver's 1 s max_ahead, so that it is the newest one on any host.
    ahead = now + 0.5
    fresh = encode(_msg(live.tag, round(ahead / 1e-3), ahead))
    bad = {
        "truncated": good[:50],
        "oversized": good + b"\x00" * 10,
        "bad_version": _recrc(good[:2] + b"\x09" + good[3:]),
        "bad_checksum": good[:-1] + bytes([good[-1] ^ 0xFF]),
        "non_finite": _recrc(fresh[:24] + struct.pack("<d", float("nan")) + fresh[32:]),
        "foreign_run": encode(_msg(run_tag("someone-else"), round(now / 1e-3), now)),
        "wrong_kind": encode(_msg(live.tag, round(now / 1e-3), now, kind=KIND_SLAVE)),
        "bad_seq": encode(_msg(live.tag, 2**40, now)),
        "from_future": encode(_msg(live.tag, round((now + 3600) / 1e-3), now + 3600)),
    }
    for p in bad.values():
        for _ in range(5):
            live.pub.put(p)
    after = live.wait_for_status(now + 1.0)
    for reason in bad:
        assert after["rejected"].get(reason, 0) >= t["rejected"].get(reason, 0) + 5, (reason, after["rejected"])
    assert after["accepted"] > t["accepted"]


def test_the_slave_survived_everything(live: LiveRun) -> None:
    doc = live.stop()
    assert live.proc.returncode == 0 and doc["ok"] is True
    slave = doc["processes"]["slave"]
    assert slave["exit_code"] == 0
    assert slave["packets"]["received"] == slave["packets"]["accepted"] + sum(slave["packets"]["rejected"].values())
    assert doc["metrics"]["diverged"] is False
