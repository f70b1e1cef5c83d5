"""The shells' timing parts on the real clock: pacing, release scheduling, origin exchange."""

from __future__ import annotations

import json
import threading
import time

import numpy as np
import pytest
import zenoh

from channel.scheduler import ReleaseLoop
from common.runtime import origin
from common.runtime.clock import Recent, RunClock, Ticker
from common.runtime.stats import summary


def test_ticks_are_due_on_absolute_deadlines_without_drift() -> None:
    clock = RunClock(time.time() + 0.02)
    ticker = Ticker(clock, 0.001, spin_s=100e-6)
    k0 = ticker.first_tick()
    wakes = []
    for k in range(k0, k0 + 500):
        ticker.wait(k)
        wakes.append(clock.now() - k * 0.001)
        time.sleep(0.0003)  # some work
        ticker.done(k)
    # every wake is at or after its own deadline k*dt, never drifting later on average
    assert min(wakes) >= 0.0
    assert np.median(wakes[-100:]) < 0.0005
    assert len(ticker.stats.lateness_us) == 500


def test_an_overrun_skips_missed_periods_instead_of_bursting() -> None:
    clock = RunClock(time.time() + 0.01)
    ticker = Ticker(clock, 0.001, spin_s=0.0)
    k = ticker.first_tick()
    ticker.wait(k)
    time.sleep(0.0045)  # a 4.5 ms stall inside tick k
    ticker.done(k)
    late, missed = ticker.wait(k + 1)
    assert ticker.stats.overruns == 1
    assert missed >= 3 and late >= 0.003  # the caller is told how many periods to hold the plant through
    assert ticker.stats.skipped == missed


def _run_loop(loop: ReleaseLoop, seconds: float) -> None:
    end = time.monotonic() + seconds
    loop.run(lambda: time.monotonic() > end, max_wait=0.01)


def test_release_loop_publishes_in_due_order_on_time() -> None:
    t0 = time.monotonic()
    now = lambda: time.monotonic() - t0  # noqa: E731
    delays = {b"a": 0.05, b"b": 0.01, b"c": 0.03, b"d": None}  # d is lost
    out: list[tuple[bytes, float]] = []

    def fate(direction: str, arrival: float, data: bytes) -> list[tuple[float, bytes]]:
        d = delays[data]
        return [] if d is None else [(arrival + d, data)]

    errs: list[float] = []
    loop = ReleaseLoop(
        now, fate, lambda d, data: out.append((data, now())), on_release=lambda d, due, e: errs.append(e)
    )
    th = threading.Thread(target=_run_loop, args=(loop, 0.3))
    th.start()
    for p in (b"a", b"b", b"c", b"d"):
        loop.offer("m2s", p)
    th.join()
    assert [p for p, _ in out] == [b"b", b"c", b"a"]
    assert len(errs) == 3 and max(errs) < 0.005 and min(errs) >= 0.0
    assert loop.in_flight == 0 and loop.released["m2s"] == 3


def test_release_loop_survives_a_failing_publisher() -> None:
    t0 = time.monotonic()

    def boom(d: str, data: bytes) -> None:
        raise RuntimeError("session closed")

    loop = ReleaseLoop(lambda: time.monotonic() - t0, lambda d, a, p: [(a + 0.001, p)], boom)
    th = threading.Thread(target=_run_loop, args=(loop, 0.1))
    th.start()
    loop.offer("s2m", b"x")
    th.join()
    assert loop.publish_errors == 1


def _session(port: int, role: str) -> zenoh.Session:
    conf = {"mode": "peer", "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
            role: {"endpoints": [f"tcp/127.0.0.1:{port}"]}}  # fmt: skip
    return zenoh.open(zenoh.Config.from_json5(json.dumps(conf)))


@pytest.fixture
def two_sessions():
    from teleop.live.supervisor import free_port

    port = free_port()
    a = _session(port, "listen")
    b = _session(port, "connect")
    time.sleep(1.0)
    yield a, b
    b.close()
    a.close()


def test_origin_is_fetched_with_a_small_clock_offset_once_set(two_sessions) -> None:
    a, b = two_sessions
    value: list[float | None] = [None]
    q = origin.serve(a, "r1", lambda: value[0])
    threading.Timer(0.3, lambda: value.__setitem__(0, 1234.5)).start()  # set while the side polls
    t0, offset, rtt = origin.fetch(b, "r1", threading.Event(), timeout_s=10)
    assert t0 == 1234.5
    assert abs(offset) < 0.005 and 0 < rtt < 0.1
    q.undeclare()


def test_origin_fetch_times_out_clearly_without_a_channel(two_sessions) -> None:
    _, b = two_sessions
    with pytest.raises(TimeoutError, match="no channel served an origin"):
        origin.fetch(b, "nobody", threading.Event(), timeout_s=1.5)


def test_recent_keeps_the_last_n_values_oldest_first() -> None:
    r = Recent(5)
    assert len(r) == 0 and r.values().size == 0
    for v in range(3):
        r.append(float(v))
    assert len(r) == 3 and r.values().tolist() == [0.0, 1.0, 2.0]
    for v in range(3, 12):
        r.append(float(v))
    assert len(r) == 5 and r.values().tolist() == [7.0, 8.0, 9.0, 10.0, 11.0]
    got = r.values()
    got[0] = -1.0  # a copy: the status's summary cannot disturb the ring
    assert r.values()[0] == 7.0


def test_summary_orders_its_percentiles() -> None:
    s = summary(np.random.default_rng(3).normal(size=101))
    assert s["count"] == 101 and s["p50"] <= s["p99"] <= s["max"]


def test_a_status_is_kept_within_one_page_on_its_topic_and_in_its_checkpoint(two_sessions, tmp_path) -> None:
    """Twenty long events would make a status span pages, which a SIGKILL could tear: the
    oldest are left out, the same text goes on the topic and into the file."""
    from common.runtime.process import publish_status
    from common.runtime.tracefile import PAGE_BYTES, Checkpoint, IOThread

    a, b = two_sessions
    got: list[str] = []
    sub = b.declare_subscriber("teleop/r1/status/slave", lambda s: got.append(s.payload.to_string()))
    time.sleep(0.5)
    events = [{"t": float(i), "level": "WARN", "text": f"event {i}: " + "x" * 400} for i in range(20)]
    io, checkpoint = IOThread(), Checkpoint(tmp_path / "slave.status.json")
    publish_status(a.declare_publisher("teleop/r1/status/slave"), io, checkpoint, {"ticks": 7, "events": events})
    io.sync()
    deadline = time.monotonic() + 5
    while not got and time.monotonic() < deadline:
        time.sleep(0.05)
    sub.undeclare()
    assert got and len(got[0]) <= PAGE_BYTES
    doc = json.loads(got[0])
    assert doc["ticks"] == 7 and 0 < len(doc["events"]) < 20
    assert doc["events"] == events[-len(doc["events"]) :]  # the newest kept, in order
    assert json.loads((tmp_path / "slave.status.json").read_text()) == doc
