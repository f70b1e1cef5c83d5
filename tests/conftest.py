"""Shared fixtures: a default config and short runs cached per session."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from common.config import Config  # noqa: E402


@pytest.fixture
def cfg() -> Config:
    return Config()
