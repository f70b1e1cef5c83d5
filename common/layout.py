"""Named layouts: a flat float64 vector (a side's state, a log row, a packet's fields) declared
once as ``(name, width)`` pairs, with its offsets and views generated from the declaration.

The kernels index their arrays with module-level ints taken from a layout
(``Y, T = STATE.at("y", "t")``), which numba freezes into the compiled code as
constants: no offset is written by hand outside its declaration, and a field added to
a declaration moves every offset after it.
"""

from __future__ import annotations

import numpy as np

from common.jit import kernel


class Layout:
    """The fields of a flat vector in order, ``(name, width)`` each; ``width`` in float64s."""

    def __init__(self, *fields: tuple[str, int]) -> None:
        names = [n for n, _ in fields]
        if len(set(names)) != len(names):
            raise ValueError(f"a layout names a field twice: {names}")
        self.fields = tuple(fields)
        self.offsets: dict[str, int] = {}
        i = 0
        for name, width in fields:
            if width < 1:
                raise ValueError(f"{name}: a field is at least one value wide, got {width}")
            self.offsets[name] = i
            i += width
        self.width = i

    def __getitem__(self, name: str) -> int:
        """The offset of field ``name``."""
        return self.offsets[name]

    def at(self, *names: str) -> tuple[int, ...]:
        """The offsets of ``names``, in the order given."""
        return tuple(self.offsets[n] for n in names)

    def size(self, name: str) -> int:
        """The width of field ``name``."""
        return dict(self.fields)[name]

    def span(self, name: str) -> slice:
        """Where field ``name`` lies."""
        i = self.offsets[name]
        return slice(i, i + self.size(name))

    def __add__(self, other: Layout) -> Layout:
        """This layout's fields, then ``other``'s."""
        return Layout(*self.fields, *other.fields)

    def views(self, rows: np.ndarray) -> dict[str, np.ndarray]:
        """Each field of ``rows`` (N, width) by name: (N,) for a field of one value, else (N, w)."""
        out: dict[str, np.ndarray] = {}
        for name, w in self.fields:
            i = self.offsets[name]
            out[name] = rows[:, i] if w == 1 else rows[:, i : i + w]
        return out

    def columns(self) -> list[str]:
        """One name a value: ``name`` for a field of one value, ``name.0``, ``name.1``, ... else."""
        return [name if w == 1 else f"{name}.{i}" for name, w in self.fields for i in range(w)]


@kernel(inline=True)
def get2(a: np.ndarray, i: int) -> tuple[float, float]:
    """The two values of ``a`` from offset ``i``: a field of width 2 (a ``Vec2``)."""
    return (a[i], a[i + 1])


@kernel(inline=True)
def put2(a: np.ndarray, i: int, v: tuple[float, float]) -> None:
    """Write the pair ``v`` into ``a`` from offset ``i``."""
    a[i], a[i + 1] = v
