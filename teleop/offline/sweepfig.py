"""Figures of a sweep (matplotlib, optional extra): errors and divergence against the first axis.

Per controller, the median over the runs at each value of the first axis,
with the p10-p90 band (runs that diverged are left out of the error panels
and counted in the divergence panel: the delay-robustness map). Other axes,
if any, are pooled.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from teleop.offline.figures import COLORS
from teleop.offline.grid import Axis

PANELS = (  # (metric, label, scale, log axis)
    ("slave_impedance_rmse_m", "slave impedance RMSE [mm]", 1e3, True),
    ("master_slave_rmse_m", "master-slave RMSE [mm]", 1e3, False),
)


def write_figures(folder: Path, rows: list[dict[str, Any]], axes: list[Axis], controllers: list[str]) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not axes:
        return []
    folder.mkdir(parents=True, exist_ok=True)
    ax0 = axes[0]
    xs = [v for v in ax0.values if isinstance(v, int | float)]
    if not xs:
        return []
    paths = []
    fig, panels = plt.subplots(1, len(PANELS) + 1, figsize=(5 * (len(PANELS) + 1), 4))
    for c in controllers:
        color = COLORS.get(c)
        div = []
        stats: dict[str, list[tuple[float, float, float]]] = {k: [] for k, *_ in PANELS}
        for x in xs:
            rs = [r for r in rows if r["controller"] == c and r.get(ax0.name) == x]
            div.append(100.0 * np.mean([bool(r.get("diverged")) for r in rs]) if rs else np.nan)
            for key, _, scale, _ in PANELS:
                v = [r[key] * scale for r in rs if not r.get("diverged") and isinstance(r.get(key), int | float)]
                stats[key].append(tuple(np.percentile(v, [50, 10, 90])) if v else (np.nan,) * 3)
        for p, (key, label, _, log) in zip(panels, PANELS):
            a = np.array(stats[key])
            p.plot(xs, a[:, 0], "o-", color=color, label=c)
            p.fill_between(xs, a[:, 1], a[:, 2], color=color, alpha=0.2)
            p.set_ylabel(label)
            if log:
                p.set_yscale("log")
        panels[-1].plot(xs, div, "o-", color=color, label=c)
    panels[-1].set_ylabel("runs diverged [%]")
    panels[-1].set_ylim(-5, 105)
    for p in panels:
        p.set_xlabel(ax0.name)
        p.grid(True, alpha=0.3)
    panels[0].legend()
    fig.suptitle(f"sweep over {ax0.name}: median, p10-p90 band; divergence (robustness map)")
    fig.tight_layout()
    path = folder / f"sweep_{ax0.name.replace('.', '_')}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    paths.append(path)
    return paths
