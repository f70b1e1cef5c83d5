"""One channel direction: its parameters (``LinkParams``) and its impairment, packet by packet.

Per direction, beside the delay law (``common.net.delays``):

- loss: ``bernoulli`` with probability ``loss`` and ``loss_correlation`` (a
  2-state Markov chain that keeps the mean rate; netem's smoothing does
  not), or ``gilbert_elliott`` (netem's ``gemodel p r 1-h 1-k``: p
  good->bad, r bad->good, loss 1-h in bad, 1-k in good);
- ``duplicate`` (a clone with its own delay draw), ``corrupt`` (one bit of
  one random byte flipped: the codec's CRC must catch it), ``order``
  ``independent`` (packets overtake each other, as netem with jitter) or
  ``fifo`` (never), ``rate`` [bytes/s] serialization with send times chained,
  and ``limit`` packets in flight (netem's queue limit; more are dropped).

``LinkModel(params).fate(packet, now, rng)`` decides what happens to one
packet handed to the channel at ``now`` [s]: dropped (with a cause) or
delivered once or twice (a duplicate), possibly corrupted, each delivery at
its due time. The model holds only the state the laws need (the last
correlated draws, the Gilbert-Elliott state, the OU delay, the serializer's
busy-until time, the FIFO horizon, the due times in flight, a trace index);
randomness comes only from ``rng`` and time only from ``now``, so the same
inputs give the same fates, offline and live.

Order of decisions, as in netem's enqueue: loss, queue limit, corruption,
delay (rate serialization, then the delay law, then FIFO), duplication (the
clone gets its own delay draw).
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field
from typing import Literal, NamedTuple

import numpy as np

from common.net.delays import LAWS, DelayParams, draw_delay

LOSS_MODELS = ("bernoulli", "gilbert_elliott")


def _prob(name: str, v: float) -> None:
    if not 0.0 <= v <= 1.0:
        raise ValueError(f"{name}: must be a probability in [0, 1], got {v!r}")


@dataclass(frozen=True)
class LinkParams:
    """One direction of the channel (see the module docstring); times in s, ``rate`` in bytes/s."""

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


class Delivery(NamedTuple):
    due: float  # when it leaves the channel [s]
    data: bytes  # what leaves (corrupted, if ``corrupted``)
    delay: float  # due - send time [s]
    copy: bool  # a duplicate made by the channel
    corrupted: bool


class Fate(NamedTuple):
    deliveries: tuple[Delivery, ...]
    dropped: str | None  # "loss" or "queue_full" when nothing is delivered


def flip_one_bit(data: bytes, rng: np.random.Generator) -> bytes:
    """netem's corruption: one bit of one random byte."""
    if not data:
        return data
    b = bytearray(data)
    i = int(rng.integers(len(b)))
    b[i] ^= 1 << int(rng.integers(8))
    return bytes(b)


class LinkModel:
    """The impairment of one direction; ``params`` may be replaced while running."""

    def __init__(self, params: LinkParams, trace: np.ndarray | None = None) -> None:
        self.params = params
        self.trace = trace
        if params.delay.model == "trace" and (trace is None or len(trace) == 0):
            raise ValueError("trace: the trace delay model needs a non-empty array of delays")
        self._u_last = [0.5] * max(law.uniforms for law in LAWS.values())  # a law's correlated uniforms
        self._ge_bad = False
        self._ou: float | None = None
        self._ou_v = 0.0
        self._ou_t = 0.0
        self._lost_last = False
        self._trace_i = 0
        self._busy_until = -math.inf
        self._fifo_due = -math.inf
        self._in_flight: list[float] = []

    # ------------------------------------------------------------ draws

    def _uniform(self, rng: np.random.Generator, slot: int) -> float:
        u = float(rng.random())
        c = self.params.delay.correlation
        if c > 0.0:
            u = (1.0 - c) * u + c * self._u_last[slot]
            self._u_last[slot] = u
        return min(max(u, 1e-12), 1.0 - 1e-12)

    def draw_delay(self, now: float, rng: np.random.Generator) -> float:
        """The next delay of the configured law [s] (>= 0)."""
        p: DelayParams = self.params.delay
        if p.model == "ou":
            return self._ou_delay(now, rng)
        if p.model == "trace":
            tr = self.trace
            i = self._trace_i
            d = float(tr[i % len(tr)] if p.trace_loop else tr[min(i, len(tr) - 1)])
            self._trace_i = i + 1
            return max(0.0, d)
        if p.correlation == 0.0:
            return draw_delay(p, rng)
        law = LAWS[p.model]
        return law.quantile(p, tuple(self._uniform(rng, i) for i in range(law.uniforms)))

    def _ou_delay(self, now: float, rng: np.random.Generator) -> float:
        """A smooth Gauss-Markov delay: critically damped 2nd-order, T'' = -(T - mean)/tau^2 - 2 T'/tau + w.

        Its stationary std is ``std`` and its rate T' has std std/tau, so the
        rate bound |dT/dt| <= max_rate (enforced by clipping T') is rarely
        active and does not distort the law; a first-order OU cannot do this
        (its increments grow like sqrt(dt), so any rate bound would clip it
        at every packet). Integrated over the time since the last packet in
        steps of at most tau/50.
        """
        p = self.params.delay
        tau, sd = p.ou_tau, p.std
        if self._ou is None:
            self._ou = p.mean + sd * float(rng.standard_normal())
            self._ou_v = min(p.max_rate, max(-p.max_rate, sd / tau * float(rng.standard_normal())))
            self._ou_t = now
            return max(0.0, self._ou)
        dt = max(0.0, now - self._ou_t)
        n = max(1, math.ceil(dt / (tau / 50.0)))
        h = dt / n
        noise = math.sqrt(4.0 * sd * sd / tau**3 * h)
        x, v = self._ou, self._ou_v
        for _ in range(n):
            v += (-(x - p.mean) / (tau * tau) - 2.0 * v / tau) * h + noise * float(rng.standard_normal())
            v = min(p.max_rate, max(-p.max_rate, v))
            x += v * h
        self._ou, self._ou_v, self._ou_t = x, v, now
        return max(0.0, x)

    def _lost(self, rng: np.random.Generator) -> bool:
        p = self.params
        if p.loss_model == "gilbert_elliott":
            # netem's loss_gilb_ell: the loss draw uses the state the packet found.
            if self._ge_bad:
                if float(rng.random()) < p.ge_r:
                    self._ge_bad = False
                return float(rng.random()) < p.ge_1_h
            if float(rng.random()) < p.ge_p:
                self._ge_bad = True
            return float(rng.random()) < p.ge_1_k
        if p.loss <= 0.0:
            return False
        q = p.loss
        if p.loss_correlation > 0.0:
            # A 2-state Markov chain with stationary loss rate `loss` and lag-1
            # correlation `loss_correlation` (netem's smoothing would also lower the rate).
            rho = p.loss_correlation
            q = q + rho * (1.0 - q) if self._lost_last else q * (1.0 - rho)
        self._lost_last = float(rng.random()) < q
        return self._lost_last

    def _due(self, now: float, size: int, rng: np.random.Generator) -> float:
        p = self.params
        start = now
        if p.rate > 0.0:  # serialization at `rate`, send times chained
            start = max(now, self._busy_until) + size / p.rate
            self._busy_until = start
        due = start + self.draw_delay(now, rng)
        if p.order == "fifo":
            due = max(due, self._fifo_due)
            self._fifo_due = due
        return due

    # ------------------------------------------------------------ the decision

    def fate(self, packet: bytes, now: float, rng: np.random.Generator) -> Fate:
        """What happens to ``packet`` handed to the channel at ``now`` [s]."""
        p = self.params
        if self._lost(rng):
            return Fate((), "loss")
        flight = self._in_flight
        while flight and flight[0] <= now:
            heapq.heappop(flight)
        if p.limit and len(flight) >= p.limit:
            return Fate((), "queue_full")
        corrupted = p.corrupt > 0.0 and float(rng.random()) < p.corrupt
        data = flip_one_bit(packet, rng) if corrupted else packet
        due = self._due(now, len(packet), rng)
        heapq.heappush(flight, due)
        out = [Delivery(due, data, due - now, False, corrupted)]
        if p.duplicate > 0.0 and float(rng.random()) < p.duplicate and not (p.limit and len(flight) >= p.limit):
            due2 = self._due(now, len(packet), rng)
            heapq.heappush(flight, due2)
            out.append(Delivery(due2, data, due2 - now, True, corrupted))
        return Fate(tuple(out), None)
