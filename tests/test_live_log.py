"""The live Rerun layer: a real-time process hands its rows to a relay process, which writes the .rrd."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from tests.test_sim import _read_scalars

ROOT = Path(__file__).resolve().parents[1]
LAYOUT = [("/x/slave", 0, 2, ["x", "y"]), ("/timing/late", 2, 1, ["late"])]


def _alive(pid: int) -> bool:
    """Running (an exited orphan may linger as a zombie until its new parent reaps it)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (FileNotFoundError, IndexError):
        return False


def _run(code: str, timeout: float = 120) -> subprocess.CompletedProcess:
    r = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], cwd=ROOT, capture_output=True, text=True,
                       timeout=timeout)  # fmt: skip
    assert r.returncode == 0, r.stderr
    return r


@pytest.mark.skipif(os.geteuid() != 0, reason="SCHED_FIFO needs root")
@pytest.mark.filterwarnings("ignore:RRD file has no footer")
def test_the_relay_writes_every_row_and_the_process_never_loads_rerun(tmp_path: Path) -> None:
    from rerun.chunk import RrdReader

    rrd = tmp_path / "slave.rrd"
    r = _run(f"""
        import sys, os, time
        import numpy as np
        from pathlib import Path
        from common.runtime.live_log import LiveLog
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(5))  # as a real-time side runs
        log = LiveLog("slave", "relaytest", Path({str(rrd)!r}), None, period=0.05)
        log.table("side", {LAYOUT!r})
        log.static_strip("/arms/path", [(0.5, -1.0), (0.6, -1.1)], (220, 40, 40), 0.004)
        for b in range(10):  # ten trace batches of 200 rows: k, x, y, lateness
            k = np.arange(200 * b, 200 * (b + 1))
            block = np.column_stack([np.sin(k * 1e-3), np.cos(k * 1e-3), k % 7])
            log.rows("side", k * 1e-3, block)
            log.strip("/arms/slave", b * 0.2, [[0.0, 0.0], [0.5, -0.5], [1.0, -1.0]])
        log.event(1.0, "watchdog tripped", "WARN")
        for _ in range(100):  # it starts as a copy of us; it drops to normal priority itself
            policy = os.sched_getscheduler(log._child.pid)
            if policy == os.SCHED_OTHER:
                break
            time.sleep(0.1)
        log.close()
        print(policy == os.SCHED_OTHER, "rerun" in sys.modules, log.dropped)
    """)
    relay_other, loaded, dropped = r.stdout.split()
    assert relay_other == "True"  # the relay does not keep the side's SCHED_FIFO
    assert loaded == "False" and dropped == "0"
    k = np.arange(2000)
    assert np.array_equal(_read_scalars(rrd, "/x/slave"), np.column_stack([np.sin(k * 1e-3), np.cos(k * 1e-3)]))
    assert np.array_equal(_read_scalars(rrd, "/timing/late"), (k % 7).astype(float)[:, None])
    entities: dict[str, int] = {}
    texts = []
    for ch in RrdReader(str(rrd)).stream():
        entities[ch.entity_path] = entities.get(ch.entity_path, 0) + ch.to_record_batch().num_rows
        if ch.entity_path == "/slave/events" and not ch.is_static:
            rb = ch.to_record_batch()
            texts += rb.column(next(c for c in rb.schema.names if c.endswith("TextLog:text"))).to_pylist()
    assert entities["/arms/slave"] == 10 and entities["/arms/path"] == 1
    assert [t[0] if isinstance(t, list) else t for t in texts] == ["watchdog tripped"]


def test_a_dead_relay_is_reported_and_counted_and_the_loop_goes_on(tmp_path: Path) -> None:
    r = _run(f"""
        import os, signal, time
        import numpy as np
        from pathlib import Path
        from common.runtime.live_log import LiveLog
        log = LiveLog("master", "relaytest", Path({str(tmp_path / "m.rrd")!r}), None, period=0.02)
        log.table("side", {LAYOUT!r})
        os.kill(log._child.pid, signal.SIGKILL)
        log._child.wait()
        t0 = time.perf_counter()
        worst = 0.0
        for b in range(200):
            s = time.perf_counter()
            log.rows("side", np.zeros(200), np.zeros((200, 3)))
            worst = max(worst, time.perf_counter() - s)
            time.sleep(0.002)
        log.close()
        print(log.relay_error is not None, log.dropped, f"{{worst * 1e3:.3f}}")
    """)
    reported, dropped, worst_ms = r.stdout.split()
    assert reported == "True" and "Rerun relay gone" in r.stderr
    assert int(dropped) > 100  # everything after the relay died is counted, none of it queued forever
    assert float(worst_ms) < 50  # and handing rows over never waited on the dead relay


@pytest.mark.filterwarnings("ignore:RRD file has no footer")
def test_a_sigkilled_process_keeps_what_it_handed_over(tmp_path: Path) -> None:
    """The relay outlives its killed parent and finishes the file with every row it was given."""
    rrd = tmp_path / "s.rrd"
    code = textwrap.dedent(f"""
        import time
        import numpy as np
        from pathlib import Path
        from common.runtime.live_log import LiveLog
        log = LiveLog("slave", "relaytest", Path({str(rrd)!r}), None, period=0.02)
        log.table("side", {LAYOUT!r})
        k = np.arange(1000)
        log.rows("side", k * 1e-3, np.column_stack([k, -k, k]).astype(float))
        time.sleep(0.5)  # several periods: the rows are with the relay now
        print(log._child.pid, flush=True)
        time.sleep(60)
    """)
    p = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, stdout=subprocess.PIPE, text=True)
    relay = int(p.stdout.readline())
    os.kill(p.pid, signal.SIGKILL)
    p.wait()
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and _alive(relay):  # it sees end of file, finishes and exits
        time.sleep(0.1)
    if _alive(relay):
        pytest.fail("the relay did not exit after its parent was killed")
    got = _read_scalars(rrd, "/x/slave")
    assert np.array_equal(got, np.column_stack([np.arange(1000), -np.arange(1000)]).astype(float))


@pytest.mark.slow
def test_a_stuck_relay_costs_bounded_memory_and_close_does_not_hang(tmp_path: Path) -> None:
    """SIGSTOP the relay: the pipe fills, the backlog limit drops (and counts) what exceeds it,
    handing rows over stays quick, and ``close`` ends the relay after its timeout."""
    r = _run(f"""
        import os, signal, time
        import numpy as np
        from pathlib import Path
        from common.runtime import live_log
        from common.runtime.live_log import LiveLog
        live_log.BACKLOG_BYTES = 8 << 20
        log = LiveLog("slave", "relaytest", Path({str(tmp_path / "s.rrd")!r}), None, period=0.02)
        log.table("side", {LAYOUT!r})
        time.sleep(3)  # the relay is up and reading
        os.kill(log._child.pid, signal.SIGSTOP)
        worst = 0.0
        for b in range(400):  # 400 blocks of 100 kB: 40 MB, against a 1 MB pipe and an 8 MB backlog
            s = time.perf_counter()
            log.rows("side", np.zeros(4000), np.zeros((4000, 3)))
            worst = max(worst, time.perf_counter() - s)
            time.sleep(0.001)
        stalled = log.dropped
        t = time.perf_counter()
        log.close(timeout=1.0)
        print(stalled, log.dropped, f"{{worst * 1e3:.3f}}", f"{{time.perf_counter() - t:.1f}}")
    """)
    stalled, dropped, worst_ms, close_s = r.stdout.split()
    kept = 400 - int(stalled)  # blocks held back or in the pipe while the relay was stopped
    assert 40 <= kept <= (8 << 20) // 128_000 + (1 << 20) // 128_000 + 2, kept  # the backlog's 8 MB + the pipe
    assert int(dropped) >= int(stalled)  # and what the killed relay never got is counted too
    assert float(worst_ms) < 50
    assert float(close_s) < 10  # the join's timeout, the kill, the second join: not forever
