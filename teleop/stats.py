"""Small summaries shared by the process shells and ``teleop run``."""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np


def percentiles(a: np.ndarray, qs: Sequence[float]) -> list[float]:
    """``np.percentile(a, qs)`` (its default, linear method), bit for bit, without its ~200 us
    of machinery a call (measured on the 2 GHz Xeon VM): one ``np.partition`` on the few order
    statistics needed. ``a`` (n,), n >= 1, not modified; NaN anywhere gives NaN, as numpy."""
    n = len(a)
    if math.isnan(float(np.max(a))):
        return [math.nan for _ in qs]
    spots = []
    for q in qs:
        v = (n - 1) * (q / 100)
        lo = min(max(math.floor(v), 0), n - 1)
        spots.append((v, lo, min(lo + 1, n - 1)))
    p = np.partition(a, sorted({i for _, lo, hi in spots for i in (lo, hi)}))
    out = []
    for v, lo, hi in spots:
        x, y, g = float(p[lo]), float(p[hi]), v - lo
        d = y - x
        out.append(y - d * (1 - g) if g >= 0.5 else x + d * g)  # numpy's _lerp
    return out


def summary(values: Sequence[float] | np.ndarray) -> dict[str, float | int | None]:
    """p50 / p99 / max / mean / count of a sample (None when empty)."""
    a = np.asarray(values, dtype=float)
    if a.size == 0:
        return {"p50": None, "p99": None, "max": None, "mean": None, "count": 0}
    p50, p99 = percentiles(a, (50, 99))
    return {"p50": p50, "p99": p99, "max": float(a.max()), "mean": float(a.mean()), "count": int(a.size)}


def write_json(path: Path, doc: dict[str, Any]) -> None:
    """Write atomically: a reader never sees half a file, even if we are killed mid-write."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    os.replace(tmp, path)
