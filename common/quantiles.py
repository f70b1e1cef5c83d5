"""``np.percentile``'s numbers (its default, linear method), bit for bit, without its machinery.

numpy spends ~150-200 us a call on argument handling and a partition; the process shells
summarize their latencies a few times a second and a sweep run sorts its delays anyway.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np


def _spots(n: int, qs: Sequence[float]) -> list[tuple[float, int, int]]:
    """For each percentile q [%] of n >= 1 values: numpy's virtual index and the two order
    statistics (0-based) it interpolates between."""
    out = []
    for q in qs:
        v = (n - 1) * (q / 100)
        lo = min(max(math.floor(v), 0), n - 1)
        out.append((v, lo, min(lo + 1, n - 1)))
    return out


def _lerp(p: np.ndarray, spots: list[tuple[float, int, int]]) -> list[float]:
    """numpy's ``_lerp`` between the order statistics ``p[lo]`` and ``p[hi]`` of each spot, from
    ``p`` (n,): sorted, or partitioned at every lo and hi."""
    out = []
    for v, lo, hi in spots:
        x, y, g = float(p[lo]), float(p[hi]), v - lo
        d = y - x
        out.append(y - d * (1 - g) if g >= 0.5 else x + d * g)
    return out


def percentiles(a: np.ndarray, qs: Sequence[float]) -> list[float]:
    """``np.percentile(a, qs)``: one ``np.partition`` on the few order statistics needed.
    ``a`` (n,), n >= 1, not modified; NaN anywhere gives NaN, as numpy."""
    if math.isnan(float(np.max(a))):
        return [math.nan for _ in qs]
    spots = _spots(len(a), qs)
    return _lerp(np.partition(a, sorted({i for _, lo, hi in spots for i in (lo, hi)})), spots)


def sorted_percentiles(ordered: np.ndarray, qs: Sequence[float]) -> list[float]:
    """``np.percentile(ordered, qs)`` of an already sorted ``ordered`` (n,), n >= 1
    (``np.sort``: NaN last, so NaN anywhere gives NaN, as numpy): no partition at all."""
    if math.isnan(float(ordered[-1])):
        return [math.nan for _ in qs]
    return _lerp(ordered, _spots(len(ordered), qs))
