"""Small summaries shared by the process shells and ``teleop run``."""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from common.quantiles import percentiles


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
