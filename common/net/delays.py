"""The delay laws of a channel direction, with tc-netem as the reference.

``DelayParams.model``: ``normal`` |N(mean, std)| (the paper's, default),
``constant``, ``uniform`` U[low, high), ``truncnormal`` N(mean, std) on
[low, high], ``pareto`` and ``paretonormal`` heavy tails (mean + std * Z,
Z a standardized Pareto of shape ``pareto_shape``, or 0.25 N + 0.75 Pareto
rescaled to unit variance, as netem's tables mix them; clipped at 0 like
netem), ``ou``: a smooth Gauss-Markov delay process (a critically damped
2nd-order Ornstein-Uhlenbeck: mean, stationary std, time constant
``ou_tau``) whose rate of change is bounded by ``max_rate`` < 1, as the
paper's stability analysis assumes (dT/dt <= d < 1), and ``trace``: replay
of recorded delays. netem-style ``correlation`` C smooths the uniform
behind each draw: next = (1 - C) rnd + C last (it shrinks the spread, as
in netem).

All draws come from the generator the caller passes; nothing here reads a
clock or a file (a ``trace`` law's delays are given as an argument, ``Traces``).
``common.net.link.LinkModel`` applies these laws packet by packet.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import lru_cache, partial
from types import ModuleType
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

if TYPE_CHECKING:  # scipy.stats is imported only where a law is evaluated: ~2 s of a process's start-up
    from scipy import stats


ERF_ONE = 6.0  # scipy.special.erf(u) == 1.0 exactly for every u >= this (tested; it is from ~5.9216 on)


@lru_cache(maxsize=1)
def special() -> ModuleType:
    """``scipy.special``, imported on first use: ~0.3 s of start-up that a side process, which
    draws no delays, does not pay (the channel process loads it before its loop)."""
    from scipy import special as sp

    return sp


@dataclass(frozen=True)
class DelayParams:
    """Per-packet delay model; every time in seconds."""

    model: str = "normal"  # a law of LAWS, or one of STATEFUL
    mean: float = 0.1
    std: float = 0.01
    low: float = 0.0
    high: float = 0.2
    correlation: float = 0.0
    pareto_shape: float = 3.0
    ou_tau: float = 0.5
    max_rate: float = 0.5
    trace_file: str = ""
    trace_loop: bool = True

    def __post_init__(self) -> None:
        if self.model not in DELAY_MODELS:
            raise ValueError(f"model: must be one of {', '.join(map(repr, DELAY_MODELS))}, got {self.model!r}")
        if not (math.isfinite(self.mean) and self.mean >= 0.0):
            raise ValueError(f"mean: must be a finite delay >= 0 s, got {self.mean!r}")
        if not (math.isfinite(self.std) and self.std >= 0.0):
            raise ValueError(f"std: must be finite and >= 0 s, got {self.std!r}")
        if self.model in ("uniform", "truncnormal") and not 0.0 <= self.low < self.high < math.inf:
            raise ValueError(f"low/high: need 0 <= low < high, got {self.low!r}, {self.high!r}")
        if self.model == "truncnormal" and self.std == 0.0:
            raise ValueError("std: must be > 0 for the truncnormal model")
        if not 0.0 <= self.correlation < 1.0:
            raise ValueError(f"correlation: must be in [0, 1), got {self.correlation!r}")
        if not self.pareto_shape > 2.0:
            raise ValueError(f"pareto_shape: must be > 2 (finite variance), got {self.pareto_shape!r}")
        if not self.ou_tau > 0.0:
            raise ValueError(f"ou_tau: must be > 0 s, got {self.ou_tau!r}")
        if not 0.0 < self.max_rate < 1.0:
            raise ValueError(f"max_rate: the delay's rate of change bound must be in (0, 1), got {self.max_rate!r}")
        if self.model == "trace" and not self.trace_file:
            raise ValueError("trace_file: the trace model needs a file of delays (one per line, seconds)")

    def practical_max(self) -> float | None:
        """A delay [s] the model stays below in practice: its hard limit where it has one
        (constant, uniform, truncated normal), mean + 4 std for the normal; None for
        the heavy tails, OU and traces, which have no such bound."""
        if self.model == "constant":
            return self.mean
        if self.model == "uniform":
            return self.high
        if self.model == "truncnormal":
            return min(self.high, self.mean + 4.0 * self.std)
        if self.model == "normal":
            return self.mean + 4.0 * self.std
        return None

    def distribution(self) -> stats.rv_continuous | None:
        """The configured marginal law as a frozen scipy distribution, where it has a closed form.

        None for constant, the heavy-tail mixtures, OU (its marginal is the
        normal only without the rate bound) and traces; and for any model with
        correlation (the marginal then narrows). Cached per parameter set (a
        frozen scipy law costs ~0.7 ms to build; it is only ever evaluated).
        """
        return _distribution(self)

    def cdf(self) -> Callable[[np.ndarray], np.ndarray] | None:
        """The cdf of ``distribution()`` (None where that is None). For the paper's
        |N(mean, std)| it is ``foldnorm_cdf``: scipy's bits at half the cost (a sweep run
        evaluates it on ~20,000 delays each way)."""
        if self.model == "normal" and self.std > 0.0 and self.correlation == 0.0:
            return partial(foldnorm_cdf, self.mean / self.std, self.std)
        dist = self.distribution()
        return None if dist is None else dist.cdf


def foldnorm_cdf(c: float, scale: float, x: np.ndarray) -> np.ndarray:
    """``scipy.stats.foldnorm(c, scale=scale).cdf(x)``, the same bits (tested), without its
    generic argument handling: 0 at and below 0, 1 at +inf, NaN for NaN; ``x`` (n,) [s]."""
    erf, r2 = special().erf, math.sqrt(2.0)
    z = np.asarray(x, dtype=float) / scale
    below = erf((z - c) / r2)
    if c == 0.0:  # z - 0 and z + 0 are the same numbers (but at -0, which is set to 0 below)
        above = below
    else:
        # erf is exactly 1 from ERF_ONE on (tested): the mirror term of a law far from 0,
        # as the paper's 0.1 s against 0.01 s is, costs nothing (~40 % of the call).
        u = (z + c) / r2
        near = u < ERF_ONE  # False for NaN, which stays NaN through ``below``
        if near.all():
            above = erf(u)
        else:
            above = np.ones_like(u)
            if near.any():
                above[near] = erf(u[near])
    out = 0.5 * (below + above)
    out[z <= 0.0] = 0.0
    return out


@lru_cache(maxsize=64)
def _distribution(d: DelayParams) -> stats.rv_continuous | None:
    from scipy import stats

    if d.correlation > 0.0:
        return None
    if d.model == "normal" and d.std > 0.0:
        return stats.foldnorm(d.mean / d.std, scale=d.std)
    if d.model == "uniform":
        return stats.uniform(d.low, d.high - d.low)
    if d.model == "truncnormal":
        a, b = (d.low - d.mean) / d.std, (d.high - d.mean) / d.std
        return stats.truncnorm(a, b, loc=d.mean, scale=d.std)
    return None


def standard_pareto(u: float, shape: float) -> float:
    """A Pareto(shape) variate from a uniform ``u``, standardized to mean 0, variance 1."""
    xm = 1.0
    x = xm / (1.0 - u) ** (1.0 / shape)
    mean = shape * xm / (shape - 1.0)
    sd = xm / (shape - 1.0) * math.sqrt(shape / (shape - 2.0))
    return (x - mean) / sd


# ---------------------------------------------------------------- the laws
# A memoryless law is two functions of its parameters: ``sample(p, rng, n)`` draws n independent
# delays [s] (one float for n = None), and ``quantile(p, u)`` is the delay at the uniforms ``u``
# (its inverse cdf, on as many uniforms as it takes), which netem-style correlation feeds with
# smoothed uniforms (``common.net.link.LinkModel``). The live channel and the offline plan call
# them: one definition of each law.


class Law(NamedTuple):
    """A memoryless delay law. ``vectorizes``: ``sample(p, rng, n)`` is, bit for bit, the n delays
    of n calls ``sample(p, rng, None)`` (one generator call a delay), so a whole run's delays may
    be drawn at once (``common.sim.linkplan``)."""

    sample: Callable[[DelayParams, np.random.Generator, int | None], Any]
    quantile: Callable[[DelayParams, tuple[float, ...]], float]
    uniforms: int = 1
    vectorizes: bool = False


def _const(v: float, n: int | None) -> Any:
    return v if n is None else np.full(n, v)


def _by_quantile(p: DelayParams, rng: np.random.Generator, n: int | None) -> float:
    """One delay by inverting the cdf at a fresh uniform (the laws of one uniform a draw)."""
    if n is not None:
        raise ValueError(f"{p.model} delays are drawn one at a time")
    return LAWS[p.model].quantile(p, (float(rng.random()),))


def _normal_sample(p: DelayParams, rng: np.random.Generator, n: int | None) -> Any:
    """|N(mean, std)|: the paper's law."""
    return np.abs(rng.normal(p.mean, p.std, n)) if p.std > 0.0 else _const(p.mean, n)


def _normal_quantile(p: DelayParams, u: tuple[float, ...]) -> float:
    return abs(p.mean + p.std * float(special().ndtri(u[0])))


def _truncnormal_quantile(p: DelayParams, u: tuple[float, ...]) -> float:
    """N(mean, std) on [low, high], by inverting the cdf between the bounds: no rejection loop."""
    sp = special()
    lo, hi = sp.ndtr((p.low - p.mean) / p.std), sp.ndtr((p.high - p.mean) / p.std)
    return min(p.high, max(p.low, p.mean + p.std * float(sp.ndtri(lo + (hi - lo) * u[0]))))


def _pareto_quantile(p: DelayParams, u: tuple[float, ...]) -> float:
    return max(0.0, p.mean + p.std * standard_pareto(u[0], p.pareto_shape))


PARETONORMAL_SCALE = math.sqrt(0.25**2 + 0.75**2)  # 0.25 N + 0.75 P has this std


def _paretonormal_sample(p: DelayParams, rng: np.random.Generator, n: int | None) -> float:
    """mean + std * (0.25 N + 0.75 P) / PARETONORMAL_SCALE, clipped at 0, as netem's tables mix them."""
    if n is not None:
        raise ValueError("paretonormal delays are drawn one at a time")
    z = 0.25 * float(rng.standard_normal()) + 0.75 * standard_pareto(float(rng.random()), p.pareto_shape)
    return max(0.0, p.mean + p.std * z / PARETONORMAL_SCALE)


def _paretonormal_quantile(p: DelayParams, u: tuple[float, ...]) -> float:
    z = 0.25 * float(special().ndtri(u[0])) + 0.75 * standard_pareto(u[1], p.pareto_shape)
    return max(0.0, p.mean + p.std * z / PARETONORMAL_SCALE)


LAWS: dict[str, Law] = {
    "normal": Law(_normal_sample, _normal_quantile, vectorizes=True),
    "constant": Law(lambda p, rng, n: _const(p.mean, n), lambda p, u: p.mean, vectorizes=True),
    "uniform": Law(lambda p, rng, n: rng.uniform(p.low, p.high, n), lambda p, u: p.low + (p.high - p.low) * u[0],
                   vectorizes=True),
    "truncnormal": Law(_by_quantile, _truncnormal_quantile),
    "pareto": Law(_by_quantile, _pareto_quantile),
    "paretonormal": Law(_paretonormal_sample, _paretonormal_quantile, uniforms=2),
}  # fmt: skip
# Laws with a state of their own, which ``common.net.link.LinkModel`` keeps: a smooth delay
# process, and recorded delays replayed.
STATEFUL = ("ou", "trace")


def draw_delay(p: DelayParams, rng: np.random.Generator) -> float:
    """One independent delay [s] of a memoryless law (no correlation, no OU, no trace)."""
    law = LAWS.get(p.model)
    if law is None:
        raise ValueError(f"{p.model} delays have state; use common.net.link.LinkModel")
    return float(law.sample(p, rng, None))


DELAY_MODELS = (*LAWS, *STATEFUL)

Traces = Mapping[str, np.ndarray]
"""The recorded delays [s] of each direction (``"m2s"``, ``"s2m"``) whose law is ``trace``:
read from the file its ``trace_file`` names by the shell (``common.runtime.configfile``)."""


def trace_of(traces: Traces, direction: str, d: DelayParams) -> np.ndarray | None:
    """The recorded delays a direction's law ``d`` replays (None unless it is ``trace``); a
    ValueError naming the key when ``traces`` lacks them."""
    if d.model != "trace":
        return None
    if direction not in traces:
        raise ValueError(f"channel.{direction}.delay.trace_file: the trace law replays recorded delays, and none "
                         f"were given for {direction} (common.runtime.configfile.delay_traces reads them)")  # fmt: skip
    return traces[direction]
