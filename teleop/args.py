"""Flags and argument types the commands share."""

from __future__ import annotations

import argparse
from pathlib import Path


def positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not v > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
    return v


def nonneg_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text!r}")
    return v


def add_quiet_arg(p: argparse.ArgumentParser) -> None:
    """``--quiet``: no progress line on stderr while kernels compile (``common.runtime.compiling``)."""
    p.add_argument("--quiet", action="store_true",
                   help="no progress line on stderr while the kernels compile (a cold cache)")  # fmt: skip


def add_config_args(p: argparse.ArgumentParser, default_help: str = "the defaults of 'teleop config --dump'") -> None:
    """``--config FILE`` and ``--set KEY=VALUE ...`` (repeatable): the config, and one key at a time over it."""
    p.add_argument("--config", type=Path, default=None, metavar="FILE",
                   help=f"TOML config; missing keys take {default_help}")  # fmt: skip
    p.add_argument("--set", nargs="+", action="extend", default=[], metavar="KEY=VALUE", dest="sets",
                   help="set config keys over the file's, e.g. --set anfis.gamma=5 channel.m2s.loss=0.1 "
                        "(a dotted key of 'teleop config --dump'; [a, b] for a pair; repeatable)")  # fmt: skip
