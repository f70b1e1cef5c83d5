"""Rerun layer for the live processes: the loop enqueues, batches go out in its slack.

The 1 kHz loop only calls ``row(table, t, values)`` (one ``SimpleQueue.put``,
~1 us), or hands over a block of rows with ``rows``; every ``period`` seconds the queue is drained and sent as one
``send_columns`` per entity (a ``rr.log`` per scalar would cost 30-50 us each
and most of a core). Who sends: in ``pump`` mode the loop itself calls
``pump()`` after its tick's work, which performs at most one send (one
entity, ~50 us) in the idle time before the next deadline; a logger *thread*
instead (``thread`` mode, used by the event-driven channel) competes for the
GIL and measurably stretched the 1 kHz ticks (work p99 ~700 us against ~400 us
without Rerun on this 2-core machine). All processes of a run share the application id and
the run id as recording id, so they land in one recording; only the master
sends the blueprint and the recording properties. Every process tees to its
own .rrd file (``FileSink``, no footer, so memory stays flat on long runs) so
that nothing is lost when the viewer is late or absent. Rerun itself is
imported only by a log that has a sink: a ``--no-rerun`` process never loads
it (0.6-1.0 s of start-up on a 2 GHz Xeon).
"""

from __future__ import annotations

import queue
import threading
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    import rerun.blueprint as rrb

APP_ID = "teleop"
TIMELINE = "sim_time"

# Rerun's 2-D views put +y down (image convention); the arms are drawn with +y up
# by negating y in the *drawings only* (the time series keep the true values).
VIEW_Y_RANGE = [-2.2, 0.2]


def view_points(points: list) -> list:
    """Task-space points [m] as drawn in a 2-D view (y flipped so that up is up)."""
    return [[float(p[0]), -float(p[1])] for p in points]


# A table is a list of (entity path, first column, width, series names).
Table = list[tuple[str, int, int, list[str]]]


class LiveLog:
    """One process's Rerun stream, fed from the control loop without blocking it."""

    def __init__(
        self,
        name: str,
        run_id: str,
        file: Path | None,
        grpc_url: str | None,
        period: float = 0.2,
        mode: str = "thread",
    ) -> None:
        self.name = name
        self.enabled = file is not None or bool(grpc_url)
        self.rec: Any = None
        if self.enabled:
            import rerun as rr

            self._rr = rr
            self.rec = rr.RecordingStream(APP_ID, recording_id=run_id, send_properties=(name == "master"))
            sinks: list = []
            if file is not None:
                file.parent.mkdir(parents=True, exist_ok=True)
                sinks.append(rr.FileSink(str(file), write_footer=False))
            if grpc_url:
                sinks.append(rr.GrpcSink(grpc_url))
            self.rec.set_sinks(*sinks)
        self._tables: dict[str, Table] = {}
        self._q: queue.SimpleQueue = queue.SimpleQueue()
        self._period = period
        self._stop = threading.Event()
        self.rows_logged = 0
        self._thread = threading.Thread(target=self._run, name=f"rerun-{name}", daemon=True)
        self._jobs: list = []  # pump mode: pending sends, one per pump() call
        self._last = 0.0
        self.mode = mode
        if self.enabled and mode == "thread":
            self._thread.start()

    def table(self, key: str, layout: Table) -> None:
        """Declare a table of scalar rows; its series names are logged once, statically."""
        self._tables[key] = layout
        if self.enabled:
            for entity, _, _, names in layout:
                self.rec.log(entity, self._rr.SeriesLines(names=names), static=True)

    def row(self, key: str, t: float, values: Sequence[float]) -> None:
        if self.enabled:
            self._q.put((key, t, values))

    def rows(self, key: str, t: np.ndarray, block: np.ndarray) -> None:
        """Many rows of a table at once: times ``t`` (n,) [s] and ``block`` (n, width)."""
        if self.enabled:
            self._q.put(("__rows__", 0.0, (key, t, block)))

    def strip(self, entity: str, t: float, points: list, color: tuple[int, int, int] = (200, 200, 200)) -> None:
        """A 2-D line strip (an arm) at run time ``t``."""
        if self.enabled:
            self._q.put(("__strip__", t, (entity, points, color)))

    def event(self, t: float, text: str, level: str = "INFO") -> None:
        if self.enabled:
            self._q.put(("__event__", t, (text, level)))

    def static_strip(self, entity: str, points: list, color: tuple[int, int, int], radius: float) -> None:
        """A 2-D line strip of task-space points [m] that does not change over the run."""
        if self.enabled:
            strip = self._rr.LineStrips2D([view_points(points)], colors=[color], radii=radius)
            self.rec.log(entity, strip, static=True)

    def send_side_blueprint(self) -> None:
        """The layout of a side's views (only the master sends it: one per recording)."""
        if self.enabled:
            self.rec.send_blueprint(side_blueprint())

    def pump(self, now: float) -> None:
        """Pump mode: do at most one piece of sending work; ``now`` is the caller's clock [s]."""
        if not self.enabled:
            return
        if self._jobs:
            self._jobs.pop()()
        elif now - self._last >= self._period:
            self._last = now
            self._jobs = list(reversed(self._plan()))

    def _drain(self) -> None:
        for job in self._plan():
            job()

    def _plan(self) -> list:
        """Take everything queued; return the sends to make, as closures."""
        rows: dict[str, list] = defaultdict(list)  # a table is fed by ``row`` or by ``rows``, not both
        blocks: dict[str, list] = defaultdict(list)
        others = []
        while True:
            try:
                key, t, v = self._q.get_nowait()
            except queue.Empty:
                break
            if key == "__rows__":
                blocks[v[0]].append((v[1], v[2]))
            elif key.startswith("__"):
                others.append((key, t, v))
            else:
                rows[key].append((t, v))
        for key, items in rows.items():
            ts = np.fromiter((t for t, _ in items), dtype=float, count=len(items))
            blocks[key].append((ts, np.array([v for _, v in items], dtype=float).reshape(len(items), -1)))
        rec, rr = self.rec, self._rr
        jobs = []
        for key, pieces in blocks.items():
            ts = np.concatenate([t for t, _ in pieces])
            arr = np.concatenate([a for _, a in pieces])
            idx = [rr.TimeColumn(TIMELINE, duration=ts)]
            for entity, first, width, _ in self._tables[key]:
                cols = arr[:, first : first + width]
                jobs.append(
                    lambda e=entity, i=idx, c=cols: rec.send_columns(
                        e, indexes=i, columns=rr.Scalars.columns(scalars=c)
                    )
                )
            self.rows_logged += len(ts)

        def rest() -> None:
            for key, t, v in others:
                rec.set_time(TIMELINE, duration=t)
                if key == "__strip__":
                    entity, points, color = v
                    rec.log(entity, rr.LineStrips2D([view_points(points)], radii=0.02, colors=[color]))
                else:
                    text, level = v
                    rec.log(f"/{self.name}/events", rr.TextLog(text, level=level))

        if others:
            jobs.append(rest)
        return jobs

    def _run(self) -> None:
        while not self._stop.wait(self._period):
            self._drain()
        self._drain()

    def close(self) -> None:
        """Flush everything queued, then the sinks. Safe to call twice."""
        if not self.enabled:
            return
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=10.0)
        for job in reversed(self._jobs):
            job()
        self._jobs = []
        self._drain()
        self.rec.flush()
        self.rec.disconnect()
        self.enabled = False


def side_blueprint() -> rrb.Blueprint:
    """Arms on the left; positions, forces, delays and loop timing on the right."""
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial2DView(origin="/arms", name="arms",
                              visual_bounds=rrb.VisualBounds2D(x_range=[-1.0, 1.5], y_range=VIEW_Y_RANGE)),
            rrb.Grid(
                rrb.TimeSeriesView(origin="/x", name="task position [m]"),
                rrb.TimeSeriesView(origin="/q", name="joint angle [rad]"),
                rrb.TimeSeriesView(origin="/force", name="force [N]"),
                rrb.TimeSeriesView(origin="/dob", name="DOB [N m]"),
                rrb.TimeSeriesView(origin="/delay", name="one-way delay [s]"),
                rrb.TimeSeriesView(origin="/passivity", name="channel port energy [J] and damper (tdpa)"),
                rrb.TimeSeriesView(origin="/timing", name="loop timing [us]"),
            ),
            column_shares=[1, 2],
        )
    )  # fmt: skip
