"""ANFIS (normalized Gaussian rules) and RBF (unnormalized) compensators.

Paper eq. 6 and SPEC section 4.4: Gaussian memberships
h_j = exp(-|z - a_j|^2 / (2 b^2)) on a 4-dimensional input z; ANFIS uses the
normalized firing strengths Phi_j = h_j / sum(h), the RBF baseline uses h_j
itself. The output is a task-space force F = W^T Phi [N] and the weights
follow the paper's adaptive law (after eq. 14)::

    dW/dt = gamma (Phi (E^T P Bm) - nu |E| W),   E = [e; de]

with P from A^T P + P A = -Q (``scipy.linalg.solve_continuous_lyapunov``).
Rule centres are a fixed grid or are grown online by nearest-neighbour
clustering: a new rule (weight 0) where z is farther than ``radius`` from
every centre, up to ``max_rules``.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.linalg import solve_continuous_lyapunov

from common.arm import Vec2
from common.impedance import ImpedanceParams

Vec4 = tuple[float, float, float, float]


@dataclass(frozen=True)
class AdaptiveParams:
    """Parameters of one adaptive basis-function compensator.

    width: Gaussian width b [input units]; gamma: learning rate (paper's rho);
    nu: leakage (paper's varsigma); lyapunov_q: Q = lyapunov_q * I (4x4);
    centres: "cluster" (online) or "grid"; radius: clustering distance;
    max_rules: cap on rules; grid_min/grid_max (4,) and grid_points per input.
    """

    width: float = 0.3
    gamma: float = 0.5
    nu: float = 0.001
    lyapunov_q: float = 10.0
    centres: Literal["cluster", "grid"] = "cluster"
    radius: float = 0.3
    max_rules: int = 30
    grid_min: tuple[float, float, float, float] = (0.5, 0.5, -1.0, -1.0)
    grid_max: tuple[float, float, float, float] = (1.5, 1.5, 1.0, 1.0)
    grid_points: int = 3

    def __post_init__(self) -> None:
        for name in ("width", "lyapunov_q", "radius"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name}: must be > 0, got {getattr(self, name)!r}")
        for name in ("gamma", "nu"):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"{name}: must be >= 0, got {getattr(self, name)!r}")
        if self.centres not in ("cluster", "grid"):
            raise ValueError(f"centres: must be 'cluster' or 'grid', got {self.centres!r}")
        if self.max_rules < 1:
            raise ValueError(f"max_rules: must be >= 1, got {self.max_rules!r}")
        if self.grid_points < 1:
            raise ValueError(f"grid_points: must be >= 1, got {self.grid_points!r}")
        if self.centres == "grid" and self.grid_points**4 > self.max_rules:
            raise ValueError(
                f"grid_points: a grid of {self.grid_points}^4 = {self.grid_points**4} rules exceeds "
                f"max_rules = {self.max_rules}; raise max_rules or lower grid_points"
            )


def lyapunov_gain(imp: ImpedanceParams, q_scale: float) -> tuple[Vec4, Vec4]:
    """Columns of P Bm, each (4,): E^T P Bm is then a (2,) row [N/m-ish units]."""
    a, bm = imp.state_matrices()
    p = solve_continuous_lyapunov(a.T, -q_scale * np.eye(4))
    pb = p @ bm
    return tuple(float(v) for v in pb[:, 0]), tuple(float(v) for v in pb[:, 1])  # type: ignore[return-value]


class AdaptiveBasis:
    """Gaussian-rule compensator with the paper's adaptive law; ``normalized`` = ANFIS."""

    def __init__(self, params: AdaptiveParams, imp: ImpedanceParams, dt: float, normalized: bool) -> None:
        self.p = params
        self.normalized = normalized
        self.dt = dt
        self._inv2b2 = 1.0 / (2.0 * params.width * params.width)
        self._r2 = params.radius * params.radius
        self._pb0, self._pb1 = lyapunov_gain(imp, params.lyapunov_q)
        self.centres: list[Vec4] = []
        self.w0: list[float] = []  # weights of the x-axis output, one per rule
        self.w1: list[float] = []  # weights of the y-axis output
        self._h: list[float] = []  # memberships of the last output call
        self._scale = 1.0  # 1/sum(h) for ANFIS, 1 for RBF
        self._norm = 0.0
        if params.centres == "grid":
            axes = [np.linspace(lo, hi, params.grid_points) for lo, hi in zip(params.grid_min, params.grid_max)]
            for c in itertools.product(*axes):
                self._add_rule(tuple(float(v) for v in c))  # type: ignore[arg-type]

    def _add_rule(self, c: Vec4) -> None:
        self.centres.append(c)
        self.w0.append(0.0)
        self.w1.append(0.0)

    def output(self, z: Vec4) -> Vec2:
        """F = W^T Phi(z), (2,) [N]; grows a rule first when clustering says so."""
        z0, z1, z2, z3 = z
        k = self._inv2b2
        exp = math.exp
        h: list[float] = []
        dmin = math.inf
        for c0, c1, c2, c3 in self.centres:
            a, b, c, d = z0 - c0, z1 - c1, z2 - c2, z3 - c3
            d2 = a * a + b * b + c * c + d * d
            if d2 < dmin:
                dmin = d2
            h.append(exp(-d2 * k))
        if self.p.centres == "cluster" and dmin > self._r2 and len(self.centres) < self.p.max_rules:
            self._add_rule(z)
            h.append(1.0)
        scale = 1.0
        if self.normalized:
            total = sum(h)
            scale = 1.0 / total if total > 1e-300 else 0.0
        self._h, self._scale = h, scale
        f0 = f1 = 0.0
        for v, a, b in zip(h, self.w0, self.w1):
            f0 += a * v
            f1 += b * v
        return (f0 * scale, f1 * scale)

    def adapt(self, e: Vec2, de: Vec2) -> None:
        """One Euler step of dW/dt with the Phi of the last ``output`` call."""
        pb0, pb1 = self._pb0, self._pb1
        s0 = e[0] * pb0[0] + e[1] * pb0[1] + de[0] * pb0[2] + de[1] * pb0[3]
        s1 = e[0] * pb1[0] + e[1] * pb1[1] + de[0] * pb1[2] + de[1] * pb1[3]
        g = self.dt * self.p.gamma
        keep = 1.0 - g * self.p.nu * math.sqrt(e[0] * e[0] + e[1] * e[1] + de[0] * de[0] + de[1] * de[1])
        a0, a1 = g * self._scale * s0, g * self._scale * s1
        w0, w1 = self.w0, self.w1
        sq = 0.0
        for i, v in enumerate(self._h):
            x = keep * w0[i] + a0 * v
            y = keep * w1[i] + a1 * v
            w0[i], w1[i] = x, y
            sq += x * x + y * y
        self._norm = math.sqrt(sq)

    def weight_norm(self) -> float:
        """Frobenius norm of W [N] after the last ``adapt``."""
        return self._norm
