"""The report's figures (matplotlib, the optional ``figures`` extra), each as PNG bytes.

One figure per question: tracking and force tracking over time per
architecture, transparency (Bode plots of Z_t, Z_e, Z_r) per architecture,
and the delay-robustness map (divergence rate and master-slave error
against the mean delay, per architecture and controller).
"""

from __future__ import annotations

import io
import math
from typing import Any

import numpy as np

from teleop.offline.figures import COLORS, pyplot
from teleop.report.study import SimRun, Sweep, robustness


def _formatters():
    from matplotlib.ticker import FuncFormatter, NullFormatter

    return FuncFormatter, NullFormatter


def _png(fig) -> bytes:
    plt = pyplot()
    buf = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    return buf.getvalue()


def _grid(n: int, rows_per: int = 1) -> tuple[int, int]:
    cols = min(n, 3)
    return rows_per * math.ceil(n / cols), cols


def tracking(runs: list[SimRun], controller: str) -> bytes | None:
    """x of master and slave, and the force each feels from the other, over time: one column per run."""
    traced = [(r, r.trace) for r in runs if controller in r.results]
    keys = ("t", "xd", "master/x", "slave/x", "master/f_coupling", "slave/f_coupling")
    traced = [(r, t) for r, t in traced if t is not None and all(f"{controller}/{k}" in t for k in keys)]
    if not traced:
        return None
    plt = pyplot()
    fig, axes = plt.subplots(2, len(traced), figsize=(4.2 * len(traced), 6), squeeze=False, sharex=True)
    for j, (r, tr) in enumerate(traced):
        t = tr[f"{controller}/t"]
        a, b = axes[0, j], axes[1, j]
        a.plot(t, tr[f"{controller}/xd"][:, 0], "r-", lw=0.8, label="planned x_d")
        a.plot(t, tr[f"{controller}/master/x"][:, 0], "b-", lw=1.0, label="master")
        a.plot(t, tr[f"{controller}/slave/x"][:, 0], "k--", lw=1.0, label="slave")
        a.set(title=f"{r.architecture} ({r.label})", ylabel="x [m]")
        b.plot(t, tr[f"{controller}/master/f_coupling"][:, 0], "b-", lw=0.8, label="reflected to master")
        b.plot(t, tr[f"{controller}/slave/f_coupling"][:, 0], "k-", lw=0.8, alpha=0.7, label="f_e on slave")
        b.set(xlabel="t [s]", ylabel="force x [N]")
        for p in (a, b):
            p.grid(True, alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    axes[1, 0].legend(fontsize=8)
    fig.suptitle(f"tracking and force tracking, {controller}")
    return _png(fig)


def transparency(runs: list[SimRun]) -> bytes | None:
    """|Z_t|, |Z_e|, |Z_r| and their phases over frequency, one column per chirp run."""
    chirps = [r for r in runs if any("transparency" in m for m in r.results.values())]
    if not chirps:
        return None
    plt = pyplot()
    FuncFormatter, NullFormatter = _formatters()
    fig, axes = plt.subplots(2, len(chirps), figsize=(4.2 * len(chirps), 6), squeeze=False, sharex=True)
    for j, r in enumerate(chirps):
        mag, ph = axes[0, j], axes[1, j]
        drawn = False  # Z_e and the scored band: once per panel, from the first run that has them
        for k, (name, m) in enumerate(r.results.items()):
            tr = m.get("transparency")
            if not tr:
                continue
            f = np.array(tr["freq_hz"])
            color = COLORS.get(name, f"C{k}")

            def arr(z: dict[str, Any], key: str) -> np.ndarray:
                return np.array([np.nan if v is None else v for v in z[key]], dtype=float)

            mag.loglog(f, arr(tr["z_t"], "mag"), "-", color=color, label=f"Z_t {name}")
            ph.semilogx(f, arr(tr["z_t"], "phase_deg"), "-", color=color)
            if np.isfinite(arr(tr["z_r"], "mag")).any():
                mag.loglog(f, arr(tr["z_r"], "mag"), ":", color=color, label=f"Z_r {name}")
            if not drawn:
                drawn = True
                mag.loglog(f, arr(tr["z_e"], "mag"), "r--", lw=2, label="Z_e")
                ph.semilogx(f, arr(tr["z_e"], "phase_deg"), "r--", lw=2)
                lo, hi = tr["band_hz"]
                for p in (mag, ph):
                    p.axvspan(lo, hi, color="0.9", zorder=-1)
        mag.set(title=f"{r.architecture} ({r.label})", ylabel="|Z| [N s/m]")
        ph.set(xlabel="frequency [Hz]", ylabel="phase [deg]", ylim=(-200, 200))
        for p in (mag, ph):
            p.grid(True, which="both", alpha=0.3)
        ph.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        ph.xaxis.set_minor_formatter(NullFormatter())
        mag.legend(fontsize=7)
    fig.suptitle("transparency (Lawrence): transmitted Z_t against the environment's Z_e; shaded: the scored band")
    return _png(fig)


def robustness_map(sweep: Sweep) -> bytes | None:
    """Heat map of the divergence rate (colour) with the median master-slave error [mm] written in
    each cell: rows are (architecture, controller), columns the delay axis."""
    groups = robustness(sweep)
    x_name = sweep.delay_axis()
    if not groups or x_name is None:
        return None
    plt = pyplot()
    keys = sorted(groups)
    xs = sorted({c["x"] for cells in groups.values() for c in cells})
    div = np.full((len(keys), len(xs)), np.nan)
    err = np.full((len(keys), len(xs)), np.nan)
    for i, k in enumerate(keys):
        for c in groups[k]:
            div[i, xs.index(c["x"])] = 100.0 * c["diverged"]
            err[i, xs.index(c["x"])] = 1e3 * c["median"]
    fig, (a, b) = plt.subplots(1, 2, figsize=(13, 0.45 * len(keys) + 2.0), width_ratios=(1.3, 1))
    im = a.imshow(div, cmap="Reds", vmin=0, vmax=100, aspect="auto")
    for i in range(len(keys)):
        for j in range(len(xs)):
            text = "-" if not np.isfinite(err[i, j]) else f"{err[i, j]:.0f}"
            a.text(j, i, text, ha="center", va="center", fontsize=7, color="white" if div[i, j] > 60 else "black")
    a.set_xticks(range(len(xs)), [f"{x:g}" for x in xs])
    a.set_yticks(range(len(keys)), [f"{arch} / {c}" for arch, c in keys], fontsize=8)
    a.set(xlabel=x_name, title="runs diverged [%] (colour); median master-slave RMSE [mm] (text)")
    fig.colorbar(im, ax=a, fraction=0.04)
    for k in keys:
        cells = groups[k]
        x = [c["x"] for c in cells]
        style = "-" if k[1] == "anfis-dob" else "--"
        b.semilogy(x, [1e3 * c["median"] for c in cells], style, marker="o", ms=3, label=f"{k[0]} / {k[1]}")
    b.set(xlabel=x_name, ylabel="master-slave RMSE [mm], median", title="tracking against delay")
    b.grid(True, which="both", alpha=0.3)
    b.legend(fontsize=7, ncol=2)
    return _png(fig)
