"""Tracking, force, observer and channel metrics of a run (docs/metrics.md).

All are RMS over the run's ticks of a Euclidean norm (units in the key):

- ``*_impedance_rmse_m``: |x - x_ideal|, with x_ideal = x_d + e_ideal (x_d the side's own
  reference: the planned path, or the delayed master under position-force) and
  e_ideal the exact response of H e'' + B e' + K e = f_ext to the side's own
  measured f_ext, started from the side's initial error. This, not |x - x_d|,
  is the tracking error of an impedance controller.
- ``master_slave_rmse_m``: |x_m - x_s| at the same instant.
- ``force_rmse_n``: |F_s_hat - f_e|: the reflected force the operator feels
  against the environment force the slave meets at the same instant.
- ``dob_rmse_nm``: |d_hat - d_lumped| on the slave (``master_dob_rmse_nm`` on
  the master), d_lumped being what a DOB on the nominal model should see:
  external d plus every model error (None without a DOB).
- ``*_tau_rms_nm``: control effort; ``*_weight_norm_final``: |W|_F at the end.
- ``delay_*_s``: the delays the channel applied, with a KS statistic and
  p-value against the configured law where it is continuous.

Beyond the paper:

- ``position_drift_m``: |mean of x_m(t - T) - x_s(t)| over the last quarter of
  the run, T the median master-to-slave delay (0 under ``paper``, where both
  sides follow x_d(t)): the offset that stays once the transport lag is taken
  out (what wave variables are known to leave).
- ``operator_energy_j`` = integral of f_h . dx_m (work the operator did on the
  master) and ``environment_energy_j`` = -integral of f_e . dx_s (work the slave
  did on its environment) [J].
- ``channel_energy_j`` and its running minimum ``channel_energy_min_j`` [J]: the
  energy that entered the channel through its two ports, master port
  -f_c . dx_m (f_c the force the channel puts on the master) plus slave port
  f_e . dx_sd (the velocity command it gives the slave; position-force, wave
  and tdpa) or -f_e . dx_s (the force it gives the slave: ``paper`` with the
  paper's environment; 0 with a physical one, which the channel does not carry). A
  passive channel keeps it >= 0 at all times; pd-damping couples joints, so
  None there.
- ``transparency`` (runs with the chirp operator): ``common.sim.transparency``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import lru_cache
from typing import Any

import numpy as np

from common.config import Config
from common.control.controller import CONTROLLERS
from common.control.impedance import ideal_error_trajectory
from common.jit import kernel
from common.net.delays import DelayParams
from common.quantiles import sorted_percentiles
from common.sim.result import KEEP_TICKS, LANES, SimResult
from common.sim.transparency import transparency


def rms_norm(v: np.ndarray) -> float:
    """sqrt(mean over rows of |row|^2) of ``v`` (N, w); NaN when empty."""
    if len(v) == 0:
        return float("nan")
    return float(np.sqrt(np.einsum("ij,ij->", v, v) / len(v)))


def impedance_error(
    cfg: Config, side: dict[str, np.ndarray], xd: np.ndarray, dxd: np.ndarray, periods: np.ndarray | None = None
) -> np.ndarray:
    """x - x_ideal, (N, 2) [m], for one side's log; ``periods`` (N,): ``tick_periods`` of its
    ticks' times when they may have gaps (default: one period each)."""
    e = side["x"] - xd
    if len(e) == 0:
        return e
    de0 = side["dx"][0] - dxd[0]
    e_ideal = ideal_error_trajectory(cfg.impedance, cfg.sim.dt, tuple(e[0]), tuple(de0), side["f_ext"], periods)
    return e - e_ideal


def tick_periods(t: np.ndarray, dt: float) -> np.ndarray | None:
    """How many periods ``dt`` [s] each tick of ``t`` (N,) [s] held until the next (the last: 1),
    (N,) int; None (the default: one period each) when that is every tick's, as in every
    offline run, or for fewer than two ticks."""
    if len(t) < 2 or _one_period_each(np.ascontiguousarray(t, dtype=float), dt):
        return None
    return np.append(np.maximum(1, np.round(np.diff(t) / dt)), 1).astype(int)


@kernel
def _one_period_each(t: np.ndarray, dt: float) -> bool:
    """Whether every gap of ``t`` (N,) [s], in periods ``dt`` [s] (numpy's diff, then the
    division), rounds to at most 1: below 1.5 (1.5 rounds to 2; NaN is not below)."""
    for i in range(len(t) - 1):  # noqa: SIM110 (compiled: no generator in all())
        if not (t[i + 1] - t[i]) / dt < 1.5:
            return False
    return True


def delay_stats(delays: np.ndarray, law: DelayParams) -> dict[str, Any]:
    """mean/std/p50/p99/count [s] of applied delays (n,), and a KS test against ``law``.

    A pure function of the delays' values and the law, so the last 2 * LANES are kept,
    keyed on the values' bytes (an exact match): the runs of a sweep that differ only in
    the controller share their channel's delays (``common.sim.lockstep.channel_plans``), and
    the sort and the KS test take ~1.7 ms a direction. Not kept beyond KEEP_TICKS delays."""
    key = _key(delays)
    return _delay_stats(delays, law) if key is None else dict(_kept_delay_stats(law, key))


def _key(delays: np.ndarray) -> bytes | None:
    """The exact key under which a function of the delays (n,) [s] is kept: their bytes;
    None beyond KEEP_TICKS delays (not kept)."""
    return None if len(delays) > KEEP_TICKS else np.ascontiguousarray(delays, dtype=float).tobytes()


@lru_cache(maxsize=2 * LANES)  # both directions of a batch's runs
def _kept_delay_stats(law: DelayParams, delays: bytes) -> dict[str, Any]:
    return _delay_stats(np.frombuffer(delays), law)


def _delay_stats(delays: np.ndarray, law: DelayParams) -> dict[str, Any]:
    out: dict[str, Any] = {"count": len(delays)}
    if len(delays) == 0:
        out.update(mean=None, std=None, p50=None, p99=None, ks_stat=None, ks_pvalue=None)
        return out
    ordered = np.sort(delays)  # once: the percentiles and the KS test both read it
    p50, p99 = sorted_percentiles(ordered, (50, 99))
    out.update(mean=float(np.mean(delays)), std=float(np.std(delays)), p50=p50, p99=p99)
    cdf = law.cdf()
    if cdf is None:
        out.update(ks_stat=None, ks_pvalue=None)
    else:
        d, p = ks_sorted(ordered, cdf)
        out.update(ks_stat=d, ks_pvalue=p)
    return out


def median_delay(delays: np.ndarray) -> float:
    """``np.median`` of the applied delays (n,) [s], kept like ``delay_stats`` (the runs
    that differ only in the controller share it; ~0.27 ms for 20,000 delays)."""
    key = _key(delays)
    return float(np.median(delays)) if key is None else _kept_median(key)


@lru_cache(maxsize=2 * LANES)
def _kept_median(delays: bytes) -> float:
    return float(np.median(np.frombuffer(delays)))


def ks_sorted(ordered: np.ndarray, cdf: Callable[[np.ndarray], np.ndarray]) -> tuple[float, float]:
    """Two-sided one-sample Kolmogorov-Smirnov statistic and exact p-value of the sorted
    sample ``ordered`` (n,) against ``cdf``: ``scipy.stats.kstest``'s numbers (tested
    equal), without its second sort and checks (a sweep computes two per run)."""
    from scipy import stats  # here: the channel process imports this module, and scipy.stats costs ~2 s

    n = len(ordered)
    f = cdf(ordered)
    d_plus = float(np.max(np.arange(1.0, n + 1.0) / n - f))
    d_minus = float(np.max(f - np.arange(0.0, n) / n))
    d = max(d_plus, d_minus)
    return d, float(np.clip(stats.kstwo.sf(d, n), 0.0, 1.0))


def compute(cfg: Config, r: SimResult) -> dict[str, Any]:
    """The metrics dict of one run (JSON-ready: NaN becomes None)."""
    m, s = r.master, r.slave
    has_dob = CONTROLLERS[r.controller].dob
    periods = tick_periods(r.t, cfg.sim.dt)  # one call for both sides: they share the ticks
    out: dict[str, Any] = {
        "slave_impedance_rmse_m": rms_norm(impedance_error(cfg, s, s["xd"], s["dxd"], periods)),
        "master_impedance_rmse_m": rms_norm(impedance_error(cfg, m, m["xd"], m["dxd"], periods)),
        "master_slave_rmse_m": rms_norm(m["x"] - s["x"]),
        "slave_path_rmse_m": rms_norm(s["x"] - r.xd),
        "force_rmse_n": rms_norm(m["f_coupling"] - s["f_coupling"]),
        "dob_rmse_nm": rms_norm(s["d_hat"] - s["d_true"]) if has_dob else None,
        "master_dob_rmse_nm": rms_norm(m["d_hat"] - m["d_true"]) if has_dob else None,
        "master_tau_rms_nm": rms_norm(m["tau"]),
        "slave_tau_rms_nm": rms_norm(s["tau"]),
        "master_weight_norm_final": float(m["w_norm"][-1]) if r.steps else None,
        "slave_weight_norm_final": float(s["w_norm"][-1]) if r.steps else None,
        "diverged": r.diverged,
        "diverged_reason": r.diverged_reason,
        "steps": r.steps,
        **exchange(cfg, r),
        "delay_m2s_s": delay_stats(r.delays_m2s[:, 1], cfg.channel.m2s.delay),
        "delay_s2m_s": delay_stats(r.delays_s2m[:, 1], cfg.channel.s2m.delay),
        "channel": r.channel,
        "receivers": r.receivers,
        "safety": r.safety,
    }
    h = cfg.coupling.human
    if h.model == "chirp" and r.steps > 1 and not r.diverged:
        out["transparency"] = transparency(r.t, m, s, np.asarray(h.amplitude, float), h.chirp_f0, h.chirp_f1)
    return _clean(out)


def exchange(cfg: Config, r: SimResult) -> dict[str, Any]:
    """Position drift and the energies at the ports (see the module docstring). Works on
    ticks with gaps (a live run that skipped some): lags and integrals go by ``r.t``."""
    m, s, t = r.master, r.slave, r.t
    n = len(t)
    if n < 2:
        return {"position_drift_m": None, "operator_energy_j": None, "environment_energy_j": None,
                "channel_energy_j": None, "channel_energy_min_j": None}  # fmt: skip
    arch, env = cfg.coupling.architecture, cfg.coupling.environment
    # The slave follows the delayed master, except under the paper's coupling (both follow x_d(t)).
    lag = median_delay(r.delays_m2s[:, 1]) if len(r.delays_m2s) and arch != "paper" else 0.0
    i0 = n - max(1, n // 4)
    src = t[i0:] - lag
    keep = src >= t[0]
    j = last_at_or_before(t, src[keep] + 1e-9)  # the master's tick at t - lag
    # Column by column: fancy indexing of the (N, 2) column-major logs is ~5x slower.
    drift = [m["x"][:, c][j] - s["x"][i0:, c][keep] for c in (0, 1)]
    w = np.diff(t, append=t[-1] + cfg.sim.dt)  # each tick's power held until the next tick
    dot = np.einsum  # row-wise dot products: np.einsum("ij,ij->i", a, b)
    f_c, f_e = m["f_coupling"], s["f_coupling"]
    channel = None
    if arch != "pd-damping":
        p_m = -dot("ij,ij->i", f_c, m["dx"])
        if arch != "paper":
            p_s = dot("ij,ij->i", f_e, s["dxd"])
        elif env == "paper":  # the paper hands the slave f_e made of the delayed master velocity
            p_s = -dot("ij,ij->i", f_e, s["dx"])
        else:  # the paper's coupling with a physical environment: nothing reaches the slave by the channel
            p_s = np.zeros(n)
        channel = running_sum(p_m, p_s, w)
    return {
        "position_drift_m": float(np.hypot(drift[0].mean(), drift[1].mean())) if len(drift[0]) else None,
        "operator_energy_j": weighted_sum(dot("ij,ij->i", m["f_meas"], m["dx"]), w),
        "environment_energy_j": -weighted_sum(dot("ij,ij->i", f_e, s["dx"]), w),
        "channel_energy_j": None if channel is None else float(channel[-1]),
        "channel_energy_min_j": None if channel is None else float(np.min(np.append(channel, 0.0))),
    }


def last_at_or_before(t: np.ndarray, x: np.ndarray) -> np.ndarray:
    """For each x[i], the index of the last t <= x[i] (-1 where none), (M,) int64:
    ``np.searchsorted(t, x, side="right") - 1`` (tested equal) for ascending ticks ``t`` (N,)
    [s] and ascending finite ``x`` (M,) [s], in one pass over both (numpy's binary searches
    took ~90 us for a run's last quarter)."""
    out = np.empty(len(x), dtype=np.int64)
    _merge_search(np.ascontiguousarray(t, dtype=float), np.ascontiguousarray(x, dtype=float), out)
    return out


@kernel
def _merge_search(t: np.ndarray, x: np.ndarray, out: np.ndarray) -> None:
    """``last_at_or_before`` of ``t`` (N,) [s] and ``x`` (M,) [s] into ``out`` (M,)."""
    p, n = 0, len(t)
    for i in range(len(x)):
        while p < n and t[p] <= x[i]:
            p += 1
        out[i] = p - 1


def weighted_sum(p: np.ndarray, w: np.ndarray) -> float:
    """sum of p[i] * w[i] in index order, for ``p`` (N,) [W] held over ``w`` (N,) [s]: an
    energy [J]. A compiled loop, not BLAS's dot (``p @ w``): OpenBLAS splits a dot of over
    10,000 terms among its threads, so its last bits depend on how many a process has (the
    workers of a Dask cluster, a script that imports numpy before ``teleop``) and on the
    CPU's kernel; this sum has one order everywhere (tested)."""
    if len(p) != len(w):
        raise ValueError(f"weighted_sum: lengths {len(p)}, {len(w)} differ")
    return _weighted_sum(np.ascontiguousarray(p, dtype=float), np.ascontiguousarray(w, dtype=float))


@kernel
def _weighted_sum(p: np.ndarray, w: np.ndarray) -> float:
    """``weighted_sum`` of ``p``, ``w`` (N,)."""
    acc = 0.0
    for i in range(len(p)):
        acc += p[i] * w[i]
    return acc


def running_sum(a: np.ndarray, b: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``np.cumsum((a + b) * w)``, (N,), the same bits (numpy accumulates in order, tested),
    without its two temporaries: the channel energy [J] of the ports' powers ``a``, ``b`` (N,)
    [W] held over ``w`` (N,) [s]."""
    if not len(a) == len(b) == len(w):
        raise ValueError(f"running_sum: lengths {len(a)}, {len(b)}, {len(w)} differ")
    out = np.empty(len(w))
    _running_sum(*(np.ascontiguousarray(v, dtype=float) for v in (a, b, w)), out)
    return out


@kernel
def _running_sum(a: np.ndarray, b: np.ndarray, w: np.ndarray, out: np.ndarray) -> None:
    """``running_sum`` of ``a``, ``b``, ``w`` (N,) into ``out`` (N,)."""
    acc = 0.0
    for i in range(len(w)):
        v = (a[i] + b[i]) * w[i]
        acc = v if i == 0 else acc + v
        out[i] = acc


def _clean(v: Any) -> Any:
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, float) and not math.isfinite(v):  # math's: ~10x numpy's on a Python float
        return None
    return v
