"""Parameter grids for sweeps: axis specs, config keys set by dotted name, the runs of a grid.

Pure. An axis is one or more dotted config keys swept together over a list
of values, e.g. ``delay_mean`` = (channel.m2s.delay.mean,
channel.s2m.delay.mean) over 0:0.5:11. A spec is ``a:b:n`` (n values from a
to b, ends included), a comma list ``0.1,0.2,0.5``, or one value.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from common.config import Config, apply, parse_value, split_values


@dataclass(frozen=True)
class Axis:
    name: str
    keys: tuple[str, ...]
    values: tuple[Any, ...]


def parse_values(spec: str, what: str) -> tuple[Any, ...]:
    """``a:b:n``, a comma list or one value (each as ``common.config.parse_value`` reads it:
    numbers, true/false, a bracketed array for a key of two values, or bare words as strings)."""
    spec = spec.strip()
    if not spec:
        raise ValueError(f"{what}: empty value list")
    if spec.count(":") == 2 and spec[0] not in "\"'":
        a, b, n = spec.split(":")
        try:
            lo, hi, k = float(a), float(b), int(n)
        except ValueError:
            raise ValueError(f"{what}: expected a:b:n with numbers a, b and an integer n, got {spec!r}") from None
        if k < 1 or not (math.isfinite(lo) and math.isfinite(hi)):
            raise ValueError(f"{what}: need finite ends and n >= 1, got {spec!r}")
        # 12 significant digits, so that 0:0.5:11 gives 0.05, not 0.05000000000000001, in files and
        # cell ids, and 0:1e-9:4 keeps its small values
        vals = tuple(float(f"{v:.12g}") for v in np.linspace(lo, hi, k)) if k > 1 else (lo,)
        return _unique(vals, what)
    out = []
    for item in split_values(spec):
        if not item.strip():
            raise ValueError(f"{what}: empty item in {spec!r}")
        out.append(parse_value(item, what))
    return _unique(tuple(out), what)


def _unique(values: tuple[Any, ...], what: str) -> tuple[Any, ...]:
    """The values, refusing repeats (a repeated value would be the same cell twice)."""
    if len(set(values)) != len(values):
        raise ValueError(f"{what}: a value is repeated in {list(values)}")
    return values


@dataclass(frozen=True)
class Run:
    """One simulation of a sweep: a cell (controller + axis values) and a seed."""

    controller: str
    params: tuple[tuple[str, Any], ...]  # (axis name, value) in axis order
    seed: int

    @property
    def cell(self) -> str:
        """A stable id of the cell (same controller and values, any seed)."""
        key = json.dumps([self.controller, list(self.params)], sort_keys=False)
        return hashlib.sha1(key.encode()).hexdigest()[:12]


def runs(controllers: list[str], axes: list[Axis], seeds: list[int]) -> list[Run]:
    """Every run of the grid, cell by cell, seeds innermost."""
    out = []
    for c in controllers:
        for values in itertools.product(*(a.values for a in axes)):
            params = tuple((a.name, v) for a, v in zip(axes, values))
            out += [Run(c, params, s) for s in seeds]
    return out


def config_of(base: Config, axes: list[Axis], run: Run) -> Config:
    """The config of one run: every key of every axis set to the run's value."""
    values = dict(run.params)
    return apply(base, {k: values[a.name] for a in axes for k in a.keys})
