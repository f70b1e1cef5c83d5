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

from common.config import Config, ConfigError, from_dict, to_dict


@dataclass(frozen=True)
class Axis:
    name: str
    keys: tuple[str, ...]
    values: tuple[Any, ...]


def parse_values(spec: str, what: str) -> tuple[Any, ...]:
    """``a:b:n``, a comma list or one value (numbers, or bare words as strings)."""
    spec = spec.strip()
    if not spec:
        raise ValueError(f"{what}: empty value list")
    if spec.count(":") == 2:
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
    for item in spec.split(","):
        item = item.strip()
        try:
            out.append(int(item) if item.lstrip("-").isdigit() else float(item))
        except ValueError:
            if item in ("true", "false"):
                out.append(item == "true")
            elif item:
                out.append(item)
            else:
                raise ValueError(f"{what}: empty item in {spec!r}") from None
    return _unique(tuple(out), what)


def _unique(values: tuple[Any, ...], what: str) -> tuple[Any, ...]:
    """The values, refusing repeats (a repeated value would be the same cell twice)."""
    if len(set(values)) != len(values):
        raise ValueError(f"{what}: a value is repeated in {list(values)}")
    return values


def set_key(data: dict[str, Any], dotted: str, value: Any) -> None:
    """Set ``a.b.c`` in nested dicts (TOML-shaped); raises ConfigError for an unknown key."""
    parts = dotted.split(".")
    node = data
    for i, p in enumerate(parts[:-1]):
        if not isinstance(node.get(p), dict):
            raise ConfigError(f"{'.'.join(parts[: i + 1])}: not a table of the config (sweeping {dotted})")
        node = node[p]
    if parts[-1] not in node:
        known = ", ".join(k for k in node if not isinstance(node[k], dict))
        raise ConfigError(f"{dotted}: unknown config key (known here: {known})")
    node[parts[-1]] = value


def apply(cfg: Config, assignment: dict[str, Any]) -> Config:
    """``cfg`` with dotted keys set, validated like a config file (ConfigError names the key)."""
    data = to_dict(cfg)
    for key, v in assignment.items():
        set_key(data, key, v)
    return from_dict(data)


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
