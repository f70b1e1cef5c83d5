"""What an offline run returns (``SimResult``), the named columns of its logs, and the
sizes the simulator and the metrics share: the runs in one loop (LANES) and the longest run
whose channel plan and statistics are kept (KEEP_TICKS)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from common.layout import Layout
from common.side.step import LOG_WIDTH, METRIC, METRIC_WIDTH, TRACE

LANES = 8  # runs advanced together by ``simulate_lanes``: one 8-wide SIMD vector of doubles
KEEP_TICKS = 200_000  # the longest run whose plans and delay statistics are kept (200 s at 1 kHz)


@dataclass
class SimResult:
    """Everything one offline run logged. Arrays have one row per control tick."""

    controller: str
    seed: int
    t: np.ndarray  # (N,) [s]
    xd: np.ndarray  # (N, 2) [m]: the planned path x_d(t) (the master's reference)
    dxd: np.ndarray  # (N, 2) [m/s]
    # Each side's LOG_COLUMNS (METRIC_COLUMNS only, with ``simulate_lanes(trace=False)``), and its
    # own reference "xd", "dxd" (the slave's: the delayed master's state under position-force).
    master: dict[str, np.ndarray]
    slave: dict[str, np.ndarray]
    delays_m2s: np.ndarray  # (P, 2): send time [s], applied delay [s] of each packet not lost;
    # read-only: the runs of a batch's seeds under other controllers may share them (``common.sim.lanelinks``)
    delays_s2m: np.ndarray
    channel: dict[str, dict[str, object]]
    receivers: dict[str, dict[str, object]]
    safety: dict[str, dict[str, object]]
    diverged: bool
    diverged_reason: str | None
    steps: int


def split_columns(
    rows: np.ndarray, ref: np.ndarray | None = None, trace: np.ndarray | None = None
) -> dict[str, np.ndarray]:
    """Per-side log rows into named arrays (N,) or (N, w): ``rows`` (N, LOG_WIDTH) all
    LOG_COLUMNS, or (N, METRIC_WIDTH) the metrics' columns, with TRACE_COLUMNS in ``trace``
    (N, TRACE_WIDTH) or not at all (a sweep's runs). With ``ref`` (N, 4), the side's own
    reference x_d (2) [m] and dx_d (2) [m/s] as well."""
    if rows.shape[1] == LOG_WIDTH:
        rows, trace = rows[:, :METRIC_WIDTH], rows[:, METRIC_WIDTH:]
    elif rows.shape[1] != METRIC_WIDTH:
        raise ValueError(f"split_columns: {rows.shape[1]} columns, not {LOG_WIDTH} or {METRIC_WIDTH}")
    out = METRIC.views(rows)
    if trace is not None:
        out.update(TRACE.views(trace))
    if ref is not None:
        out.update(REF.views(ref))
    return out


REF = Layout(("xd", 2), ("dxd", 2))  # a side's own reference, as ``split_columns`` takes it
