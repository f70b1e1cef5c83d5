"""Two hosts: master and channel in one network namespace, slave in another, over a veth pair."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import uuid
from pathlib import Path

import pytest

pytestmark = pytest.mark.live
ROOT = Path(__file__).resolve().parents[1]


def _ip(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True)


@pytest.fixture
def two_hosts():
    if os.geteuid() != 0 or shutil.which("ip") is None:
        pytest.skip("network namespaces need root and iproute2's ip")
    tag = uuid.uuid4().hex[:6]
    a, b = f"tlA{tag}", f"tlB{tag}"
    net = 10 + int(tag[:2], 16) % 200
    addr_a, addr_b = f"10.77.{net}.1", f"10.77.{net}.2"
    if _ip("netns", "add", a).returncode != 0:
        pytest.skip("cannot create network namespaces here (ip netns add failed)")
    try:
        _ip("netns", "add", b)
        steps = [
            ("link", "add", f"va{tag}", "type", "veth", "peer", "name", f"vb{tag}"),
            ("link", "set", f"va{tag}", "netns", a),
            ("link", "set", f"vb{tag}", "netns", b),
            ("-n", a, "addr", "add", f"{addr_a}/24", "dev", f"va{tag}"),
            ("-n", b, "addr", "add", f"{addr_b}/24", "dev", f"vb{tag}"),
            ("-n", a, "link", "set", f"va{tag}", "up"),
            ("-n", b, "link", "set", f"vb{tag}", "up"),
            ("-n", a, "link", "set", "lo", "up"),
            ("-n", b, "link", "set", "lo", "up"),
        ]
        for s in steps:
            r = _ip(*s)
            if r.returncode != 0:
                pytest.skip(f"cannot build the veth pair here: ip {' '.join(s)}: {r.stderr.strip()}")
        yield a, b, addr_a
    finally:
        _ip("netns", "del", a)
        _ip("netns", "del", b)


def test_master_and_channel_on_one_host_slave_on_another(two_hosts, tmp_path: Path) -> None:
    ns_a, ns_b, addr = two_hosts
    run = f"two-{uuid.uuid4().hex[:6]}"
    endpoint = f"tcp/{addr}:7447"
    common = ["--run-id", run, "--duration", "5", "--out", str(tmp_path), "--no-multicast-scouting", "--no-rerun"]

    def start(ns: str, name: str, *extra: str) -> subprocess.Popen:
        with (tmp_path / f"{name}.log").open("w") as log:  # the child keeps its own copy of the descriptor
            return subprocess.Popen(["ip", "netns", "exec", ns, sys.executable, "-m", name, *extra, *common],
                                    cwd=ROOT, stdout=subprocess.DEVNULL, stderr=log)  # fmt: skip

    ch = start(ns_a, "channel", "--listen", endpoint, "--mode", "router")
    sl = start(ns_b, "slave", "--connect", endpoint, "--mode", "client")
    ma = start(ns_a, "master", "--connect", endpoint, "--mode", "client")
    try:
        for p in (ma, sl, ch):
            assert p.wait(timeout=90) == 0, (tmp_path / "slave.log").read_text()[-2000:]
    finally:
        for p in (ma, sl, ch):
            if p.poll() is None:
                p.kill()
    slave = json.loads((tmp_path / "slave.json").read_text())
    master = json.loads((tmp_path / "master.json").read_text())
    assert slave["packets"]["accepted"] > 200 and master["packets"]["accepted"] > 200
    assert abs(slave["clock_offset_s"]) < 0.01  # one machine: the NTP-style exchange finds ~0 offset
    assert 0.09 < slave["one_way_delay_s"]["mean"] < 0.11
    assert slave["t0_unix"] == master["t0_unix"]


def test_router_alternative_all_three_as_clients(tmp_path: Path) -> None:
    """A separate Zenoh router; channel, slave and master all connect to it as clients."""
    from teleop.live.supervisor import free_port, wait_port

    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    router = subprocess.Popen([sys.executable, "-m", "teleop", "router", "--listen", endpoint,
                               "--no-multicast-scouting"], cwd=ROOT, stderr=subprocess.DEVNULL)  # fmt: skip
    procs = []
    try:
        assert wait_port(port, 30, router)
        common = ["--run-id", "via-router", "--duration", "4", "--out", str(tmp_path), "--no-multicast-scouting",
                  "--no-rerun", "--mode", "client", "--connect", endpoint]  # fmt: skip
        for name in ("channel", "slave", "master"):
            with (tmp_path / f"{name}.log").open("w") as log:
                procs.append(subprocess.Popen([sys.executable, "-m", name, *common], cwd=ROOT, stderr=log))
        for p in procs:
            assert p.wait(timeout=90) == 0
    finally:
        for p in (*procs, router):
            if p.poll() is None:
                p.terminate()
                p.wait(timeout=10)
    assert router.returncode == 0
    slave = json.loads((tmp_path / "slave.json").read_text())
    assert slave["packets"]["accepted"] > 200
    assert 0.09 < slave["one_way_delay_s"]["mean"] < 0.11
