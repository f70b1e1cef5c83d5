"""What the live Rerun log and its relay share: the recording's names, the 2-D view's
convention, a table's layout, and the frames that carry queue items down the relay's pipe.

A frame is its length (u64, little-endian), then a pickled list of queue items
(``common.runtime.live_log``); the relay (``common.runtime.rerun_relay``) reads them.
"""

from __future__ import annotations

import pickle
import struct
from typing import IO

APP_ID = "teleop"
TIMELINE = "sim_time"
FRAME = struct.Struct("<Q")  # a relay frame: its length, then a pickled list of queue items

# Rerun's 2-D views put +y down (image convention); the arms are drawn with +y up
# by negating y in the *drawings only* (the time series keep the true values).
VIEW_Y_RANGE = [-2.2, 0.2]


def view_points(points: list) -> list:
    """Task-space points [m] as drawn in a 2-D view (y flipped so that up is up)."""
    return [[float(p[0]), -float(p[1])] for p in points]


# A table is a list of (entity path, first column, width, series names).
Table = list[tuple[str, int, int, list[str]]]


def send_frame(f: IO[bytes], items: list[tuple]) -> None:
    data = pickle.dumps(items, protocol=5)
    f.write(FRAME.pack(len(data)))
    f.write(data)
    f.flush()


def read_frame(f: IO[bytes]) -> list[tuple] | None:
    """The next frame's items, or None at end of file (a partial last frame is dropped)."""
    head = f.read(FRAME.size)
    if len(head) < FRAME.size:
        return None
    (n,) = FRAME.unpack(head)
    data = f.read(n)
    if len(data) < n:
        return None
    return pickle.loads(data)
