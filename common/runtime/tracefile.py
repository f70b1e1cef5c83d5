"""Append-only trace files: what a killed process loses is at most its last batch.

A process writes each stream (a side's ticks, its received packets, the
channel's per-packet fates) as fixed-width little-endian float64 records
after a one-line JSON header naming the columns. Records are buffered in
memory and handed to the OS every ``batch`` records, so a SIGKILL loses at
most that many (the page cache outlives the process; no fsync is needed
for that), and the process's memory stays bounded however long it runs.
A reader ignores a trailing partial record.

The writes themselves happen on an ``IOThread``: a write or a rename can
block for a second when the disk is busy (ext4 commits the journal, with
every dirty page, on a rename over an existing file), and a 1 kHz loop
must never wait for that. The thread spends its time in system calls,
which release the GIL.
"""

from __future__ import annotations

import json
import os
import queue
import threading
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

MAGIC = "teleop-trace-v1"
PAGE_BYTES = 4096  # a Checkpoint text up to this long is never torn by a SIGKILL


class IOThread:
    """Runs file operations in order on one daemon thread; ``sync`` waits for all submitted."""

    def __init__(self) -> None:
        self._q: queue.SimpleQueue = queue.SimpleQueue()
        self.errors: list[str] = []
        threading.Thread(target=self._serve, name="file-io", daemon=True).start()

    def submit(self, fn: Callable[..., Any], *args: Any) -> None:
        self._q.put((fn, args))

    def sync(self, timeout: float = 30.0) -> bool:
        done = threading.Event()
        self._q.put((done.set, ()))
        return done.wait(timeout)

    def _serve(self) -> None:
        while True:
            fn, args = self._q.get()
            try:
                fn(*args)
            except Exception as err:  # a full disk is reported at the end, never a dead thread
                self.errors.append(f"{getattr(fn, '__qualname__', fn)}: {type(err).__name__}: {err}")


class Checkpoint:
    """A small file rewritten in place once a second: the status a SIGKILL leaves behind.

    Each ``write`` is one ``pwrite`` at offset 0, padded with spaces to the longest
    text written so far, so the file never shrinks (a JSON reader ignores the
    trailing blanks). Not ``stats.write_json``'s temporary file and rename: on
    ext4 a rename over an existing file (as a truncation to zero) makes the kernel
    allocate and write out the new file's data at once (``auto_da_alloc``), and
    on a non-preemptible kernel (``PREEMPT_NONE``) that write held off the
    1 kHz loops a few milliseconds later, every second (measured: 5-7 of the 7-11
    skipped periods of a 30 s run fell in the 15 ticks after a status; none with
    the file left out). Overwriting blocks already allocated starts no such write.
    A text within one page (PAGE_BYTES; a status is ~0.8 kB, and ``publish_status``
    keeps it within one) is written whole even when the process is killed
    meanwhile: the kernel checks for a fatal signal between pages, not within one.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self._fd: int | None = None
        self._size = 0

    def write(self, text: str) -> None:
        data = text.encode("utf-8")
        if self._fd is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        if len(data) < self._size:
            data += b" " * (self._size - len(data))
        n = os.pwrite(self._fd, data, 0)
        if n != len(data):
            raise OSError(f"{self.path}: short write ({n} of {len(data)} bytes)")
        self._size = len(data)

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


class TraceWriter:
    """One stream of records with the given columns (each column one float64).

    Records are rows of a preallocated (batch, columns) array: ``append`` copies
    one in, or a caller writes ``slot()`` (the next row, a view) in place and
    calls ``commit``. A full batch goes to the OS, and to ``on_batch`` (a copy of
    its rows, (n, columns)) if given: the live Rerun layer takes the same rows.
    """

    def __init__(
        self,
        path: Path,
        columns: Sequence[str],
        batch: int = 200,
        io: IOThread | None = None,
        on_batch: Callable[[np.ndarray], None] | None = None,
    ) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self.io = io
        self.columns = tuple(columns)
        self.batch = batch
        self.on_batch = on_batch
        self.records = 0
        self.written = 0  # records handed to the OS
        self._rows = np.zeros((batch, len(self.columns)), dtype="<f8")
        self._pending = 0
        self._f = path.open("wb")
        header = json.dumps({"format": MAGIC, "columns": list(self.columns)})
        self._f.write(header.encode() + b"\n")
        self._f.flush()

    def append(self, values: Sequence[float]) -> None:
        """One record (as many values as columns); a full batch goes to the OS."""
        self._rows[self._pending] = values
        self.commit()

    def slot(self) -> np.ndarray:
        """The next record's row (columns,), to be written in place, then ``commit``."""
        return self._rows[self._pending]

    def commit(self) -> None:
        """The row of ``slot`` is a record now; a full batch goes to the OS."""
        self.records += 1
        self._pending += 1
        if self._pending >= self.batch:
            self.flush()

    def flush(self) -> None:
        """Hand the buffered records to the OS (on the IO thread if there is one)."""
        if self._pending and not self._f.closed:
            block = self._rows[: self._pending].copy()
            if self.io is None:
                self._write(block)
            else:
                self.io.submit(self._write, block)
            self.written += self._pending
            self._pending = 0
            if self.on_batch is not None:
                self.on_batch(block)

    def _write(self, block: np.ndarray) -> None:
        self._f.write(block.data)
        self._f.flush()

    def sync(self) -> None:
        """Flush and wait until the IO thread has written everything (before reading the file back)."""
        self.flush()
        if self.io is not None and not self.io.sync():
            self.io.errors.append(f"{self.path.name}: the IO thread did not finish writing within 30 s")

    def close(self) -> None:
        self.sync()
        self._f.close()


def read_trace(path: Path) -> dict[str, np.ndarray]:
    """Column name -> read-only array (a view into a memory map) of every complete record.

    Raises ValueError for a file that is not a trace (no or a foreign header).
    """
    with path.open("rb") as f:
        head = f.readline()
    try:
        meta = json.loads(head)
    except ValueError:
        raise ValueError(f"{path}: not a teleop trace file (unreadable header)") from None
    if not isinstance(meta, dict) or meta.get("format") != MAGIC:
        raise ValueError(f"{path}: not a teleop trace file (header {head[:60]!r})")
    columns = meta["columns"]
    n = (path.stat().st_size - len(head)) // (8 * len(columns))
    if n == 0:
        return {c: np.empty(0) for c in columns}
    a = np.memmap(path, dtype="<f8", mode="r", offset=len(head), shape=(n, len(columns)))
    return {c: a[:, i] for i, c in enumerate(columns)}


def trace_path(out: Path, name: str, stream: str) -> Path:
    """``OUT/<name>.<stream>.trace``: where a process's stream lives."""
    return out / f"{name}.{stream}.trace"
