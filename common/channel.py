"""Channel parameters and delay laws, with tc-netem as the reference (SPEC section 5).

Per direction (``LinkParams``):

- delay (``DelayParams``): ``normal`` |N(mean, std)| (the paper's, default),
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
- loss: ``bernoulli`` with probability ``loss`` and ``loss_correlation`` (a
  2-state Markov chain that keeps the mean rate; netem's smoothing does
  not), or ``gilbert_elliott`` (netem's ``gemodel p r 1-h 1-k``: p
  good->bad, r bad->good, loss 1-h in bad, 1-k in good);
- ``duplicate`` (a clone with its own delay draw), ``corrupt`` (one bit of
  one random byte flipped: the codec's CRC must catch it), ``order``
  ``independent`` (packets overtake each other, as netem with jitter) or
  ``fifo`` (never), ``rate`` [bytes/s] serialization with send times chained,
  and ``limit`` packets in flight (netem's queue limit; more are dropped).

All draws come from the generator the caller passes; nothing here reads a
clock. ``common.linkmodel.LinkModel`` applies these parameters packet by packet.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache, partial
from types import ModuleType
from typing import TYPE_CHECKING, Literal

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


DELAY_MODELS = ("normal", "constant", "uniform", "truncnormal", "pareto", "paretonormal", "ou", "trace")
LOSS_MODELS = ("bernoulli", "gilbert_elliott")
DelayModel = Literal["normal", "constant", "uniform", "truncnormal", "pareto", "paretonormal", "ou", "trace"]


def _prob(name: str, v: float) -> None:
    if not 0.0 <= v <= 1.0:
        raise ValueError(f"{name}: must be a probability in [0, 1], got {v!r}")


@dataclass(frozen=True)
class DelayParams:
    """Per-packet delay model; every time in seconds."""

    model: DelayModel = "normal"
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
            raise ValueError(f"model: must be one of {', '.join(DELAY_MODELS)}, got {self.model!r}")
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


@dataclass(frozen=True)
class LinkParams:
    """One direction of the channel (see the module docstring)."""

    delay: DelayParams = field(default_factory=DelayParams)
    loss_model: Literal["bernoulli", "gilbert_elliott"] = "bernoulli"
    loss: float = 0.0
    loss_correlation: float = 0.0
    ge_p: float = 0.0
    ge_r: float = 1.0
    ge_1_h: float = 1.0
    ge_1_k: float = 0.0
    duplicate: float = 0.0
    corrupt: float = 0.0
    order: Literal["independent", "fifo"] = "independent"
    rate: float = 0.0
    limit: int = 1000

    def __post_init__(self) -> None:
        if self.loss_model not in LOSS_MODELS:
            raise ValueError(f"loss_model: must be one of {', '.join(LOSS_MODELS)}, got {self.loss_model!r}")
        for name in ("loss", "ge_p", "ge_r", "ge_1_h", "ge_1_k", "duplicate", "corrupt"):
            _prob(name, getattr(self, name))
        if not 0.0 <= self.loss_correlation < 1.0:
            raise ValueError(f"loss_correlation: must be in [0, 1), got {self.loss_correlation!r}")
        if self.order not in ("independent", "fifo"):
            raise ValueError(f"order: must be 'independent' or 'fifo', got {self.order!r}")
        if not (math.isfinite(self.rate) and self.rate >= 0.0):
            raise ValueError(f"rate: must be >= 0 bytes/s (0 = unlimited), got {self.rate!r}")
        if self.limit < 0:
            raise ValueError(f"limit: must be >= 0 packets in flight (0 = unlimited), got {self.limit!r}")


def standard_pareto(u: float, shape: float) -> float:
    """A Pareto(shape) variate from a uniform ``u``, standardized to mean 0, variance 1."""
    xm = 1.0
    x = xm / (1.0 - u) ** (1.0 / shape)
    mean = shape * xm / (shape - 1.0)
    sd = xm / (shape - 1.0) * math.sqrt(shape / (shape - 2.0))
    return (x - mean) / sd


def draw_delay(p: DelayParams, rng: np.random.Generator) -> float:
    """One independent delay [s] of the memoryless laws (no correlation, no OU, no trace)."""
    if p.model == "normal":
        return abs(float(rng.normal(p.mean, p.std))) if p.std > 0.0 else p.mean
    if p.model == "constant":
        return p.mean
    if p.model == "uniform":
        return float(rng.uniform(p.low, p.high))
    if p.model == "truncnormal":
        # by inverting the CDF between the bounds: no rejection loop
        sp = special()
        lo = sp.ndtr((p.low - p.mean) / p.std)
        hi = sp.ndtr((p.high - p.mean) / p.std)
        u = lo + (hi - lo) * float(rng.random())
        return min(p.high, max(p.low, p.mean + p.std * float(sp.ndtri(u))))
    if p.model == "pareto":
        return max(0.0, p.mean + p.std * standard_pareto(float(rng.random()), p.pareto_shape))
    if p.model == "paretonormal":
        z = 0.25 * float(rng.standard_normal()) + 0.75 * standard_pareto(float(rng.random()), p.pareto_shape)
        return max(0.0, p.mean + p.std * z / math.sqrt(0.25**2 + 0.75**2))
    raise ValueError(f"{p.model} delays have state; use common.linkmodel.LinkModel")


def load_delay_trace(path: str) -> np.ndarray:
    """Delays [s] for the ``trace`` model: a text file, one delay per line (or the first
    comma-separated column); ``#`` comments and blank lines are skipped."""
    values = []
    try:
        with open(path, encoding="utf-8") as f:
            for n, line in enumerate(f, start=1):
                text = line.split("#", 1)[0].strip()
                if not text:
                    continue
                try:
                    v = float(text.split(",", 1)[0])
                except ValueError:
                    raise ValueError(f"{path}:{n}: not a delay in seconds: {text!r}") from None
                if not (math.isfinite(v) and v >= 0.0):
                    raise ValueError(f"{path}:{n}: delays must be finite and >= 0, got {v!r}")
                values.append(v)
    except OSError as err:
        raise ValueError(f"cannot read the delay trace {path}: {err.strerror}") from None
    if not values:
        raise ValueError(f"{path}: the delay trace holds no delays")
    return np.array(values)
