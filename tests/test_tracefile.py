"""Trace files: what is read back is what was appended, whole records only, foreign files refused."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from common.runtime.tracefile import Checkpoint, IOThread, TraceWriter, read_trace

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("threaded", [False, True])
def test_records_round_trip_in_batches(tmp_path: Path, threaded: bool) -> None:
    io = IOThread() if threaded else None
    w = TraceWriter(tmp_path / "a.trace", ("k", "x"), batch=10, io=io)
    for k in range(25):
        w.append((k, 0.5 * k))
    if io is not None:
        io.sync()
    assert len(read_trace(w.path)["k"]) == 20  # two full batches are on disk, the third is buffered
    w.close()
    t = read_trace(w.path)
    assert np.array_equal(t["k"], np.arange(25.0)) and np.array_equal(t["x"], 0.5 * np.arange(25))


def test_rows_written_in_place_reach_the_file_and_the_batch_listener(tmp_path: Path) -> None:
    batches: list[np.ndarray] = []
    w = TraceWriter(tmp_path / "a.trace", ("k", "x", "y"), batch=4, io=IOThread(), on_batch=batches.append)
    for k in range(10):
        row = w.slot()
        row[0], row[1:] = k, (k * 0.5, -k)
        w.commit()
    assert [len(b) for b in batches] == [4, 4]  # the listener gets each full batch, a copy of its rows
    w.close()
    assert [len(b) for b in batches] == [4, 4, 2]
    t = read_trace(w.path)
    assert np.array_equal(np.concatenate(batches), np.column_stack([t["k"], t["x"], t["y"]]))
    assert np.array_equal(t["y"], -np.arange(10.0))


def test_a_partial_last_record_is_ignored_and_a_foreign_file_refused(tmp_path: Path) -> None:
    w = TraceWriter(tmp_path / "a.trace", ("a", "b", "c"))
    w.append((1.0, 2.0, 3.0))
    w.close()
    with w.path.open("ab") as f:
        f.write(b"\x00" * 13)  # a record cut by a kill
    assert read_trace(w.path)["c"].tolist() == [3.0]
    (tmp_path / "b.trace").write_bytes(b'{"format": "other"}\n' + b"\x00" * 64)
    with pytest.raises(ValueError, match="not a teleop trace"):
        read_trace(tmp_path / "b.trace")
    (tmp_path / "c.trace").write_bytes(b"\xff\xfe garbage")
    with pytest.raises(ValueError, match="not a teleop trace"):
        read_trace(tmp_path / "c.trace")


def test_a_sigkilled_writer_loses_at_most_one_batch(tmp_path: Path) -> None:
    path = tmp_path / "k.trace"
    code = textwrap.dedent(f"""
        import os, signal, sys, time
        from pathlib import Path
        from common.runtime.tracefile import IOThread, TraceWriter
        w = TraceWriter(Path({str(path)!r}), ("k",), batch=100, io=IOThread())
        for k in range(1050):
            w.append((k,))
        w.io.sync()
        print("written", flush=True)
        time.sleep(60)
    """)
    p = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "written"
    os.kill(p.pid, signal.SIGKILL)
    p.wait()
    k = read_trace(path)["k"]
    assert k.tolist() == list(range(1000))  # the 50 records of the unfinished batch are the loss


def test_a_checkpoint_is_rewritten_in_place_and_always_reads_as_the_last_text(tmp_path: Path) -> None:
    path = tmp_path / "side.status.json"
    path.write_text(json.dumps({"old": "a leftover of an earlier run, longer than what follows" * 5}))
    c = Checkpoint(path)
    c.write(json.dumps({"ticks": 1000, "events": ["a", "b"]}))
    inode = path.stat().st_ino
    assert json.loads(path.read_text()) == {"ticks": 1000, "events": ["a", "b"]}  # the leftover is gone
    long_size = path.stat().st_size
    c.write(json.dumps({"ticks": 2000}))  # shorter: padded, the file never shrinks
    assert json.loads(path.read_text()) == {"ticks": 2000}
    assert path.stat().st_size == long_size
    c.write(json.dumps({"ticks": 3000, "events": ["a much longer list of events"] * 4}))
    assert json.loads(path.read_text())["ticks"] == 3000
    assert path.stat().st_ino == inode  # rewritten, never replaced by a rename
    assert not list(tmp_path.glob("*.tmp"))
    c.close()
    c.close()  # idempotent, as at every exit path


def test_a_sigkilled_checkpoint_writer_leaves_a_whole_status(tmp_path: Path) -> None:
    """Killed while it rewrites the file as fast as it can: the file holds one whole text."""
    path = tmp_path / "side.status.json"
    code = textwrap.dedent(f"""
        import json
        from pathlib import Path
        from common.runtime.tracefile import Checkpoint
        c = Checkpoint(Path({str(path)!r}))
        k = 0
        while True:
            c.write(json.dumps({{"k": k, "events": ["x" * (k * 37 % 4000)]}}))  # up to one page
            if k == 1000:
                print("writing", flush=True)
            k += 1
    """)
    p = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "writing"
    os.kill(p.pid, signal.SIGKILL)
    p.wait()
    doc = json.loads(path.read_text())
    assert doc["k"] > 1000 and doc["events"] == ["x" * (doc["k"] * 37 % 4000)]
