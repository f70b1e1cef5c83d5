"""The ``teleop`` command: one entry point, one subcommand per job.

Each command's flags and its ``main`` live in its own module; this one builds the parser
from them, loads the config once (``--config FILE`` and ``--set KEY=VALUE``, through
``common.runtime.configfile``) and hands it over. ``teleop master|slave|channel`` and
``teleop link`` skip all of that: they start a process with its own flags.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from teleop.args import add_config_args, add_quiet_arg

# Commands that take a config (the others: report, router, link, secure)
CONFIGURED = ("sim", "run", "soak", "sweep", "compare", "bench", "warm")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="teleop",
        description="Bilateral teleoperation testbed for underwater manipulators "
        "(ANFIS + DOB impedance control of Wang et al. 2020, with baselines).",
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    from teleop.offline import sim

    sim.add_parser(sub)
    c = sub.add_parser(
        "config",
        help="print or check a configuration",
        description="Print the full default config, or validate a config file (with any --set applied) and print "
        "the effective config.",
    )
    g = c.add_mutually_exclusive_group(required=True)
    g.add_argument("--dump", action="store_true", help="print the full default config as TOML")
    g.add_argument(
        "--check", type=Path, metavar="FILE", help="validate FILE and print the effective config (defaults filled in)"
    )
    c.add_argument("--set", nargs="+", action="extend", default=[], metavar="KEY=VALUE", dest="sets",
                   help="keys set over the defaults (--dump) or the file's (--check)")  # fmt: skip

    from teleop.live import link, router, run, secure
    from teleop.offline import compare, sweep
    from teleop.report import html
    from teleop.soak import command as soak

    run.add_parser(sub)
    soak.add_parser(sub)
    sweep.add_parser(sub)
    compare.add_parser(sub)
    html.add_parser(sub)
    router.add_parser(sub)
    link.add_parser(sub)
    secure.add_parser(sub)
    for name, what in (("master", "the master side"), ("slave", "the slave side"), ("channel", "the delaying channel")):
        sub.add_parser(
            name,
            help=f"run {what} as a standalone process (same as python -m {name}; --help for flags)",
            add_help=False,
        )

    w = sub.add_parser(
        "warm",
        help="compile the kernels into numba's on-disk cache (once per edit of common/)",
        description="Compile every kernel a run uses (or load it from the cache) and print how long it took; "
        "teleop run, soak, sweep and bench do this themselves before they start processes.",
    )
    add_config_args(w)
    add_quiet_arg(w)
    from teleop import bench

    bench.add_parser(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] in ("master", "slave", "channel"):
        return _process(argv[0], argv[1:])
    if argv and argv[0] == "link":
        # A soak script's call into a live run, whose real-time processes leave this one a
        # fraction of the CPU: its own parser only (no config, numba or Rerun to import).
        from teleop.live import link

        parser = argparse.ArgumentParser(prog="teleop")
        link.add_parser(parser.add_subparsers(dest="command", required=True, metavar="COMMAND"))
        return link.main(parser.parse_args(argv))
    from common.config import ConfigError, to_toml
    from common.runtime import configfile

    args = build_parser().parse_args(argv)
    try:
        if args.command == "config":
            if args.dump:
                sys.stdout.write(to_toml(configfile.load(None, args.sets)))
            else:
                sys.stdout.write(to_toml(configfile.load(args.check, args.sets)))
            return 0
        cfg = None
        if args.command in CONFIGURED:
            # a sweep's --set are its axes: the sweep applies them, cell by cell
            sets = [] if args.command == "sweep" else args.sets
            cfg = configfile.load(args.config, sets)
    except ConfigError as err:
        print(f"teleop: config error: {err}", file=sys.stderr)
        return 2
    if args.command in ("sim", "run", "sweep", "soak") and not _check_controllers(cfg, args):
        return 2
    return _dispatch(cfg, args)


def _process(name: str, argv: list[str]) -> int:
    if name == "master":
        from master.process import main as master_main

        return master_main(argv)
    if name == "slave":
        from slave.process import main as slave_main

        return slave_main(argv)
    from channel.process import main as channel_main

    return channel_main(argv)


def _check_controllers(cfg: object, args: argparse.Namespace) -> bool:
    """Refuse a controller the coupling cannot run; warn where pd-damping's condition may not hold."""
    from common.control.controller import CONTROLLERS
    from common.coupling.pd_damping import pd_warnings
    from common.coupling.select import force_source_error

    named = getattr(args, "controller", None) or getattr(args, "controllers", None) or "anfis-dob"
    for c in CONTROLLERS if named == "all" else [x.strip() for x in named.split(",") if x.strip()]:
        err = force_source_error(cfg.coupling, c)
        if err:
            print(f"teleop: config error: {err}", file=sys.stderr)
            return False
    bounds = {d: getattr(cfg.channel, d).delay.practical_max() for d in ("m2s", "s2m")}
    for w in pd_warnings(cfg.coupling, bounds):
        print(f"teleop: warning: {w}", file=sys.stderr)
    return True


def _dispatch(cfg: object, args: argparse.Namespace) -> int:
    cmd = args.command
    if cmd == "sim":
        from teleop.offline import sim
        from teleop.warm import warm

        warm(cfg, "sim", "teleop sim", args.quiet)  # says what it is doing while the kernels compile
        return sim.main(cfg, args.controller, args.duration, args.seed, args.out, args.rrd, not args.no_figures)
    if cmd == "compare":
        from teleop.offline import compare

        return compare.main(cfg if args.config is not None else None, args)
    if cmd == "report":
        from teleop.report import html

        return html.main(args)
    if cmd == "secure":
        from teleop.live import secure

        return secure.main(args)
    if cmd == "router":
        from teleop.live import router

        return router.main(args)
    if cmd == "run":
        from teleop.live import run

        return run.main(cfg, args)
    if cmd == "sweep":
        from teleop.offline import sweep

        return sweep.main(cfg, args)
    if cmd == "soak":
        from teleop.soak import command as soak

        return soak.main(cfg, args)
    if cmd == "warm":
        from common.jit import cache_dir
        from teleop.warm import warm

        print(f"kernels ready in {warm(cfg, 'all', 'teleop warm', args.quiet):.1f} s (cache: {cache_dir()})")
        return 0
    if cmd == "bench":
        from teleop import bench

        return bench.main(cfg, int(args.steps), args.duration, int(args.repeats), args.json, int(args.sweep_runs),
                          int(args.startup_repeats), args.startup_window, args.quiet,
                          not args.no_cold_start)  # fmt: skip
    raise AssertionError(cmd)


if __name__ == "__main__":
    sys.exit(main())
