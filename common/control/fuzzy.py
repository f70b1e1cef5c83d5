"""ANFIS (normalized Gaussian rules) and RBF (unnormalized) compensators.

Paper eq. 6 and the adaptive law after its eq. 14: Gaussian memberships
h_j = exp(-|z - a_j|^2 / (2 b^2)) on a 4-dimensional input z (``common.model.polymath.exp``,
which vectorizes over the rules); ANFIS uses the
normalized firing strengths Phi_j = h_j / sum(h), the RBF baseline uses h_j
itself. The output is a task-space force F = W^T Phi [N] and the weights
follow the paper's adaptive law (after eq. 14)::

    dW/dt = gamma (Phi (E^T P Bm) - nu |E| W),   E = [e; de]

with P from A^T P + P A = -Q (``scipy.linalg.solve_continuous_lyapunov``).
Rule centres are a fixed grid or are grown online by nearest-neighbour
clustering: a new rule (weight 0) where z is farther than ``radius`` from
every centre, up to ``max_rules``. The rules live in fixed-capacity arrays
(``BasisState``, ``max_rules`` rows) so that the kernels never allocate.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Literal, NamedTuple

import numpy as np
from scipy.linalg import solve_continuous_lyapunov

from common.checks import non_negative, positive
from common.control.impedance import ImpedanceParams
from common.jit import kernel
from common.layout import Layout
from common.model.arm import Vec2
from common.model.polymath import exp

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
        positive(self, "width", "lyapunov_q", "radius")
        non_negative(self, "gamma", "nu")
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


@lru_cache(maxsize=64)
def lyapunov_gain(imp: ImpedanceParams, q_scale: float) -> tuple[Vec4, Vec4]:
    """Columns of P Bm, each (4,): E^T P Bm is then a (2,) row [N/m-ish units] (cached)."""
    a, bm = imp.state_matrices()
    p = solve_continuous_lyapunov(a.T, -q_scale * np.eye(4))
    pb = p @ bm
    return tuple(float(v) for v in pb[:, 0]), tuple(float(v) for v in pb[:, 1])  # type: ignore[return-value]


class BasisK(NamedTuple):
    """The kernel view of one compensator: 1/(2 b^2), radius^2, whether it clusters,
    max_rules, normalized (ANFIS) or not (RBF), the columns of P Bm, gamma, nu, dt [s]."""

    inv2b2: float
    r2: float
    cluster: bool
    max_rules: int
    normalized: bool
    pb0: Vec4
    pb1: Vec4
    gamma: float
    nu: float
    dt: float


class BasisState(NamedTuple):
    """Rules in fixed capacity R = max_rules: centres (4, R4), one row an input, weights
    W (R, 2) [N], memberships of the last output h (R4,), and s = (rules in use, scale,
    |W|_F). R4 = R rounded up to whole SIMD vectors of 4 doubles: the memberships are
    computed over whole vectors (the padding's values are never read)."""

    centres: np.ndarray
    w: np.ndarray
    h: np.ndarray
    s: np.ndarray


BASIS = Layout(("n_rules", 1), ("scale", 1), ("norm", 1))  # BasisState.s: rules in use, scale, |W|_F
N_RULES, SCALE, NORM = BASIS.at("n_rules", "scale", "norm")


def basis_params(params: AdaptiveParams, imp: ImpedanceParams, dt: float, normalized: bool) -> BasisK:
    pb0, pb1 = lyapunov_gain(imp, params.lyapunov_q)
    return BasisK(1.0 / (2.0 * params.width * params.width), params.radius * params.radius,
                  params.centres == "cluster", params.max_rules, normalized, pb0, pb1,
                  params.gamma, params.nu, dt)  # fmt: skip


def basis_state(params: AdaptiveParams) -> BasisState:
    """An empty network, or the grid's rules with zero weights."""
    r = params.max_rules
    r4 = -(-r // VECTOR) * VECTOR
    st = BasisState(np.zeros((4, r4)), np.zeros((r, 2)), np.zeros(r4), np.array([0.0, 1.0, 0.0]))
    if params.centres == "grid":
        axes = [np.linspace(lo, hi, params.grid_points) for lo, hi in zip(params.grid_min, params.grid_max)]
        for i, c in enumerate(itertools.product(*axes)):
            st.centres[:, i] = [float(v) for v in c]
        st.s[N_RULES] = params.grid_points**4
    return st


VECTOR = 4  # doubles a SIMD vector holds (AVX2); the rule arrays' capacity is a multiple of it


@kernel(divide_unchecked=True)
def memberships(cen: np.ndarray, h: np.ndarray, z: Vec4, n: int, inv2b2: float) -> float:
    """h_i = exp(-|z - a_i|^2 / (2 b^2)) of the first ``n`` rules (centres ``cen`` (4, R4),
    into ``h`` (R4,)), computed over whole vectors of VECTOR rules; ``inv2b2`` = 1/(2 b^2).
    Returns the least |z - a_i|^2. A kernel of its own, so that the division inside ``exp``
    (never by zero) carries no zero check: its loops vectorize."""
    z0, z1, z2, z3 = z
    m = -(-n // VECTOR) * VECTOR
    for i in range(m):  # the squared distances into h first: simple loops vectorize, one fused does not
        a, b, c, d = z0 - cen[0, i], z1 - cen[1, i], z2 - cen[2, i], z3 - cen[3, i]
        h[i] = a * a + b * b + c * c + d * d
    # The least of the first n as four running minima (independent chains, one vector), then
    # the least of those: a distance is +0, > 0 or NaN (never -0, never a winner), so any
    # grouping gives one running minimum's value (one chain of n was ~6 % of the samples here).
    d0 = d1 = d2 = d3 = math.inf
    n4 = n - n % VECTOR
    for i in range(0, n4, VECTOR):
        d0 = h[i] if h[i] < d0 else d0
        d1 = h[i + 1] if h[i + 1] < d1 else d1
        d2 = h[i + 2] if h[i + 2] < d2 else d2
        d3 = h[i + 3] if h[i + 3] < d3 else d3
    for i in range(n4, n):
        d0 = h[i] if h[i] < d0 else d0
    d0 = d1 if d1 < d0 else d0
    d2 = d3 if d3 < d2 else d2
    dmin = d2 if d2 < d0 else d0
    for i in range(m):
        h[i] = exp(-h[i] * inv2b2)
    return dmin


@kernel(inline=True)
def basis_output(k: BasisK, st: BasisState, z: Vec4) -> Vec2:
    """F = W^T Phi(z), (2,) [N]; grows a rule first when clustering says so."""
    z0, z1, z2, z3 = z
    cen, h = st.centres, st.h
    n = int(st.s[N_RULES])
    dmin = memberships(cen, h, z, n, k.inv2b2)
    if k.cluster and dmin > k.r2 and n < k.max_rules:
        cen[0, n], cen[1, n], cen[2, n], cen[3, n] = z0, z1, z2, z3
        st.w[n, 0] = st.w[n, 1] = 0.0
        h[n] = 1.0
        n += 1
        st.s[N_RULES] = n
    scale = 1.0
    if k.normalized:
        total = 0.0
        for i in range(n):
            total += h[i]
        scale = 1.0 / total if total > 1e-300 else 0.0
    st.s[SCALE] = scale
    f0 = f1 = 0.0
    w = st.w
    for i in range(n):
        f0 += w[i, 0] * h[i]
        f1 += w[i, 1] * h[i]
    return (f0 * scale, f1 * scale)


@kernel(inline=True)
def basis_adapt(k: BasisK, st: BasisState, e: Vec2, de: Vec2) -> float:
    """One Euler step of dW/dt with the Phi of the last output; returns |W|_F [N]."""
    pb0, pb1 = k.pb0, k.pb1
    s0 = e[0] * pb0[0] + e[1] * pb0[1] + de[0] * pb0[2] + de[1] * pb0[3]
    s1 = e[0] * pb1[0] + e[1] * pb1[1] + de[0] * pb1[2] + de[1] * pb1[3]
    g = k.dt * k.gamma
    keep = 1.0 - g * k.nu * math.sqrt(e[0] * e[0] + e[1] * e[1] + de[0] * de[0] + de[1] * de[1])
    scale = st.s[SCALE]
    a0, a1 = g * scale * s0, g * scale * s1
    w, h = st.w, st.h
    sq = 0.0
    for i in range(int(st.s[N_RULES])):
        x = keep * w[i, 0] + a0 * h[i]
        y = keep * w[i, 1] + a1 * h[i]
        w[i, 0], w[i, 1] = x, y
        sq += x * x + y * y
    norm = math.sqrt(sq)
    st.s[NORM] = norm
    return norm


class AdaptiveBasis:
    """Gaussian-rule compensator with the paper's adaptive law; ``normalized`` = ANFIS.

    A handle on ``BasisK`` and a ``BasisState``; ``centres`` and ``w`` are views
    of the rules in use."""

    def __init__(self, params: AdaptiveParams, imp: ImpedanceParams, dt: float, normalized: bool) -> None:
        self.k = basis_params(params, imp, dt, normalized)
        self.st = basis_state(params)

    @property
    def centres(self) -> np.ndarray:
        """Rule centres in use, (n, 4)."""
        return self.st.centres[:, : int(self.st.s[N_RULES])].T

    @property
    def w(self) -> np.ndarray:
        """Weights of the rules in use, (n, 2) [N] (writable view)."""
        return self.st.w[: int(self.st.s[N_RULES])]

    def output(self, z: Vec4) -> Vec2:
        """F = W^T Phi(z), (2,) [N]; grows a rule first when clustering says so."""
        return basis_output(self.k, self.st, z)

    def adapt(self, e: Vec2, de: Vec2) -> None:
        """One Euler step of dW/dt with the Phi of the last ``output`` call."""
        basis_adapt(self.k, self.st, e, de)

    def weight_norm(self) -> float:
        """Frobenius norm of W [N] after the last ``adapt``."""
        return float(self.st.s[NORM])
