"""A secured run: strangers cannot connect, and a connected identity cannot command the slave."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import zenoh

from common.net.codec import KIND_MASTER, StateMsg, encode, run_tag
from teleop.live.secure import generate

pytestmark = pytest.mark.live
ROOT = Path(__file__).resolve().parents[1]


def _client(endpoint: str, conf: dict | None = None, file: Path | None = None) -> zenoh.Config:
    c = zenoh.Config.from_file(str(file)) if file else zenoh.Config.from_json5(json.dumps(conf or {}))
    c.insert_json5("mode", '"client"')
    c.insert_json5("connect/endpoints", json.dumps([endpoint]))
    c.insert_json5("scouting/multicast/enabled", "false")
    return c


@pytest.fixture(scope="module")
def keys(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("keys")
    generate(d, [])
    return d


def test_generated_files_are_private_and_complete(keys: Path) -> None:
    for n in ("channel", "master", "slave", "operator"):
        assert (keys / f"{n}.json5").stat().st_mode & 0o077 == 0
        assert (keys / f"{n}.key").stat().st_mode & 0o077 == 0
    acl = json.loads((keys / "channel.json5").read_text())["access_control"]
    assert acl["enabled"] and acl["default_permission"] == "deny"


def test_strangers_cannot_drive_the_slave_while_the_secured_run_goes_on(keys: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    other = tmp_path / "other"
    generate(other, [])  # before the run: on a slow host its keys took seconds of the run's time
    # 20 s: on a 2-core host the run's real-time processes leave this one a fraction of the CPU
    proc = subprocess.Popen([sys.executable, "-m", "teleop", "run", "--secure", str(keys), "--duration", "20",
                             "--rerun", "off", "--out", str(out)], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        line = proc.stdout.readline()
        connected = time.monotonic()
        assert "connected at tls/localhost:" in line, line + (proc.stderr.read() if proc.poll() is not None else "")
        info = json.loads((out / "session.json").read_text())
        endpoint, run = info["zenoh_endpoint"], info["run_id"]
        # 1. no certificate at all: the TLS handshake fails, no session
        with pytest.raises(zenoh.ZError):
            zenoh.open(
                _client(endpoint, {"transport": {"link": {"tls": {"root_ca_certificate": str(keys / "ca.pem")}}}})
            )
        # 2. a certificate from another CA: refused as well
        with pytest.raises(zenoh.ZError):
            zenoh.open(_client(endpoint, file=other / "master.json5"))
        # 3. a valid identity (the operator) that is not allowed to put: its commands never arrive
        z = (0.0, 0.0)
        s = zenoh.open(_client(endpoint, file=keys / "operator.json5"))
        try:
            pub = s.declare_publisher(f"teleop/{run}/m2s/delayed")
            raw = s.declare_publisher(f"teleop/{run}/m2s/raw")
            for k in range(300):
                fake = encode(StateMsg(KIND_MASTER, 5000 + k, (5000 + k) * 1e-3, (0.0, 0.0), z, (1.9, 0.0), (5.0, 0.0),
                                       z, z, z, run_tag(run)))  # fmt: skip
                pub.put(fake)
                raw.put(fake)
                time.sleep(0.002)
            assert proc.poll() is None, "the run ended before the stranger was done"
            replies = list(s.get(f"teleop/{run}/origin", timeout=5.0))  # observing is allowed
            assert any(r.ok is not None for r in replies)
        finally:
            s.close()
        time.sleep(max(0.0, connected + 6.0 - time.monotonic()))  # enough of a run to account for
        proc.send_signal(signal.SIGTERM)  # a clean stop: every file written, exit 0
        proc.communicate(timeout=90)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0
    doc = json.loads((out / "run.json").read_text())
    assert doc["ok"] is True
    acc = doc["accounting"]["m2s"]
    # the slave received exactly what the channel delivered: not one of the 600 forged packets
    assert acc["unaccounted"] == {"channel": 0, "channel_to_receiver": 0, "receiver": 0}
    # nor did the 300 forged raw packets reach the channel (that would make this negative); the
    # stop leaves at most the packet or two the master was sending as the channel closed
    assert 0 <= acc["lost_before_channel"] <= 2, acc
    assert doc["processes"]["slave"]["packets"]["accepted"] > 500


def test_secure_run_refuses_an_incomplete_folder(tmp_path: Path) -> None:
    cmd = [sys.executable, "-m", "teleop", "run", "--secure", str(tmp_path), "--rerun", "off", "--out", str(tmp_path)]
    r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "teleop secure" in r.stderr
