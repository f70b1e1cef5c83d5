"""The target impedance H de2 + B de + K e = f_ext on e = x - x_d (docs/model.md: the controllers).

H, B, K are diagonal, so each task axis is an independent 2nd-order system.
``IdealResponse`` integrates it exactly under a zero-order-held force (the
discretization is ``scipy.signal.cont2discrete``'s ZOH, ``common.control.discrete``): the controllers use
it as their reference (PID baseline) and the metrics use it to define the
impedance error, so both mean the same thing by "the ideal response".
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property, lru_cache
from typing import NamedTuple

import numpy as np

from common.control.discrete import ss_discretize
from common.jit import kernel
from common.model.arm import Mat2, Vec2


class Impedance(NamedTuple):
    """The kernel view of ``ImpedanceParams``: diagonals (2,) of H [kg], B [N s/m], K [N/m]."""

    H: Vec2
    B: Vec2
    K: Vec2


@dataclass(frozen=True)
class ImpedanceParams:
    """Diagonals of H [kg], B [N s/m] and K [N/m], each (2,)."""

    H: tuple[float, float] = (1.0, 1.0)
    B: tuple[float, float] = (10.0, 10.0)
    K: tuple[float, float] = (100.0, 100.0)

    def __post_init__(self) -> None:
        for name in ("H", "B", "K"):
            v = getattr(self, name)
            if not all(x > 0.0 for x in v):
                raise ValueError(f"{name}: every diagonal entry must be > 0, got {list(v)!r}")

    @cached_property
    def k(self) -> Impedance:
        return Impedance(self.H, self.B, self.K)

    def state_matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """A (4, 4) and Bm (4, 2) of E' = A E + Bm u with E = [e; de] (the adaptive law's error dynamics)."""
        hinv = np.diag([1.0 / h for h in self.H])
        a = np.zeros((4, 4))
        a[:2, 2:] = np.eye(2)
        a[2:, :2] = -hinv @ np.diag(self.K)
        a[2:, 2:] = -hinv @ np.diag(self.B)
        bm = np.zeros((4, 2))
        bm[2:, :] = hinv
        return a, bm


@kernel(inline=True)
def impedance_command(p: Impedance, e: Vec2, de: Vec2, f: Vec2) -> Vec2:
    """Error acceleration H^-1 (f - B de - K e), (2,) [m/s^2]; e [m], de [m/s], f [N]."""
    h, b, k = p.H, p.B, p.K
    return ((f[0] - b[0] * de[0] - k[0] * e[0]) / h[0], (f[1] - b[1] * de[1] - k[1] * e[1]) / h[1])


class IdealK(NamedTuple):
    """Exact ZOH discretization per axis: Ad (2x2 row-major) and Bd (2,) of (e, de)."""

    ad0: Mat2
    bd0: Vec2
    ad1: Mat2
    bd1: Vec2


@lru_cache(maxsize=64)
def ideal_coefficients(params: ImpedanceParams, dt: float) -> IdealK:
    """Discretize each axis of the target impedance (ZOH, ``common.control.discrete``);
    cached, since every run of a sweep asks for the same few."""
    out: list[tuple[float, ...]] = []
    for i in range(2):
        a = np.array([[0.0, 1.0], [-params.K[i] / params.H[i], -params.B[i] / params.H[i]]])
        b = np.array([[0.0], [1.0 / params.H[i]]])
        ad, bd, *_ = ss_discretize(a, b, np.eye(2), np.zeros((2, 1)), dt, "zoh")
        out.append((float(ad[0, 0]), float(ad[0, 1]), float(ad[1, 0]), float(ad[1, 1])))
        out.append((float(bd[0, 0]), float(bd[1, 0])))
    return IdealK(*out)  # type: ignore[arg-type]


@kernel(inline=True)
def ideal_step(c: IdealK, e: Vec2, de: Vec2, f: Vec2) -> tuple[Vec2, Vec2]:
    """(e, de) one period later under the held force ``f`` (2,) [N]; e [m], de [m/s]."""
    a0, b0, a1, b1 = c.ad0, c.bd0, c.ad1, c.bd1
    return (
        (a0[0] * e[0] + a0[1] * de[0] + b0[0] * f[0], a1[0] * e[1] + a1[1] * de[1] + b1[0] * f[1]),
        (a0[2] * e[0] + a0[3] * de[0] + b0[1] * f[0], a1[2] * e[1] + a1[3] * de[1] + b1[1] * f[1]),
    )


class IdealResponse:
    """Exact ZOH integration of the target impedance error dynamics.

    State per axis: (e [m], de [m/s]); ``step(f)`` holds the force ``f`` (2,) [N]
    over one period ``dt`` [s].
    """

    def __init__(self, params: ImpedanceParams, dt: float, e0: Vec2, de0: Vec2) -> None:
        self.c = ideal_coefficients(params, dt)
        self.e = (float(e0[0]), float(e0[1]))
        self.de = (float(de0[0]), float(de0[1]))

    def step(self, f: Vec2) -> None:
        """Advance one period under the held force ``f`` (2,) [N]."""
        self.e, self.de = ideal_step(self.c, self.e, self.de, f)


@kernel
def _trajectory(c: IdealK, e: Vec2, de: Vec2, f: np.ndarray, periods: np.ndarray, out: np.ndarray) -> None:
    for k in range(len(f)):
        out[k, 0], out[k, 1] = e
        fk = (f[k, 0], f[k, 1])
        for _ in range(periods[k]):
            e, de = ideal_step(c, e, de, fk)


def ideal_error_trajectory(
    params: ImpedanceParams, dt: float, e0: Vec2, de0: Vec2, f: np.ndarray, periods: np.ndarray | None = None
) -> np.ndarray:
    """Ideal error e_k, shape (N, 2) [m], for held forces ``f`` (N, 2) [N].

    Row k is the ideal error at sample k, before force row k acts; force row k
    is held for ``periods[k]`` periods (default 1: consecutive ticks; a live
    run that skipped ticks has gaps).
    """
    n = len(f)
    p = np.ones(n, dtype=np.int64) if periods is None else np.asarray(periods, dtype=np.int64)
    e = (float(e0[0]), float(e0[1]))
    de = (float(de0[0]), float(de0[1]))
    f = np.asarray(f, dtype=float).reshape(n, 2)
    out = np.empty((n, 2), order="F" if f.flags.f_contiguous or not f.flags.c_contiguous else "C")  # f's layout
    _trajectory(ideal_coefficients(params, dt), e, de, f, p, out)
    return out
