"""Config files and the files a config names: what the pure ``common.config`` leaves to a shell.

``load(path, sets)`` reads a TOML file (or takes the defaults), applies ``--set KEY=VALUE``
assignments and checks every file the result names (a ``trace`` delay law's
``trace_file``), so that a bad key, value or file stops a command before anything runs,
with ``ConfigError("the.key: why")``. ``delay_traces(cfg)`` reads those recorded delays for
the simulators (``common.net.delays.Traces``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from common.config import Config, ConfigError, apply, assignments, from_toml
from common.net.delays import Traces
from common.net.link import LinkParams

DIRECTIONS = ("m2s", "s2m")


def load(path: str | Path | None, sets: Sequence[str] = ()) -> Config:
    """The config of a TOML file (the defaults for None) with ``sets`` (``KEY=VALUE`` each)
    applied, validated, with the files it names checked."""
    if path is None:
        cfg = Config()
    else:
        p = Path(path)
        try:
            text = p.read_text(encoding="utf-8")
        except OSError as err:
            raise ConfigError(f"{p}: cannot read config: {err.strerror}") from None
        cfg = from_toml(text, str(p))
    try:
        assignment = assignments(sets)
    except ValueError as err:
        raise ConfigError(str(err)) from None
    cfg = apply(cfg, assignment)
    delay_traces(cfg)
    return cfg


def delay_traces(cfg: Config) -> Traces:
    """The recorded delays of each direction of ``cfg`` whose law is ``trace``, read from the
    files they name; ConfigError naming the key for a file that cannot be used."""
    return {d: checked_trace(getattr(cfg.channel, d), f"channel.{d}") for d in DIRECTIONS
            if getattr(cfg.channel, d).delay.model == "trace"}  # fmt: skip


def checked_trace(link: LinkParams, prefix: str) -> np.ndarray:
    """The recorded delays of ``link``'s ``trace`` law; ConfigError naming ``prefix.delay.trace_file``."""
    try:
        return read_delay_trace(link.delay.trace_file)
    except ValueError as err:
        raise ConfigError(f"{prefix}.delay.trace_file: {err}") from None


def read_delay_trace(path: str) -> np.ndarray:
    """Delays [s] for the ``trace`` model: a text file, one delay per line (or the first
    comma-separated column); ``#`` comments and blank lines are skipped."""
    values = []
    try:
        with open(path, encoding="utf-8") as f:
            for n, line in enumerate(f, start=1):
                text = line.split("#", 1)[0].strip()
                if not text:
                    continue
                try:
                    v = float(text.split(",", 1)[0])
                except ValueError:
                    raise ValueError(f"{path}:{n}: not a delay in seconds: {text!r}") from None
                if not (math.isfinite(v) and v >= 0.0):
                    raise ValueError(f"{path}:{n}: delays must be finite and >= 0, got {v!r}")
                values.append(v)
    except OSError as err:
        raise ValueError(f"cannot read the delay trace {path}: {err.strerror}") from None
    if not values:
        raise ValueError(f"{path}: the delay trace holds no delays")
    return np.array(values)
