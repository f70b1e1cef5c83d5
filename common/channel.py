"""The channel's impairment model: what happens to one packet (SPEC section 5).

``impair(packet, now, rng, params)`` is pure: the same packet, time, generator
state and parameters give the same fate. Default: delay T = |X|,
X ~ N(0.1 s, 0.01 s), drawn independently per packet and per direction (the
caller owns one generator per direction); packets may therefore overtake each
other, as in the paper and in netem with jitter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from scipy import special, stats

DELAY_MODELS = ("normal", "constant", "uniform", "truncnormal")


@dataclass(frozen=True)
class DelayParams:
    """Per-packet delay model [s].

    normal: |N(mean, std)| (the paper's); constant: mean; uniform: U[low, high);
    truncnormal: N(mean, std) truncated to [low, high].
    """

    model: Literal["normal", "constant", "uniform", "truncnormal"] = "normal"
    mean: float = 0.1
    std: float = 0.01
    low: float = 0.0
    high: float = 0.2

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

    def distribution(self) -> stats.rv_continuous | None:
        """The configured delay law as a frozen scipy distribution (None if constant)."""
        if self.model == "normal" and self.std > 0.0:
            return stats.foldnorm(self.mean / self.std, scale=self.std)
        if self.model == "uniform":
            return stats.uniform(self.low, self.high - self.low)
        if self.model == "truncnormal":
            a, b = (self.low - self.mean) / self.std, (self.high - self.mean) / self.std
            return stats.truncnorm(a, b, loc=self.mean, scale=self.std)
        return None


@dataclass(frozen=True)
class LinkParams:
    """One direction of the channel: delay model and Bernoulli loss probability."""

    delay: DelayParams = field(default_factory=DelayParams)
    loss: float = 0.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.loss <= 1.0:
            raise ValueError(f"loss: must be a probability in [0, 1], got {self.loss!r}")


def draw_delay(p: DelayParams, rng: np.random.Generator) -> float:
    """One delay [s] from the model ``p``, using ``rng`` only."""
    if p.model == "normal":
        return abs(float(rng.normal(p.mean, p.std))) if p.std > 0.0 else p.mean
    if p.model == "constant":
        return p.mean
    if p.model == "uniform":
        return float(rng.uniform(p.low, p.high))
    # truncnormal by inverting the CDF between the bounds: no rejection loop.
    lo = special.ndtr((p.low - p.mean) / p.std)
    hi = special.ndtr((p.high - p.mean) / p.std)
    u = lo + (hi - lo) * float(rng.random())
    return min(p.high, max(p.low, p.mean + p.std * float(special.ndtri(u))))


def impair(packet: bytes, now: float, rng: np.random.Generator, params: LinkParams) -> float | None:
    """Delivery time [s] of ``packet`` sent at ``now`` [s], or None if it is lost.

    The packet's content does not matter to these models yet; it is an
    argument so that size- and content-dependent impairments fit the same call.
    """
    if params.loss > 0.0 and float(rng.random()) < params.loss:
        return None
    return now + draw_delay(params.delay, rng)
