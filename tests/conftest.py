"""Shared fixtures: a default config and short runs cached per session."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from common.config import Config  # noqa: E402


@pytest.fixture(scope="session", autouse=True)
def compiled_kernels() -> list[str]:
    """Compile the kernels (or load them from numba's cache) before any test starts
    a process, so that no process compiles on its first tick: the names of the functions
    this process compiled (none on a warm cache)."""
    from common.runtime.compiling import Compiling
    from teleop.warm import warm

    with Compiling("tests", quiet=True) as compiling:
        warm()
    return compiling.names


@pytest.fixture
def cfg() -> Config:
    return Config()
