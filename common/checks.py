"""Range checks for the frozen parameter dataclasses, with errors that name the field."""

from __future__ import annotations

from typing import Any


def non_negative(obj: Any, *names: str) -> None:
    """Raise ValueError("<name>: must be >= 0, got <v>") for the first field of ``obj`` that is
    not >= 0 (NaN included)."""
    for name in names:
        if not getattr(obj, name) >= 0.0:
            raise ValueError(f"{name}: must be >= 0, got {getattr(obj, name)!r}")


def positive(obj: Any, *names: str) -> None:
    """Raise ValueError("<name>: must be > 0, got <v>") for the first field of ``obj`` not > 0."""
    for name in names:
        if not getattr(obj, name) > 0.0:
            raise ValueError(f"{name}: must be > 0, got {getattr(obj, name)!r}")
