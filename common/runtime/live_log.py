"""Rerun layer for the live processes: the loop only enqueues; Rerun runs elsewhere.

The 1 kHz loop calls ``rows(table, t, block)`` (a block of trace rows), ``strip``
or ``event``: one ``SimpleQueue.put`` each, ~1 us. Every ``period`` seconds a
thread drains the queue, and a ``Recorder`` turns what it took into one
``send_columns`` per entity (a ``rr.log`` per scalar would cost 30-50 us each
and most of a core).

Where the ``Recorder`` runs is the mode. ``relay`` (the three real-time
processes): in a child process, ``python -m common.runtime.rerun_relay``, which the
draining thread feeds through a pipe (one pickled list per period). The
real-time process then never imports Rerun (~0.9 s of its start-up on the
a slow 2-core host), never runs Rerun's Python in its GIL, and never hosts Rerun's
threads, which would inherit its SCHED_FIFO priority and compete with the loop
for the CPU. The child is not real-time, finishes on end of file, so a SIGKILLed
process loses only what it had not yet handed over (at most one period and one
trace batch), and is given 30 s to finish at ``close``. ``thread`` (the soak
supervisor): in the draining thread itself.

All processes of a run share the application id and the run id as recording
id, so they land in one recording; only the master sends the blueprint and the
recording properties. Every process tees to its own .rrd file (``FileSink``, no
footer, so memory stays flat on long runs) so that nothing is lost when the
viewer is late or absent. A log without a sink does nothing at all.
"""

from __future__ import annotations

import contextlib
import os
import queue
import subprocess
import sys
import threading
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from common.runtime.rerun_frames import Table, send_frame

if TYPE_CHECKING:
    from common.runtime.rerun_relay import Recorder

PIPE_BYTES = 1 << 20  # the relay pipe's buffer: ~2 s of a side's rows, so the child's start-up never blocks
BACKLOG_BYTES = 64 << 20  # queued and not yet handed over: beyond this new items are dropped (counted)
ITEM_BYTES = 200  # what a small item (a row, a strip, an event) is counted as
FRAME_BYTES = 4 << 20  # at most this much per frame: a backlog is pickled a piece at a time, not under one GIL hold


class LiveLog:
    """One process's Rerun stream, fed from the control loop without blocking it."""

    def __init__(
        self, name: str, run_id: str, file: Path | None, grpc_url: str | None, period: float = 0.1,
        mode: str = "relay",
    ) -> None:  # fmt: skip
        if mode not in ("relay", "thread"):
            raise ValueError(f"LiveLog mode must be 'relay' or 'thread', got {mode!r}")
        self.name = name
        self.enabled = file is not None or bool(grpc_url)
        self.dropped = 0  # items not logged: the queue was full, or the relay had gone
        self.relay_error: str | None = None
        self._q: queue.SimpleQueue = queue.SimpleQueue()
        self._backlog = 0  # bytes queued or being handed over (under _lock: several threads log)
        self._lock = threading.Lock()
        self._period = period
        self._stop = threading.Event()
        self._recorder: Recorder | None = None
        self._child: subprocess.Popen | None = None
        if not self.enabled:
            return
        init = {"name": name, "run_id": run_id, "file": None if file is None else str(file), "grpc_url": grpc_url}
        if mode == "thread":
            from common.runtime.rerun_relay import Recorder

            self._recorder = Recorder(**init)
        else:
            self._child = spawn_relay(init)
        self._thread = threading.Thread(target=self._run, name=f"rerun-{name}", daemon=True)
        self._thread.start()

    def _put(self, item: tuple, size: int = ITEM_BYTES) -> None:
        if not self.enabled:
            return
        with self._lock:
            if self._backlog + size > BACKLOG_BYTES or self.relay_error is not None:
                self.dropped += 1  # a stuck or dead relay costs neither memory nor the loop's time
                return
            self._backlog += size
        self._q.put((item, size))

    def table(self, key: str, layout: Table) -> None:
        """Declare a table of scalar rows; its series names are logged once, statically."""
        self._put(("__table__", 0.0, (key, layout)))

    def rows(self, key: str, t: np.ndarray, block: np.ndarray) -> None:
        """Many rows of a table at once: times ``t`` (n,) [s] and ``block`` (n, width)."""
        self._put(("__rows__", 0.0, (key, t, block)), t.nbytes + block.nbytes)

    def strip(self, entity: str, t: float, points: list, color: tuple[int, int, int] = (200, 200, 200)) -> None:
        """A 2-D line strip (an arm) at run time ``t``."""
        self._put(("__strip__", t, (entity, points, color)))

    def event(self, t: float, text: str, level: str = "INFO") -> None:
        self._put(("__event__", t, (text, level)))

    def static_strip(self, entity: str, points: list, color: tuple[int, int, int], radius: float) -> None:
        """A 2-D line strip of task-space points [m] that does not change over the run."""
        self._put(("__static_strip__", 0.0, (entity, [list(map(float, p)) for p in points], color, radius)))

    def send_side_blueprint(self) -> None:
        """The layout of a side's views (only the master sends it: one per recording)."""
        self._put(("__blueprint__", 0.0, None))

    def _take(self) -> tuple[list[tuple], int]:
        """Queued items, up to about FRAME_BYTES of them, and their size."""
        items, size = [], 0
        while size < FRAME_BYTES:
            try:
                item, n = self._q.get_nowait()
            except queue.Empty:
                break
            items.append(item)
            size += n
        return items, size

    def _run(self) -> None:
        done = False
        while not done:
            done = self._stop.wait(self._period)
            while True:
                items, size = self._take()
                if not items:
                    break
                try:
                    self._hand_over(items)
                finally:
                    with self._lock:
                        self._backlog -= size

    def _hand_over(self, items: list[tuple]) -> None:
        if self.relay_error is not None:
            with self._lock:
                self.dropped += len(items)
            return
        try:
            if self._recorder is not None:
                self._recorder.apply(items)
            else:
                send_frame(self._child.stdin, items)
        except Exception as err:  # never the thread: count what is lost, say why
            with self._lock:
                self.dropped += len(items)
                if self._recorder is None and isinstance(err, (OSError, ValueError)):  # the relay died
                    self.relay_error = f"Rerun relay gone ({type(err).__name__}: {err}); logging stops"
            why = self.relay_error or f"{len(items)} items dropped: {type(err).__name__}: {err}"
            print(f"[{self.name}] Rerun: {why}", file=sys.stderr, flush=True)

    def close(self, timeout: float = 30.0) -> None:
        """Hand over everything queued and let the recorder finish its sinks. Safe to call twice."""
        if not self.enabled:
            return
        self.enabled = False
        self._stop.set()
        self._thread.join(timeout=timeout)
        if self._recorder is not None:
            self._recorder.close()
        if self._child is not None:
            if self._thread.is_alive():  # stuck writing to a relay that does not read: end it
                self._child.kill()
                self._thread.join(timeout=timeout)
            with contextlib.suppress(OSError):
                self._child.stdin.close()
            try:
                self._child.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self._child.kill()
                self._child.wait()
                print(f"[{self.name}] Rerun relay did not finish in {timeout:.0f} s; killed", file=sys.stderr)


def spawn_relay(init: dict[str, Any]) -> subprocess.Popen:
    """Start ``python -m common.runtime.rerun_relay`` and send it its sinks; its stderr is ours."""
    root = str(Path(__file__).resolve().parents[2])
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH")) if p)
    # Its own session: a signal to our process group (a Ctrl-C) is for us; the relay ends at end of file.
    child = subprocess.Popen([sys.executable, "-m", "common.runtime.rerun_relay"], stdin=subprocess.PIPE,
                             stdout=subprocess.DEVNULL, env=env, start_new_session=True)  # fmt: skip
    try:
        import fcntl

        fcntl.fcntl(child.stdin.fileno(), fcntl.F_SETPIPE_SZ, PIPE_BYTES)
    except (ImportError, AttributeError, OSError):
        pass  # the default 64 kB pipe: the draining thread, not the loop, waits if it fills
    send_frame(child.stdin, [("__init__", 0.0, init)])
    return child
