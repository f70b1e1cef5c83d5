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
    from common.jit import python_mode
    from teleop.warm import warm

    names: list[str] = []
    if python_mode():
        warm()
        return names
    from numba.core import event

    class Names(event.Listener):
        def on_start(self, e: event.Event) -> None:
            names.append(e.data["dispatcher"].py_func.__name__)

        def on_end(self, e: event.Event) -> None:
            pass

    listener = Names()
    event.register("numba:compile", listener)
    try:
        warm()
    finally:
        event.unregister("numba:compile", listener)
    return names


@pytest.fixture
def cfg() -> Config:
    return Config()
