"""Zenoh key expressions: the testbed's public interface (documented in docs/processes.md).

teleop/<run>/m2s/raw         master state -> channel          (codec v1 bytes)
teleop/<run>/m2s/delayed     channel -> slave                 (the same bytes, delayed)
teleop/<run>/s2m/raw         slave state -> channel
teleop/<run>/s2m/delayed     channel -> master
teleop/<run>/status/<name>   JSON status of a process, 1 Hz
teleop/<run>/alive/<name>    liveliness token of a process
teleop/<run>/origin          queryable on the channel: the run's time origin and clock
"""

from __future__ import annotations

import re

NAMES = ("master", "slave", "channel")
_RUN_ID = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")


def check_run_id(run_id: str) -> str:
    """Run ids become key-expression chunks: no '/', '*', '$', '?', '#' or spaces."""
    if not _RUN_ID.match(run_id):
        raise ValueError(f"--run-id: use 1-64 letters, digits, '_', '.' or '-', got {run_id!r}")
    return run_id


def data(run: str, direction: str, stage: str) -> str:
    assert direction in ("m2s", "s2m") and stage in ("raw", "delayed")
    return f"teleop/{run}/{direction}/{stage}"


def status(run: str, name: str) -> str:
    return f"teleop/{run}/status/{name}"


def alive(run: str, name: str = "*") -> str:
    return f"teleop/{run}/alive/{name}"


def origin(run: str) -> str:
    return f"teleop/{run}/origin"


def link(run: str) -> str:
    return f"teleop/{run}/channel/link"
