"""``teleop sim``: run the offline lockstep simulator and write its results.

The imperative shell around ``common.sim.lockstep.simulate``: it reads the wall
clock (``wall_s``), writes files, prints the table, and calls the figure and
Rerun layers. Everything it reports except ``wall_s`` is a pure function of
(config, controller, seed).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from common.config import Config, to_dict
from common.control.controller import CONTROLLERS
from common.runtime.configfile import delay_traces
from common.sim.lockstep import simulate
from common.sim.metrics import compute, impedance_error
from common.sim.result import SimResult
from teleop.args import add_config_args, add_quiet_arg, nonneg_int, positive_float

ALL = tuple(CONTROLLERS)  # what ``--controller all`` runs, in the order the table lists them


def add_parser(sub: argparse._SubParsersAction) -> None:
    s = sub.add_parser(
        "sim",
        help="run the offline lockstep simulator (deterministic) and write metrics, trace and figures",
        description="Run master, both channel directions and slave in lockstep on simulated time. "
        "Writes DIR/metrics.json, DIR/trace.npz and DIR/figures/*.png and prints one row per controller.",
    )
    s.add_argument(
        "--controller",
        default="all",
        metavar="NAME",
        help=f"controller on both sides: one of {', '.join(ALL)}, a comma list, or all (default: all)",
    )
    s.add_argument(
        "--duration",
        type=positive_float,
        default=None,
        metavar="S",
        help="simulated seconds (default: sim.duration of the config, 20 s)",
    )
    s.add_argument(
        "--seed", type=nonneg_int, default=1, metavar="N", help="seed of the channel's delay draws (default: 1)"
    )
    s.add_argument(
        "--out", type=Path, default=Path("out"), metavar="DIR", help="output folder, created if missing (default: out)"
    )
    add_config_args(s)
    add_quiet_arg(s)
    s.add_argument(
        "--rrd",
        type=Path,
        default=None,
        metavar="FILE",
        help="also write a Rerun recording of the run(s) to FILE (open with: rerun FILE)",
    )
    s.add_argument("--no-figures", action="store_true", help="skip the PNG figures (no matplotlib needed)")  # fmt: skip


def run_controllers(cfg: Config, controllers: list[str], seed: int) -> tuple[dict[str, SimResult], dict[str, Any]]:
    """Simulate each controller; return the raw results and their metrics (with wall_s)."""
    results: dict[str, SimResult] = {}
    metrics: dict[str, Any] = {}
    traces = delay_traces(cfg)
    for name in controllers:
        t0 = time.perf_counter()
        r = simulate(cfg, name, seed, traces=traces)
        wall = time.perf_counter() - t0
        m = compute(cfg, r)
        m["wall_s"] = wall
        m["realtime_factor"] = (r.steps * cfg.sim.dt) / wall if wall > 0 else None
        results[name], metrics[name] = r, m
    return results, metrics


def save_trace(path: Path, cfg: Config, results: dict[str, SimResult]) -> None:
    """Every logged series as ``<controller>/<side>/<column>`` arrays in one .npz."""
    arrays: dict[str, np.ndarray] = {}
    for name, r in results.items():
        arrays[f"{name}/t"] = r.t
        arrays[f"{name}/xd"] = r.xd
        arrays[f"{name}/dxd"] = r.dxd
        for side, cols in (("master", r.master), ("slave", r.slave)):
            for col, v in cols.items():
                arrays[f"{name}/{side}/{col}"] = v
            arrays[f"{name}/{side}/impedance_error"] = impedance_error(cfg, cols, cols["xd"], cols["dxd"])
        arrays[f"{name}/delays_m2s"] = r.delays_m2s
        arrays[f"{name}/delays_s2m"] = r.delays_s2m
    np.savez_compressed(path, **arrays)


def format_table(metrics: dict[str, Any]) -> str:
    """One row a controller, errors in mm (position), N (force), N m (DOB)."""

    def f(v: Any, scale: float = 1.0, fmt: str = "{:.3f}") -> str:
        return "-" if v is None else fmt.format(v * scale)

    head = (
        f"{'controller':<10} {'slave imp':>10} {'master imp':>10} {'m-s pos':>9} {'force':>8} "
        f"{'DOB':>8} {'drift':>7} {'E_ch min':>8} {'Z_t/Z_e':>7} {'diverged':>8} {'wall':>7}"
    )
    units = (f"{'':<10} {'[mm]':>10} {'[mm]':>10} {'[mm]':>9} {'[N]':>8} {'[N m]':>8} {'[mm]':>7} {'[J]':>8} "
             f"{'[dB]':>7} {'':>8} {'[s]':>7}")  # fmt: skip
    rows = [head, units, "-" * len(head)]
    for name, m in metrics.items():
        rows.append(
            f"{name:<10} {f(m['slave_impedance_rmse_m'], 1e3):>10} {f(m['master_impedance_rmse_m'], 1e3):>10} "
            f"{f(m['master_slave_rmse_m'], 1e3, '{:.1f}'):>9} {f(m['force_rmse_n']):>8} {f(m['dob_rmse_nm']):>8} "
            f"{f(m['position_drift_m'], 1e3, '{:.2f}'):>7} {f(m['channel_energy_min_j'], 1.0, '{:.2f}'):>8} "
            f"{f(m.get('transparency', {}).get('magnitude_error_db'), 1.0, '{:.1f}'):>7} "
            f"{'yes' if m['diverged'] else 'no':>8} {f(m['wall_s'], 1.0, '{:.2f}'):>7}"
        )
    return "\n".join(rows)


def main(
    cfg: Config,
    controller: str,
    duration: float | None,
    seed: int,
    out: Path,
    rrd: Path | None,
    figures: bool,
    quiet: bool = False,
) -> int:
    """Run ``controller`` (a name, a comma list, or ``all``) and write DIR; ``quiet``: no table."""
    if duration is not None:
        cfg = replace(cfg, sim=replace(cfg.sim, duration=duration))
    controllers = list(ALL) if controller == "all" else [c.strip() for c in controller.split(",") if c.strip()]
    bad = [c for c in controllers if c not in ALL]
    if bad or not controllers:
        print(f"teleop sim: --controller: unknown {', '.join(bad) or 'none given'}; choose from {', '.join(ALL)} "
              f"or all", file=sys.stderr)  # fmt: skip
        return 2
    results, metrics = run_controllers(cfg, controllers, seed)
    out.mkdir(parents=True, exist_ok=True)
    doc = {"seed": seed, "config": to_dict(cfg), "results": metrics}
    (out / "metrics.json").write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    save_trace(out / "trace.npz", cfg, results)
    if not quiet:
        print(format_table(metrics))
    written = [out / "metrics.json", out / "trace.npz"]
    if figures:
        from teleop.offline.figures import write_figures

        written += write_figures(cfg, results, out / "figures")
    if rrd is not None:
        from teleop.offline.recording import save_offline

        save_offline(rrd, cfg, results, recording_id=f"sim-seed{seed}")
        written.append(rrd)
    for name, m in metrics.items():
        if m["diverged"]:
            print(f"note: {name} diverged after {m['steps']} steps: {m['diverged_reason']}")
    if quiet:
        return 0
    print("wrote " + ", ".join(str(p) for p in written if p.suffix != ".png"), end="")
    n_png = sum(1 for p in written if p.suffix == ".png")
    print(f", {n_png} figures in {out / 'figures'}" if n_png else "")
    return 0
