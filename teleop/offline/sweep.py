"""``teleop sweep``: the offline simulator over a grid of controllers, parameters and seeds.

Each run is exactly ``teleop sim`` (``common.sim.lockstep.simulate`` and
``common.sim.metrics.compute``) for one controller, one config and one seed, so
a sweep row is bit-identical to the single run. Runs go to a process pool
(``--workers``, default: every core) or to a Dask cluster (``--executor dask
--scheduler tcp://HOST:8786``, the optional ``dask`` extra); either way this
process writes the files. Every finished run is saved at once as
``DIR/runs/<cell>/<seed>.json``, so an interrupted sweep resumes where it
stopped. At the end: ``DIR/sweep.csv`` (one row a run: its parameters, seed
and every metric), ``DIR/summary.json`` (per cell: median and p90 of each
metric, divergence rate) and the figures (``DIR/figures/``). A run that
diverges is a result (``diverged`` = True), not a failure.
"""

from __future__ import annotations

import argparse
import csv
import gc
import json
import math
import os
import sys
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from common.config import Config, ConfigError, to_dict
from common.control.controller import CONTROLLERS
from common.coupling.select import force_source_error
from common.net.delays import Traces
from common.runtime.configfile import delay_traces
from common.runtime.stats import write_json
from teleop.args import add_quiet_arg
from teleop.offline.grid import Axis, Run, config_of, parse_values, runs
from teleop.warm import warm

SHORTHANDS = {
    "delay_mean": ("channel.m2s.delay.mean", "channel.s2m.delay.mean"),
    "delay_std": ("channel.m2s.delay.std", "channel.s2m.delay.std"),
}


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "sweep",
        help="run the offline simulator over a grid of controllers, config values and seeds",
        description="Monte-Carlo sweep of teleop sim; resumable; writes sweep.csv, summary.json and figures.",
    )
    p.add_argument("--controllers", default="anfis-dob,pid,rbf", help="comma list (default: anfis-dob,pid,rbf)")
    p.add_argument("--delay-mean", default=None, metavar="SPEC", help="both directions' delay mean [s], e.g. 0:0.5:11")
    p.add_argument("--delay-std", default=None, metavar="SPEC", help="both directions' delay std [s], e.g. 0.01")
    p.add_argument(
        "--set",
        nargs="+",
        action="extend",
        default=[],
        metavar="KEY=SPEC",
        dest="sets",
        help="any config key over values: a:b:n, a comma list or one value, e.g. coupling.k_fe=1:10:4 "
        "slave.safety.watchdog_s=0.1,0.25 (repeatable)",
    )
    p.add_argument("--seeds", type=int, default=10, metavar="N", help="seeds 1..N per cell (default: 10)")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="simulated seconds (default: config)")
    p.add_argument("--config", type=Path, default=None, metavar="FILE", help="base TOML config")
    p.add_argument("--out", type=Path, default=Path("out/sweep"), metavar="DIR", help="output folder")
    p.add_argument("--workers", type=int, default=None, metavar="N", help="processes (default: every core)")
    p.add_argument("--executor", choices=("local", "dask"), default="local", help="local process pool or Dask")
    p.add_argument("--scheduler", default=None, metavar="ADDR", help="Dask scheduler address (with --executor dask)")
    p.add_argument("--fresh", action="store_true", help="discard the results already in DIR")
    add_quiet_arg(p)
    p.add_argument("--no-figures", action="store_true", help="skip the figures")  # fmt: skip


def axes_from(args: argparse.Namespace) -> list[Axis]:
    """The sweep's axes from the flags (raises ValueError naming the flag)."""
    axes = []
    for name in ("delay_mean", "delay_std"):
        spec = getattr(args, name)
        if spec is not None:
            axes.append(Axis(name, SHORTHANDS[name], parse_values(spec, f"--{name.replace('_', '-')}")))
    for item in args.sets:
        key, sep, spec = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"--set {item!r}: expected KEY=SPEC")
        axes.append(Axis(key.strip(), (key.strip(),), parse_values(spec, f"--set {key.strip()}")))
    names = [a.name for a in axes]
    if len(set(names)) != len(names):
        raise ValueError(f"an axis is given twice: {names}")
    keys = [k for a in axes for k in a.keys]
    twice = sorted({k for k in keys if keys.count(k) > 1})
    if twice:
        raise ValueError(f"{', '.join(twice)}: set by two axes (e.g. --delay-mean and --set of the same key)")
    return axes


def flatten(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested metrics into dotted scalar columns (lists are left out)."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out |= flatten(v, f"{key}.")
        elif v is None or isinstance(v, bool | int | float | str):
            out[key] = v
    return out


GC_EVERY = 100  # runs between a worker's garbage collections
_WORKER: dict[str, Any] = {}  # per worker process: set up once, and the configs of its cells


def _cell_config(base: Config, axes: list[Axis], run: Run) -> tuple[Config, Traces]:
    """``config_of`` for a run and the delay traces it names, built once per cell in a worker
    (seeds share them)."""
    if not _WORKER:
        from common.runtime.clock import keep_freed_memory

        keep_freed_memory()  # a run's ~12 MB of logs are not page-faulted in again by the next
        gc.freeze()  # numba's and scipy's start-up objects are never scanned again
        _WORKER["configs"] = {}
        _WORKER["runs"] = 0
    key = (base, tuple(axes), run.params)
    configs = _WORKER["configs"]
    if key not in configs:
        if len(configs) > 256:
            configs.clear()
        cfg = config_of(base, axes, run)
        configs[key] = cfg, delay_traces(cfg)
    return configs[key]


def run_one(base: Config, axes: list[Axis], run: Run) -> dict[str, Any]:
    """One sweep run, in a worker: the same calls as ``teleop sim``, and its row."""
    return run_batch(base, axes, [run])[0]


def run_batch(base: Config, axes: list[Axis], batch: list[Run]) -> list[dict[str, Any]]:
    """Runs of one cell (up to ``LANES`` seeds) in one lockstep loop (``simulate_lanes``:
    bit-identical to ``teleop sim`` of each), and their rows. A run that cannot even be set up,
    or that raises, is recorded with its error (the others of its batch are then run alone)."""
    from common.sim.lockstep import simulate_lanes
    from common.sim.metrics import compute

    t = time.perf_counter()
    run = batch[0]
    assert all(r.cell == run.cell for r in batch), "a batch is one cell"
    try:
        cfg, traces = _cell_config(base, axes, run)
        seeds = [r.seed for r in batch]
        results = simulate_lanes(cfg, run.controller, seeds, trace=False, traces=traces)  # the metrics' columns
        rows = [_row(r, flatten({k: v for k, v in compute(cfg, res).items() if k not in ("channel", "receivers")}))
                for r, res in zip(batch, results)]  # fmt: skip
    except (ValueError, ArithmeticError) as err:
        if len(batch) > 1:
            return [row for r in batch for row in run_batch(base, axes, [r])]
        rows = [_row(run, {"diverged": True, "error": f"{type(err).__name__}: {err}"})]
    wall = (time.perf_counter() - t) / len(batch)
    for row in rows:
        row["wall_s"] = wall
    _WORKER["runs"] += len(batch)
    if _WORKER["runs"] // GC_EVERY != (_WORKER["runs"] - len(batch)) // GC_EVERY and not gc.isenabled():
        gc.collect()
    return rows


def _row(run: Run, metrics: dict[str, Any]) -> dict[str, Any]:
    row: dict[str, Any] = {"cell": run.cell, "controller": run.controller, **dict(run.params), "seed": run.seed}
    return row | {"error": None} | metrics


def batches(todo: list[Run], size: int) -> list[list[Run]]:
    """``todo`` in order, cut into batches of at most ``size`` runs of one cell each."""
    out: list[list[Run]] = []
    for r in todo:
        if out and out[-1][0].cell == r.cell and len(out[-1]) < size:
            out[-1].append(r)
        else:
            out.append([r])
    return out


def groups(work: list[list[Run]]) -> list[list[list[Run]]]:
    """Batches that differ only in the controller (the same parameters and seeds), together,
    in order of their first: one worker runs them one after the other, so they share the
    channel's draws and delay statistics (``common.sim.lockstep.channel_plans``)."""
    out: dict[tuple[Any, ...], list[list[Run]]] = {}
    for b in work:
        out.setdefault((b[0].params, tuple(r.seed for r in b)), []).append(b)
    return list(out.values())


def run_group(base: Config, axes: list[Axis], group: list[list[Run]]) -> list[list[dict[str, Any]]]:
    """``run_batch`` of each batch of a group (``groups``), in one worker."""
    return [run_batch(base, axes, b) for b in group]


def _pool_worker() -> None:
    """A local pool's worker: no automatic garbage collection (a run frees its objects by
    reference counting; ``run_batch`` collects every GC_EVERY runs)."""
    gc.disable()


def _path(out: Path, run: Run) -> Path:
    return out / "runs" / run.cell / f"{run.seed}.json"


class Progress:
    def __init__(self, total: int, done: int) -> None:
        self.total, self.done, self.t0, self.start_done = total, done, time.monotonic(), done
        self.tty = sys.stderr.isatty()
        self._last = -1.0

    def step(self) -> None:
        self.done += 1
        el = time.monotonic() - self.t0
        frac = self.done / max(1, self.total)
        if not self.tty and frac < 1.0 and frac - self._last < 0.05:
            return
        self._last = frac
        rate = (self.done - self.start_done) / el if el > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else math.inf
        bar = "#" * int(30 * frac) + "-" * (30 - int(30 * frac))
        end = "\r" if self.tty and self.done < self.total else "\n"
        print(f"[{bar}] {self.done}/{self.total} runs, {el:.0f} s, ETA {eta:.0f} s", end=end, file=sys.stderr,
              flush=True)  # fmt: skip


def execute(base: Config, axes: list[Axis], todo: list[Run], out: Path, args: argparse.Namespace,
            progress: Progress) -> None:  # fmt: skip
    """Run ``todo`` on the chosen executor, in batches of one cell's seeds (grouped by ``groups``),
    saving each row as it arrives."""
    from common.sim.result import LANES

    work = groups(batches(todo, LANES))
    if args.executor == "dask":
        try:
            from dask.distributed import Client, as_completed
        except ImportError:
            raise RuntimeError("--executor dask needs the dask extra: pip install -e '.[dask]'") from None
        with Client(args.scheduler) as client:
            futures = {client.submit(run_group, base, axes, g, pure=False): g for g in work}
            for fut in as_completed(futures):
                _save(out, futures[fut], fut.result(), progress)
        return
    run_local(base, axes, work, args.workers or os.cpu_count() or 1, lambda g, rows: _save(out, g, rows, progress))


def run_local(base: Config, axes: list[Axis], work: list[list[list[Run]]], workers: int,
              done: Callable[[list[list[Run]], list[list[dict[str, Any]]]], None]) -> None:  # fmt: skip
    """The local executor: ``run_group`` of each group of ``work`` (``groups``) on a pool of
    ``workers`` processes, ``done(group, rows)`` here as each finishes (``teleop bench`` times
    this very runner)."""
    with ProcessPoolExecutor(max_workers=workers, initializer=_pool_worker) as pool:
        pending = {}
        queue = list(reversed(work))
        while queue or pending:
            while queue and len(pending) < 2 * workers:  # bounded: a 100k-run sweep is not 100k futures
                g = queue.pop()
                pending[pool.submit(run_group, base, axes, g)] = g
            finished, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in finished:
                done(pending.pop(fut), fut.result())


def _save(out: Path, group: list[list[Run]], rows: list[list[dict[str, Any]]], progress: Progress) -> None:
    for batch, batch_rows in zip(group, rows):
        for r, row in zip(batch, batch_rows):
            write_json(_path(out, r), row)
            progress.step()


def summarize(rows: list[dict[str, Any]], axes: list[Axis]) -> list[dict[str, Any]]:
    """Per cell: its parameters, run count, divergence rate, median and p90 of each numeric metric."""
    by: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        by.setdefault(r["cell"], []).append(r)
    skip = {"cell", "controller", "seed", "error", *(a.name for a in axes)}
    cells = []
    for cell, rs in by.items():
        doc: dict[str, Any] = {"cell": cell, "controller": rs[0]["controller"],
                               **{a.name: rs[0][a.name] for a in axes}, "runs": len(rs),
                               "divergence_rate": float(np.mean([bool(r.get("diverged")) for r in rs])),
                               "errors": sum(1 for r in rs if r.get("error"))}  # fmt: skip
        stats: dict[str, Any] = {}
        for k in sorted({k for r in rs for k in r} - skip):
            v = [r.get(k) for r in rs]
            num = [float(x) for x in v if isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)]
            if num:
                stats[k] = {"median": float(np.median(num)), "p90": float(np.percentile(num, 90)), "n": len(num)}
        doc["metrics"] = stats
        cells.append(doc)
    return cells


def main(cfg: Config, args: argparse.Namespace) -> int:
    try:
        controllers = [c.strip() for c in args.controllers.split(",") if c.strip()]
        bad = [c for c in controllers if c not in CONTROLLERS]
        if bad or not controllers:
            raise ValueError(f"--controllers: unknown {bad}; choose from {', '.join(CONTROLLERS)}")
        if args.seeds < 1:
            raise ValueError("--seeds: must be >= 1")
        if args.executor == "dask" and not args.scheduler:
            raise ValueError("--executor dask needs --scheduler tcp://HOST:PORT")
        if args.duration is not None:
            if not args.duration > 0:
                raise ValueError("--duration: must be > 0")
            cfg = replace(cfg, sim=replace(cfg.sim, duration=args.duration))
        axes = axes_from(args)
        seeds = list(range(1, args.seeds + 1))
        grid = runs(controllers, axes, seeds)
        for r in {x.cell: x for x in grid}.values():  # every cell can run before anything runs
            cell = config_of(cfg, axes, r)
            delay_traces(cell)
            err = force_source_error(cell.coupling, r.controller)
            if err:
                raise ValueError(f"{', '.join(f'{k} = {v!r}' for k, v in r.params) or 'the config'}: {err}")
    except (ValueError, ConfigError) as err:
        print(f"teleop sweep: {err}", file=sys.stderr)
        return 2
    out: Path = args.out
    spec = {"config": to_dict(cfg), "axes": [[a.name, list(a.keys), list(a.values)] for a in axes]}
    spec_path = out / "sweep_spec.json"
    if spec_path.exists() and not args.fresh:
        old = json.loads(spec_path.read_text())
        if old["config"] != spec["config"]:
            print(f"teleop sweep: {out} holds a sweep of another config or duration; use another --out or --fresh",
                  file=sys.stderr)  # fmt: skip
            return 2
    if args.fresh and (out / "runs").exists():
        import shutil

        shutil.rmtree(out / "runs")
    write_json(spec_path, spec)
    todo = [r for r in grid if not _path(out, r).exists()]
    print(f"teleop sweep: {len(grid)} runs ({len({r.cell for r in grid})} cells x {len(seeds)} seeds, "
          f"{cfg.sim.duration:g} s each); {len(grid) - len(todo)} already done", flush=True)  # fmt: skip
    warm_s = 0.0
    if todo and args.executor == "local":
        warm_s = warm(cfg, "sim", "teleop sweep", args.quiet, here=True)  # the forked workers inherit it
    t0 = time.monotonic()
    try:
        execute(cfg, axes, todo, out, args, Progress(len(grid), len(grid) - len(todo)))
    except KeyboardInterrupt:
        print("\nteleop sweep: interrupted; the finished runs are kept (run the same command to resume)",
              file=sys.stderr)  # fmt: skip
        return 130
    except RuntimeError as err:
        print(f"teleop sweep: {err}", file=sys.stderr)
        return 2
    wall = time.monotonic() - t0
    rows = [json.loads(_path(out, r).read_text()) for r in grid]
    _write_csv(out / "sweep.csv", rows, axes)
    cells = summarize(rows, axes)
    sim_s = len(todo) * cfg.sim.duration
    rate = sim_s / wall if wall else None
    write_json(out / "summary.json", {"runs": len(rows), "wall_s": wall, "warm_s": warm_s, "sim_s_per_wall_s": rate,
                                      "axes": spec["axes"], "controllers": controllers, "cells": cells})  # fmt: skip
    written = [out / "sweep.csv", out / "summary.json"]
    if not args.no_figures:
        try:
            from teleop.offline.sweepfig import write_figures

            written += write_figures(out / "figures", rows, axes, controllers)
        except ImportError:
            print("teleop sweep: no figures (matplotlib is not installed: pip install -e '.[figures]')")
    div = sum(1 for r in rows if r.get("diverged"))
    print(f"teleop sweep: {len(todo)} runs in {wall:.1f} s ({sim_s / wall if wall else 0:.0f} simulated s per s); "
          f"{div} of {len(rows)} diverged; wrote {', '.join(str(p) for p in written)}")  # fmt: skip
    return 0


def _write_csv(path: Path, rows: list[dict[str, Any]], axes: list[Axis]) -> None:
    first = ["cell", "controller", *(a.name for a in axes), "seed", "diverged", "error"]
    rest = sorted({k for r in rows for k in r} - set(first))
    tmp = path.with_suffix(".csv.tmp")
    with tmp.open("w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=first + rest, restval="")
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if v is None else repr(v) if isinstance(v, float) else v) for k, v in r.items()})
    os.replace(tmp, path)
