"""The Rerun calls of a live process (``Recorder``), and ``python -m common.runtime.rerun_relay``,
which makes them in a process of their own for a real-time process.

The relay reads frames from stdin (``common.runtime.rerun_frames.send_frame``: the first names the
sinks, each later one is a list of queue items) and hands them to a
``Recorder``. It runs at normal priority on every CPU whatever its parent
runs at, ignores SIGINT (a Ctrl-C is for its parent, whose shutdown still
sends the last rows), and finishes its sinks at end of file: when its parent
closes the log, or is killed.
"""

from __future__ import annotations

import os
import signal
import sys
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from common.runtime.rerun_frames import APP_ID, TIMELINE, VIEW_Y_RANGE, Table, read_frame, view_points

if TYPE_CHECKING:
    import rerun.blueprint as rrb

# The relay is a run's least urgent work: its ~1 s import of Rerun must not slow its side's
# own start-up on a 2-core machine, and later it only has to keep up, not be on time.
RELAY_NICE = 10


class Recorder:
    """The Rerun calls: one ``RecordingStream`` with its sinks, fed the queue's items."""

    def __init__(self, name: str, run_id: str, file: str | None, grpc_url: str | None) -> None:
        import rerun as rr

        self.name, self._rr = name, rr
        self.rec = rr.RecordingStream(APP_ID, recording_id=run_id, send_properties=(name == "master"))
        sinks: list = []
        if file is not None:
            Path(file).parent.mkdir(parents=True, exist_ok=True)
            sinks.append(rr.FileSink(file, write_footer=False))
        if grpc_url:
            sinks.append(rr.GrpcSink(grpc_url))
        self.rec.set_sinks(*sinks)
        self._tables: dict[str, Table] = {}
        self.rows_logged = 0
        self.failed = 0  # items or blocks Rerun refused

    def apply(self, items: list[tuple]) -> None:
        """Declarations first, then each table's rows as one block, then strips and events, in order.

        Each item or block that fails is counted (``failed``) and reported; the rest go on."""
        blocks: dict[str, list] = defaultdict(list)
        others = []
        for key, t, v in items:
            if key == "__rows__":
                blocks[v[0]].append((v[1], v[2]))
            elif key in ("__strip__", "__event__"):
                others.append((key, t, v))
            else:
                self._guarded(self._declare, key, v)
        for key, pieces in blocks.items():
            self._guarded(self._send_block, key, pieces)
        for key, t, v in others:
            self._guarded(self._log_one, key, t, v)

    def _guarded(self, fn: Callable[..., None], *args: Any) -> None:
        try:
            fn(*args)
        except Exception as err:
            self.failed += 1
            if self.failed <= 5:
                print(f"rerun relay ({self.name}): not logged: {type(err).__name__}: {err}", file=sys.stderr)

    def _declare(self, key: str, v: Any) -> None:
        rec, rr = self.rec, self._rr
        if key == "__table__":
            self._tables[v[0]] = v[1]
            for entity, _, _, names in v[1]:
                rec.log(entity, rr.SeriesLines(names=names), static=True)
        elif key == "__static_strip__":
            entity, points, color, radius = v
            rec.log(entity, rr.LineStrips2D([view_points(points)], colors=[color], radii=radius), static=True)
        elif key == "__blueprint__":
            rec.send_blueprint(side_blueprint())
        else:
            raise ValueError(f"unknown item {key!r}")

    def _send_block(self, key: str, pieces: list[tuple[np.ndarray, np.ndarray]]) -> None:
        rr = self._rr
        if key not in self._tables:
            raise KeyError(f"rows for table {key!r}, which was never declared")
        ts = np.concatenate([t for t, _ in pieces])
        arr = np.concatenate([a for _, a in pieces])
        idx = [rr.TimeColumn(TIMELINE, duration=ts)]
        for entity, first, width, _ in self._tables[key]:
            self.rec.send_columns(
                entity, indexes=idx, columns=rr.Scalars.columns(scalars=arr[:, first : first + width])
            )
        self.rows_logged += len(ts)

    def _log_one(self, key: str, t: float, v: Any) -> None:
        rec, rr = self.rec, self._rr
        rec.set_time(TIMELINE, duration=t)
        if key == "__strip__":
            entity, points, color = v
            rec.log(entity, rr.LineStrips2D([view_points(points)], radii=0.02, colors=[color]))
        else:
            text, level = v
            rec.log(f"/{self.name}/events", rr.TextLog(text, level=level))

    def close(self) -> None:
        self.rec.flush(timeout_sec=10.0)  # a viewer that went away must not keep an orphaned relay alive
        self.rec.disconnect()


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


def main() -> int:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        if os.sched_getscheduler(0) != os.SCHED_OTHER:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        os.sched_setaffinity(0, range(os.cpu_count() or 1))
        os.nice(RELAY_NICE)
    except (OSError, AttributeError):
        pass
    f = sys.stdin.buffer
    first = read_frame(f)
    if not first or first[0][0] != "__init__":
        print("rerun relay: no sinks named on stdin; nothing to do", file=sys.stderr)
        return 2
    rec = Recorder(**first[0][2])
    while (items := read_frame(f)) is not None:
        rec.apply(items)
    rec.close()
    if rec.failed:
        print(f"rerun relay ({rec.name}): {rec.failed} items or blocks not logged", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
