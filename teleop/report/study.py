"""What a results folder holds, read back for ``teleop report``: runs of ``teleop sim`` and sweeps.

A *run* is a folder with ``metrics.json`` (``teleop sim``, usually with
``trace.npz``) or ``run.json`` (``teleop run``: a *live* run, the same metrics
from the processes' traces); a run whose operator is the chirp is a
transparency experiment. A *sweep* is a folder with ``summary.json`` and
``sweep.csv``. Folders are found at any depth.
"""

from __future__ import annotations

import csv
import json
import math
import zipfile
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np


@dataclass
class SimRun:
    """One ``teleop sim`` output folder: its label (path under the root), config and per-controller metrics."""

    label: str
    folder: Path
    config: dict[str, Any]
    results: dict[str, dict[str, Any]]
    live: bool = False

    @property
    def architecture(self) -> str:
        return self.config["coupling"]["architecture"]

    @property
    def chirp(self) -> bool:
        return self.config["coupling"]["human"]["model"] == "chirp"

    @cached_property
    def trace(self) -> dict[str, np.ndarray] | None:
        """The run's ``trace.npz`` (read once), or None when there is none or it cannot be read."""
        p = self.folder / "trace.npz"
        if not p.exists():
            return None
        try:
            with np.load(p) as z:
                return {k: z[k] for k in z.files}
        except (OSError, ValueError, KeyError, zipfile.BadZipFile):
            return None


@dataclass
class Sweep:
    """One ``teleop sweep`` output folder: its axes, base config and rows (one per run)."""

    label: str
    folder: Path
    axes: list[tuple[str, list[Any]]]
    config: dict[str, Any]
    rows: list[dict[str, Any]]

    def delay_axis(self) -> str | None:
        """The first numeric axis (the x of the robustness map)."""
        for name, values in self.axes:
            if values and all(isinstance(v, int | float) and not isinstance(v, bool) for v in values):
                return name
        return None

    def architecture_of(self, row: dict[str, Any]) -> str:
        return str(row.get("coupling.architecture") or self.config["coupling"]["architecture"])


@dataclass
class Study:
    root: Path
    runs: list[SimRun] = field(default_factory=list)
    sweeps: list[Sweep] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)


def _value(text: str) -> Any:
    if text == "":
        return None
    if text in ("True", "False"):
        return text == "True"
    try:
        v = float(text)
    except ValueError:
        return text
    return int(v) if text.lstrip("-").isdigit() else v


def _checked(run: SimRun) -> SimRun:
    """``run``, once its config and results have the shape the report reads (else KeyError/TypeError)."""
    if not isinstance(run.architecture, str) or not isinstance(run.chirp, bool):
        raise TypeError("coupling.architecture / coupling.human.model missing")
    if not isinstance(run.results, dict) or not all(isinstance(m, dict) for m in run.results.values()):
        raise TypeError("results is not a mapping of controller to metrics")
    return run


def rank(architecture: str) -> int:
    from common.coupling.base import ARCHITECTURES

    return ARCHITECTURES.index(architecture) if architecture in ARCHITECTURES else len(ARCHITECTURES)


def read_rows(path: Path) -> list[dict[str, Any]]:
    """``sweep.csv`` back into typed rows."""
    with path.open(newline="", encoding="utf-8") as f:
        return [{k: _value(v) for k, v in row.items()} for row in csv.DictReader(f)]


def collect(root: Path) -> Study:
    """Every run and sweep under ``root``; unreadable ones are listed in ``problems``, not fatal."""
    study = Study(root)
    for p in sorted(root.rglob("metrics.json")):
        try:
            doc = json.loads(p.read_text(encoding="utf-8"))
            study.runs.append(_checked(SimRun(str(p.parent.relative_to(root)) or ".", p.parent, doc["config"],
                                              doc["results"])))  # fmt: skip
        except (OSError, ValueError, KeyError, TypeError, AttributeError) as err:
            study.problems.append(f"{p}: not a teleop sim metrics file ({type(err).__name__}: {err})")
    for p in sorted(root.rglob("run.json")):
        try:
            doc = json.loads(p.read_text(encoding="utf-8"))
            metrics = doc["metrics"]
            if "error" in metrics or not metrics:
                study.problems.append(f"{p}: a live run without metrics ({metrics.get('error', 'none')})")
                continue
            label = str(p.parent.relative_to(root)) or "."
            study.runs.append(_checked(SimRun(label, p.parent, doc["config"], {doc["controller"]: metrics}, live=True)))
        except (OSError, ValueError, KeyError, TypeError, AttributeError) as err:
            study.problems.append(f"{p}: not a teleop run file ({type(err).__name__}: {err})")
    study.runs.sort(key=lambda r: (rank(r.architecture), r.live, r.label))
    for p in sorted(root.rglob("summary.json")):
        csv_path = p.parent / "sweep.csv"
        spec_path = p.parent / "sweep_spec.json"
        if not csv_path.exists() or not spec_path.exists():
            continue
        try:
            spec = json.loads(spec_path.read_text(encoding="utf-8"))
            axes = [(name, values) for name, _keys, values in spec["axes"]]
            label = str(p.parent.relative_to(root)) or "."
            sweep = Sweep(label, p.parent, axes, spec["config"], read_rows(csv_path))
            sweep.architecture_of({})  # the base config names an architecture
            study.sweeps.append(sweep)
        except (OSError, ValueError, KeyError, TypeError, AttributeError, csv.Error) as err:
            study.problems.append(f"{p.parent}: not a teleop sweep folder ({err})")
    return study


def robustness(sweep: Sweep, metric: str = "master_slave_rmse_m") -> dict[tuple[str, str], list[dict[str, Any]]]:
    """Per (architecture, controller), per value of the delay axis: runs, divergence rate and
    the median / p10 / p90 of ``metric`` over the runs that did not diverge."""
    x_name = sweep.delay_axis()
    out: dict[tuple[str, str], list[dict[str, Any]]] = {}
    if x_name is None:
        return out
    groups: dict[tuple[str, str], dict[float, list[dict[str, Any]]]] = {}
    for r in sweep.rows:
        try:
            key, x = (sweep.architecture_of(r), str(r["controller"])), float(r[x_name])
        except (KeyError, TypeError, ValueError):  # a malformed row: left out of the map
            continue
        groups.setdefault(key, {}).setdefault(x, []).append(r)
    for key, by_x in groups.items():
        cells = []
        for x in sorted(by_x):
            rs = by_x[x]
            ok = [float(r[metric]) for r in rs if not r.get("diverged") and isinstance(r.get(metric), int | float)]
            q = np.percentile(ok, [50, 10, 90]) if ok else [math.nan] * 3
            cells.append({"x": x, "runs": len(rs), "diverged": sum(bool(r.get("diverged")) for r in rs) / len(rs),
                          "median": float(q[0]), "p10": float(q[1]), "p90": float(q[2])})  # fmt: skip
        out[key] = cells
    return out


def stable_up_to(cells: list[dict[str, Any]]) -> float | None:
    """The largest delay-axis value up to which no run diverged (None if the first already did)."""
    best = None
    for c in cells:
        if c["diverged"] > 0.0:
            break
        best = c["x"]
    return best
