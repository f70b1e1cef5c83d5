"""The channel's fate traces: one record per packet it was handed, and how to read them back.

``OUT/channel.<dir>.trace`` holds FATE_COLUMNS per packet: its sequence number, its
arrival at the channel [s] (run time), the delay applied [s] (NaN when dropped), its
cause (an index into CAUSES: DELIVERED, else why it was dropped) and whether it was
corrupted. A duplicate the channel made has no record of its own.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from common.runtime.tracefile import read_trace, trace_path

DIRECTIONS = ("m2s", "s2m")
CAUSES = ("delivered", "before_origin", "loss", "queue_full")
DELIVERED = CAUSES.index("delivered")
FATE_COLUMNS = ("seq", "arrival_s", "delay_s", "cause", "corrupted")
ARRIVAL_COL, DELAY_COL, CAUSE_COL = (FATE_COLUMNS.index(c) for c in ("arrival_s", "delay_s", "cause"))


def load_channel_trace(out: Path) -> dict[str, np.ndarray]:
    """The channel's fates of delivered (original, not duplicate) packets as arrays, per
    direction: ``<dir>_seq``, ``<dir>_arrival`` [s], ``<dir>_delay`` [s]. Every packet's
    cause (an index into ``CAUSES``) is in the raw trace, ``read_trace``."""
    arrays: dict[str, np.ndarray] = {}
    for d in DIRECTIONS:
        f = read_trace(trace_path(out, "channel", d))
        ok = np.asarray(f["cause"]) == DELIVERED
        arrays[f"{d}_seq"] = np.asarray(f["seq"])[ok].astype(np.int64)
        arrays[f"{d}_arrival"] = np.asarray(f["arrival_s"])[ok]
        arrays[f"{d}_delay"] = np.asarray(f["delay_s"])[ok]
    return arrays
