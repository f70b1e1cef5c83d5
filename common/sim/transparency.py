"""Transparency in Lawrence's sense, measured from a chirp experiment.

Lawrence (IEEE T-RA 9(5), 1993) calls a teleoperator transparent when the
impedance the operator feels equals the environment's: Z_t = Z_e. Driving the
master with a swept-sine force (``HumanForceParams(model="chirp")``) along a
direction ``n`` and estimating, over frequency,

- Z_t = F_h / V_m, the transmitted impedance: the operator's force on the
  master over the master's velocity;
- Z_e = -F_e / V_s, the environment's: the force on the slave over its velocity;
- Z_r = -F_c / V_m, the reflected part: the force the channel puts on the
  master over the master's velocity (none under pd-damping, where the
  coupling acts through joint torque),

each projected on ``n``, by a least-squares fit F = Z V over log-spaced
frequency bins (sum of F V* over sum of |V|^2 of the FFT lines in a bin;
both signals under the same Tukey window; a live run that skipped ticks is
resampled onto the tick grid first). Noise on V would bias this low; offline
the master's V is noise-free (its disturbance is off by default). Z_t includes the master's own target impedance
H s + B + K/s (toward a held x_d), which the operator feels too: that is part
of the measured non-transparency, not removed. The figures of merit are the
RMS of 20 log10 |Z_t / Z_e| [dB] and of the phase difference [deg] over the
bins in [3 f0, 0.85 f1]: a log sweep spends only chirp_s / BINS in each bin,
too short for the lowest ones, and the window fades the last one (on a
force-driven mass-spring-damper the estimate is within 3 % and 3 degrees in
that band and off by up to 16 % outside it; ``tests/test_transparency.py``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

BINS = 24  # log-spaced frequency bins between the chirp's end frequencies


def impedance(force: np.ndarray, velocity: np.ndarray, dt: float, f0: float, f1: float,
              bins: int = BINS) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """H1 estimate of Z = F / V in ``bins`` log-spaced bins over [f0, f1] [Hz].

    ``force`` (n,) [N] and ``velocity`` (n,) [m/s] sampled every ``dt`` [s].
    Returns the centre frequencies (k,) [Hz] and Z (k,) complex [N s/m] of the
    k <= ``bins`` bins that hold an FFT line (a short record has none in the
    narrow lowest bins); Z is NaN in a bin without motion.
    """
    from scipy.signal import windows  # here: scipy.signal imports scipy.stats, ~2 s at a process's start

    n = len(force)
    w = windows.tukey(n, 0.1)
    fv = np.fft.rfft((force - force.mean()) * w)
    vv = np.fft.rfft((velocity - velocity.mean()) * w)
    freq = np.fft.rfftfreq(n, dt)
    edges = np.geomspace(f0, f1, bins + 1)
    idx = np.digitize(freq, edges) - 1
    cross, power = fv * vv.conj(), np.abs(vv) ** 2
    centres, z = [], []
    for b in range(bins):
        m = idx == b
        if m.any():
            p = power[m].sum()
            centres.append(np.sqrt(edges[b] * edges[b + 1]))
            z.append(cross[m].sum() / p if p > 0.0 else np.nan + 0j)
    return np.array(centres), np.array(z, dtype=complex)


def _polar(z: np.ndarray) -> dict[str, list[float | None]]:
    def clean(a: np.ndarray) -> list[float | None]:
        return [None if not np.isfinite(v) else float(v) for v in a]

    return {"mag": clean(np.abs(z)), "phase_deg": clean(np.degrees(np.angle(z)))}


def transparency(t: np.ndarray, master: dict[str, np.ndarray], slave: dict[str, np.ndarray],
                 direction: np.ndarray, f0: float, f1: float) -> dict[str, Any]:  # fmt: skip
    """Z_t, Z_e and Z_r of one chirp run and the figures of merit.

    ``t`` (n,) [s]; ``master``/``slave``: the sides' logs (``f_meas``: the operator's
    force on the master; ``f_coupling``: the channel's force on the master, the
    environment's on the slave; ``dx``), each (n, 2); ``direction`` (2,): the chirp's.
    """
    n = direction / np.linalg.norm(direction)
    dt = float(np.median(np.diff(t)))
    fh, fc, fe = master["f_meas"] @ n, master["f_coupling"] @ n, slave["f_coupling"] @ n
    vm, vs = master["dx"] @ n, slave["dx"] @ n
    if not np.allclose(np.diff(t), dt, rtol=0.0, atol=1e-9):  # a live run that skipped ticks: resample
        grid = np.arange(t[0], t[-1] + 0.5 * dt, dt)
        fh, fc, fe, vm, vs = (np.interp(grid, t, v) for v in (fh, fc, fe, vm, vs))
    freq, z_t = impedance(fh, vm, dt, f0, f1)
    _, z_e = impedance(-fe, vs, dt, f0, f1)
    z_r = impedance(-fc, vm, dt, f0, f1)[1] if np.any(fc) else np.full(len(freq), np.nan + 0j)
    band = (freq >= 3.0 * f0) & (freq <= 0.85 * f1)
    ok = band & np.isfinite(z_t) & np.isfinite(z_e) & (np.abs(z_e) > 0.0)
    db = 20.0 * np.log10(np.abs(z_t[ok]) / np.abs(z_e[ok]))
    dphi = np.degrees(np.angle(z_t[ok] / z_e[ok]))
    return {
        "freq_hz": [float(f) for f in freq],
        "band_hz": [3.0 * f0, 0.85 * f1],
        "z_t": _polar(z_t),
        "z_e": _polar(z_e),
        "z_r": _polar(z_r),
        "magnitude_error_db": float(np.sqrt(np.mean(db**2))) if ok.any() else None,
        "phase_error_deg": float(np.sqrt(np.mean(dphi**2))) if ok.any() else None,
    }
