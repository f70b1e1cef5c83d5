"""The ``teleop`` command: one entry point, one subcommand per job."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

CONTROLLER_CHOICES = ("anfis-dob", "anfis", "dob", "rbf", "pid", "nominal", "all")


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not v > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
    return v


def _nonneg_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text!r}")
    return v


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="teleop",
        description="Bilateral teleoperation testbed for underwater manipulators "
        "(ANFIS + DOB impedance control of Wang et al. 2020, with baselines).",
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    s = sub.add_parser(
        "sim",
        help="run the offline lockstep simulator (deterministic) and write metrics, trace and figures",
        description="Run master, both channel directions and slave in lockstep on simulated time. "
        "Writes DIR/metrics.json, DIR/trace.npz and DIR/figures/*.png and prints one row per controller.",
    )
    s.add_argument(
        "--controller",
        choices=CONTROLLER_CHOICES,
        default="all",
        help="controller on both sides; 'all' runs every one (default: all)",
    )
    s.add_argument(
        "--duration",
        type=_positive_float,
        default=None,
        metavar="S",
        help="simulated seconds (default: sim.duration of the config, 20 s)",
    )
    s.add_argument(
        "--seed", type=_nonneg_int, default=1, metavar="N", help="seed of the channel's delay draws (default: 1)"
    )
    s.add_argument(
        "--out", type=Path, default=Path("out"), metavar="DIR", help="output folder, created if missing (default: out)"
    )
    s.add_argument(
        "--config",
        type=Path,
        default=None,
        metavar="FILE",
        help="TOML config; missing keys take the defaults of 'teleop config --dump'",
    )
    s.add_argument(
        "--rrd",
        type=Path,
        default=None,
        metavar="FILE",
        help="also write a Rerun recording of the run(s) to FILE (open with: rerun FILE)",
    )
    s.add_argument("--no-figures", action="store_true", help="skip the PNG figures (no matplotlib needed)")

    c = sub.add_parser(
        "config",
        help="print or check a configuration",
        description="Print the full default config, or validate a config file.",
    )
    g = c.add_mutually_exclusive_group(required=True)
    g.add_argument("--dump", action="store_true", help="print the full default config as TOML")
    g.add_argument(
        "--check", type=Path, metavar="FILE", help="validate FILE and print the effective config (defaults filled in)"
    )

    from teleop import runner

    runner.add_parser(sub)
    from teleop import soak

    soak.add_parser(sub)
    from teleop import sweep

    sweep.add_parser(sub)
    from teleop import compare, report

    compare.add_parser(sub)
    report.add_parser(sub)
    from teleop import router

    router.add_parser(sub)
    from teleop import linkcmd

    linkcmd.add_parser(sub)
    from teleop import secure

    secure.add_parser(sub)
    for name, what in (("master", "the master side"), ("slave", "the slave side"), ("channel", "the delaying channel")):
        sub.add_parser(
            name,
            help=f"run {what} as a standalone process (same as python -m {name}; --help for flags)",
            add_help=False,
        )

    sub.add_parser(
        "warm",
        help="compile the kernels into numba's on-disk cache (once per edit of common/)",
        description="Compile every kernel a run uses (or load it from the cache) and print how long it took; "
        "teleop run, soak, sweep and bench do this themselves before they start processes.",
    )

    b = sub.add_parser(
        "bench",
        help="measure step cost, offline real-time factor, sweep throughput and start-up, beside a naive baseline",
        description="Per-side control+plant step cost (median, p99) for every controller, the offline "
        "real-time factor, the sweep throughput and the processes' start-up time, each beside the naive "
        "numpy reference (benchmarks/naive.py) measured in the same run.",
    )
    b.add_argument(
        "--steps", type=_positive_float, default=5000, metavar="N", help="timed steps per controller (default: 5000)"
    )
    b.add_argument(
        "--duration",
        type=_positive_float,
        default=20.0,
        metavar="S",
        help="simulated seconds for the real-time factor (default: 20)",
    )
    b.add_argument(
        "--repeats",
        type=_positive_float,
        default=3,
        metavar="N",
        help="offline runs to take the median of (default: 3)",
    )
    b.add_argument(
        "--sweep-runs",
        type=_positive_float,
        default=192,
        metavar="N",
        help="runs of --duration seconds in the sweep throughput figure, a third per controller (default: 192)",
    )
    b.add_argument("--config", type=Path, default=None, metavar="FILE", help="TOML config")
    b.add_argument("--json", action="store_true", help="print JSON instead of a table")
    return p  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] in ("master", "slave"):
        from teleop.sideproc import main as side_main

        return side_main(argv[0], argv[1:])
    if argv and argv[0] == "channel":
        from channel.process import main as channel_main

        return channel_main(argv[1:])
    if argv and argv[0] == "link":
        # A soak script's call into a live run, whose real-time processes leave this one a
        # fraction of the CPU: its own parser only (no config, numba or Rerun to import).
        from teleop import linkcmd

        parser = argparse.ArgumentParser(prog="teleop")
        linkcmd.add_parser(parser.add_subparsers(dest="command", required=True, metavar="COMMAND"))
        return linkcmd.main(parser.parse_args(argv))
    from common import config as config_mod
    from common.config import ConfigError

    args = build_parser().parse_args(argv)
    try:
        if args.command == "config":
            if args.dump:
                sys.stdout.write(config_mod.to_toml(config_mod.Config()))
            else:
                sys.stdout.write(config_mod.to_toml(config_mod.load(args.check)))
            return 0
        cfg = config_mod.load(getattr(args, "config", None))
    except ConfigError as err:
        print(f"teleop: config error: {err}", file=sys.stderr)
        return 2
    if args.command in ("sim", "run", "sweep", "soak"):
        from common.controller import CONTROLLERS
        from common.coupling import force_source_error, pd_warnings

        named = getattr(args, "controller", None) or getattr(args, "controllers", None) or "anfis-dob"
        for c in CONTROLLERS if named == "all" else [x.strip() for x in named.split(",") if x.strip()]:
            err = force_source_error(cfg.coupling, c)
            if err:
                print(f"teleop: config error: {err}", file=sys.stderr)
                return 2

        bounds = {d: getattr(cfg.channel, d).delay.practical_max() for d in ("m2s", "s2m")}
        for w in pd_warnings(cfg.coupling, bounds):
            print(f"teleop: warning: {w}", file=sys.stderr)
    if args.command == "sim":
        from teleop import simcmd

        return simcmd.main(cfg, args.controller, args.duration, args.seed, args.out, args.rrd, not args.no_figures)
    if args.command == "compare":
        from teleop import compare

        return compare.main(cfg if args.config is not None else None, args)
    if args.command == "report":
        from teleop import report

        return report.main(args)
    if args.command == "secure":
        from teleop import secure

        return secure.main(args)
    if args.command == "router":
        from teleop import router

        return router.main(args)
    if args.command == "run":
        from teleop import runner

        return runner.main(cfg, args)
    if args.command == "sweep":
        from teleop import sweep

        return sweep.main(cfg, args)
    if args.command == "soak":
        from teleop import soak

        return soak.main(cfg, args)
    if args.command == "warm":
        from common.jit import cache_dir
        from teleop.warm import warm

        print(f"kernels ready in {warm(cfg):.1f} s (cache: {cache_dir()})")
        return 0
    if args.command == "bench":
        from teleop import bench

        return bench.main(cfg, int(args.steps), args.duration, int(args.repeats), args.json, int(args.sweep_runs))
    raise AssertionError(args.command)


if __name__ == "__main__":
    sys.exit(main())
