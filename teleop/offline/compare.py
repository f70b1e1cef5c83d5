"""``teleop compare``: every architecture with the paper's controller and the plain ones, then the report.

For each architecture (``coupling.architecture``) it writes, under ``--out``:

- ``runs/<architecture>/``: ``teleop sim`` at the config's delays (tracking,
  force tracking, drift, the channel's energy);
- ``transparency/<architecture>/``: the chirp experiment (the same config with
  the path held and the chirp operator: Z_t against Z_e);
- ``sweep/``: one ``teleop sweep`` over architecture x controller x mean delay
  x seeds (the delay-robustness map), resumable like any sweep;

and then ``report.html`` (``teleop report``). Without ``--config`` the study
runs in the setting where the architectures differ: a viscous environment
that resists the slave's own motion and the spring-damper hand pulling the
master along the planned path (no open-loop force).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

from common.config import Config, ConfigError, apply, assignments, from_dict
from common.control.controller import CONTROLLERS
from common.coupling.base import ARCHITECTURES
from common.coupling.pd_damping import pd_warnings
from common.coupling.select import force_source_error
from common.runtime.configfile import delay_traces
from teleop.args import add_config_args

HAND = {"model": "spring-damper", "offset": [0.0, 0.0], "amplitude": [0.0, 0.0]}
DEFAULT = {"coupling": {"environment": "viscous", "human": HAND}}
CHIRP = {"model": "chirp", "offset": (0.0, 0.0), "amplitude": (5.0, 0.0), "chirp_f0": 0.1, "chirp_f1": 5.0}


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "compare",
        help="run every architecture with each controller (runs, chirp transparency, delay sweep) and report",
        description="The comparison study of the architectures: a run each at the config's delays, the chirp "
        "transparency experiment, a sweep over mean delay, and DIR/report.html.",
    )
    p.add_argument("--architectures", default=",".join(ARCHITECTURES), help="comma list (default: all five)")
    p.add_argument("--controllers", default="anfis-dob,pid", help="comma list (default: anfis-dob,pid)")
    p.add_argument("--delay-mean", default="0:0.5:11", metavar="SPEC", help="sweep axis, both directions [s]")
    p.add_argument("--seeds", type=int, default=20, metavar="N", help="sweep seeds per cell (default: 20)")
    p.add_argument("--seed", type=int, default=1, metavar="N", help="seed of the single runs (default: 1)")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="simulated seconds (default: config)")
    add_config_args(p, "the comparison's own setting (see the description)")
    p.add_argument("--out", type=Path, default=Path("out/compare"), metavar="DIR", help="output folder")
    p.add_argument("--workers", type=int, default=None, metavar="N", help="sweep processes (default: every core)")
    p.add_argument("--fresh", action="store_true", help="discard a previous sweep in DIR")  # fmt: skip


def chirp_config(cfg: Config) -> Config:
    """``cfg`` as the transparency experiment: path held, the chirp operator over the whole run."""
    human = replace(cfg.coupling.human, **CHIRP, chirp_s=cfg.sim.duration)
    return replace(cfg, path=replace(cfg.path, kind="hold"), coupling=replace(cfg.coupling, human=human))


def _lists(args: argparse.Namespace) -> tuple[list[str], list[str]]:
    archs = [a.strip() for a in args.architectures.split(",") if a.strip()]
    controllers = [c.strip() for c in args.controllers.split(",") if c.strip()]
    bad = [a for a in archs if a not in ARCHITECTURES]
    if bad or not archs:
        raise ValueError(f"--architectures: unknown {bad}; choose from {', '.join(ARCHITECTURES)}")
    bad = [c for c in controllers if c not in CONTROLLERS]
    if bad or not controllers:
        raise ValueError(f"--controllers: unknown {bad}; choose from {', '.join(CONTROLLERS)}")
    return archs, controllers


def main(cfg: Config | None, args: argparse.Namespace) -> int:
    from teleop.offline import sim as simcmd
    from teleop.offline import sweep
    from teleop.report import html as report

    try:
        archs, controllers = _lists(args)
        base = cfg if cfg is not None else apply(from_dict(DEFAULT), assignments(args.sets))
        delay_traces(base)
        if args.duration is not None:
            if not args.duration > 0:
                raise ValueError("--duration: must be > 0")
            base = replace(base, sim=replace(base.sim, duration=args.duration))
        configs = {a: replace(base, coupling=replace(base.coupling, architecture=a)) for a in archs}
        for a, c in configs.items():
            for name in controllers:
                err = force_source_error(c.coupling, name)
                if err:
                    raise ValueError(f"{a}: {err}")
            bounds = {d: getattr(c.channel, d).delay.practical_max() for d in ("m2s", "s2m")}
            for w in pd_warnings(c.coupling, bounds):
                print(f"teleop compare: warning: {w}", file=sys.stderr)
    except (ValueError, ConfigError) as err:
        print(f"teleop compare: {err}", file=sys.stderr)
        return 2
    out: Path = args.out
    names = ",".join(controllers)
    for a, c in configs.items():
        print(f"teleop compare: {a}: runs and the chirp experiment", flush=True)
        simcmd.main(c, names, None, args.seed, out / "runs" / a, None, False, quiet=True)
        simcmd.main(chirp_config(c), names, None, args.seed, out / "transparency" / a, None, False, quiet=True)
    sweep_parser = argparse.ArgumentParser(prog="teleop compare")
    sweep.add_parser(sweep_parser.add_subparsers())
    argv = ["sweep", "--controllers", names, "--delay-mean", args.delay_mean, "--seeds", str(args.seeds),
            "--set", f"coupling.architecture={','.join(archs)}", "--out", str(out / "sweep")]  # fmt: skip
    argv.append("--no-figures")  # the report draws the map
    if args.workers is not None:
        argv += ["--workers", str(args.workers)]
    if args.fresh:
        argv.append("--fresh")
    rc = sweep.main(base, sweep_parser.parse_args(argv))
    if rc != 0:
        return rc
    path, study = report.write(out)
    print(f"teleop compare: {len(study.runs)} runs, {len(study.sweeps)} sweep; wrote {path}")
    return 0
