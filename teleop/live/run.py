"""``teleop run``: a Rerun hub, then channel, slave and master as three child processes.

Order of events: validate the config; start the Rerun hub (``serve``: web
viewer, ``spawn``: native viewer) and wait for its port; start the channel
(Zenoh router on a free loopback port, the run's time origin) and wait for its
port; start slave and master as Zenoh clients of it; wait until all three hold
their liveliness tokens and the channel has fixed the origin; run for
``--duration`` (the children stop themselves) or until Ctrl-C (forwarded as
SIGINT: every child flushes and exits 0). A child that dies early makes the
run stop the others and exit 1, naming it. At the end the per-process
statistics and traces become ``OUT/run.json`` and the per-process .rrd files
are merged into one recording.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path
from typing import Any

from common.config import Config, to_dict
from common.runtime import topics
from common.runtime.stats import write_json
from teleop.live.supervisor import (
    NAMES,
    SHUTDOWN_GRACE_S,
    Child,
    Launch,
    add_launch_args,
    kill_group,
    merge_recordings,
    parse_rerun,
    resolve_rt,
    start_hub,
    stop_all,
    wait_connected,
    wait_port,
    write_config,
)
from teleop.warm import warm


def add_parser(sub: argparse._SubParsersAction) -> None:
    r = sub.add_parser(
        "run",
        help="run master, slave and channel as three real-time processes with live Rerun",
        description="Start a Rerun hub, then channel, slave and master as child processes on Zenoh "
        "(loopback, explicit endpoints), run, stop them cleanly and write OUT/run.json.",
    )
    add_launch_args(r)
    r.add_argument("--duration", type=float, default=20.0, metavar="S", help="run length [s] (default: 20)")
    r.add_argument("--out", type=Path, default=Path("out/run"), metavar="DIR", help="output folder (default: out/run)")
    r.add_argument(
        "--zenoh-config",
        type=Path,
        default=None,
        metavar="FILE",
        help="zenoh JSON5 config given to all three processes",
    )
    r.add_argument("--pin", action="store_true", help="pin master to CPU 0 and slave to CPU 1")
    r.add_argument("--input", default=None, metavar="SPEC",
                   help="the master's live operator input (coupling.human.model = 'device'): auto, "
                        "evdev:PATH, script:FILE or none (default: auto under that model)")  # fmt: skip
    r.add_argument(
        "--secure",
        type=Path,
        default=None,
        metavar="DIR",
        help="run over mutual TLS with passwords and an ACL, from the files of 'teleop secure --out DIR'",
    )


STALE = ("master", "slave", "channel")


def main(cfg: Config, args: argparse.Namespace) -> int:
    try:
        mode, arg = parse_rerun(args.rerun)
        run_id = topics.check_run_id(args.run_id or f"run-{time.strftime('%Y%m%d-%H%M%S')}-{uuid.uuid4().hex[:4]}")
        if getattr(args, "input", None) is not None:  # a bad --input stops the run before any process starts
            from master.process import operator_input

            source = operator_input(args.input, cfg.coupling.human.model)
            if source is not None:
                source.close()
    except ValueError as err:
        print(f"teleop run: {err}", file=sys.stderr)
        return 2
    if args.duration <= 0:
        print("teleop run: --duration must be > 0", file=sys.stderr)
        return 2
    if args.secure is not None:
        missing = [f"{n}.json5" for n in ("channel", "master", "slave", "operator")
                   if not (args.secure / f"{n}.json5").exists()]  # fmt: skip
        if missing:
            print(f"teleop run: --secure {args.secure}: missing {', '.join(missing)} (make them with teleop secure "
                  f"--out {args.secure})", file=sys.stderr)  # fmt: skip
            return 2
    resolve_rt(args)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    # Leftovers of an earlier run in the same folder must never be mistaken for this run's.
    for name in STALE:
        for suffix in (".json", ".status.json", ".rrd", ".log"):
            (out / f"{name}{suffix}").unlink(missing_ok=True)
        for f in out.glob(f"{name}.*.trace"):
            f.unlink()
    for f in ("run.json", "session.json", "recording.rrd"):
        (out / f).unlink(missing_ok=True)
    config = write_config(out, cfg)
    warm(cfg, "live", "teleop run", args.quiet)  # compiled kernels into numba's cache before any child needs them
    hub: subprocess.Popen | None = None
    keep_viewer = False
    try:
        grpc_url: str | None = arg if mode == "connect" else None
        if mode in ("serve", "spawn"):
            try:
                hub, grpc_url = start_hub(mode, args, out)
            except (ValueError, RuntimeError) as err:
                print(f"teleop run: {err}", file=sys.stderr)
                return 2 if isinstance(err, ValueError) else 1
        code, failure, interrupted = _run_children(cfg, args, out, run_id, Launch(args, run_id, mode, grpc_url, config))
        merged = merge_recordings(out, mode, arg) if mode != "off" else None
        _print_summary(json.loads((out / "run.json").read_text()), out, merged)
        if failure:
            print(f"teleop run: FAILED: {failure}", file=sys.stderr)
        if mode == "serve" and sys.stdin.isatty() and not interrupted and failure is None:
            print("teleop run: the viewer stays up; Ctrl-C to close it", flush=True)
            with contextlib.suppress(KeyboardInterrupt):
                hub.wait()
        keep_viewer = mode == "spawn"  # a native viewer window is the user's to close
        return code
    finally:
        if hub is not None and not keep_viewer:
            kill_group(hub)


def _run_children(cfg: Config, args: argparse.Namespace, out: Path, run_id: str,
                  launch: Launch) -> tuple[int, str | None, bool]:  # fmt: skip
    """Start, supervise and stop the three children; write run.json: (exit code, failure, interrupted)."""
    endpoint = launch.endpoint
    children: list[Child] = []
    t_start = time.monotonic()
    failure: str | None = None
    interrupted = threading.Event()

    def on_signal(signum: int, frame: object) -> None:
        interrupted.set()

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        ch = Child("channel", launch.argv("channel", out), out)
        children.append(ch)
        if not wait_port(launch.port, 30.0, ch.proc):
            failure = f"channel did not listen on {endpoint} ({ch.describe_exit()}); see {ch.log_path}"
        else:
            for name in ("slave", "master"):
                children.append(Child(name, launch.argv(name, out), out))
            # What the metrics at the end import (scipy.stats: ~1.3 s), while the children start
            # up rather than after the run.
            threading.Thread(target=importlib.import_module, args=("scipy.stats",), daemon=True).start()
            pids = {c.name: c.proc.pid for c in children} | {"supervisor": os.getpid()}
            write_json(out / "session.json", {"run_id": run_id, "zenoh_endpoint": endpoint, "pids": pids})
            t0, failure = wait_connected(launch, args.connect_timeout, children, interrupted)
            if t0 is not None:
                rt = f"SCHED_FIFO {args.rt_priority}" if args.rt_priority is not None else "no real-time priority"
                print(f"teleop run: {run_id}: channel, slave and master connected at {endpoint} ({rt}); "
                      f"origin in {t0 - time.time():.2f} s; running {args.duration:g} s (Ctrl-C stops)",
                      flush=True)  # fmt: skip
                failure = _supervise(children, t0, args.duration, interrupted)
    finally:
        stop_all(children)
        for s, h in old.items():
            signal.signal(s, h)
    if failure is None:
        bad = [c for c in children if c.proc.returncode != 0]
        if bad:
            failure = "; ".join(f"{c.name} {c.describe_exit()}" for c in bad)
    doc = _compose(cfg, args, out, run_id, failure, time.monotonic() - t_start)
    write_json(out / "run.json", doc)
    return (0 if failure is None else 1), failure, interrupted.is_set()


def _supervise(children: list[Child], t0: float, duration: float, interrupted: threading.Event) -> str | None:
    """Wait for the run to end; a child that exits early, or hangs at the end, is a failure."""
    end = t0 + duration
    while True:
        if interrupted.is_set():
            return None
        now = time.time()
        if now > end + SHUTDOWN_GRACE_S:
            hung = [c.name for c in children if c.proc.poll() is None]
            return f"{', '.join(hung)} did not stop within {SHUTDOWN_GRACE_S:.0f} s of the end of the run"
        for c in children:
            rc = c.proc.poll()
            if rc is None:
                continue
            # Sides stop at the end of the run, the channel 1 s after; earlier is a death.
            due = end + (1.0 if c.name == "channel" else 0.0) - 0.25
            if rc != 0 or now < due:
                return f"{c.name} died at t = {now - t0:.2f} s ({c.describe_exit()}); see {c.log_path}"
        if all(c.proc.poll() is not None for c in children):
            return None
        time.sleep(0.05)


def _compose(cfg: Config, args: argparse.Namespace, out: Path, run_id: str, failure: str | None,
             wall_s: float) -> dict[str, Any]:  # fmt: skip
    processes: dict[str, Any] = {}
    for name in NAMES:
        p = out / f"{name}.json"
        if p.exists():
            try:
                processes[name] = json.loads(p.read_text())
            except ValueError:
                processes[name] = {"error": f"unreadable {p.name}"}
        else:
            processes[name] = {"error": "no stats written (the process died before it could)"}
    metrics: dict[str, Any] = {}
    traces = ("master.ticks", "master.rx", "slave.ticks", "slave.rx", "channel.m2s", "channel.s2m")
    if all((out / f"{t}.trace").exists() for t in traces):
        from teleop.live.runmetrics import live_metrics

        try:
            metrics = live_metrics(cfg, out, args.controller, args.seed, processes)
        except (ValueError, KeyError, OSError) as err:
            metrics = {"error": f"cannot compute metrics: {err}"}
    return {
        "run_id": run_id,
        "controller": args.controller,
        "accounting": accounting(processes),
        "duration_s": args.duration,
        "seed": args.seed,
        "wall_s": wall_s,
        "ok": failure is None,
        "failure": failure,
        "processes": processes,
        "metrics": metrics,
        "config": to_dict(cfg),
    }


def accounting(processes: dict[str, Any]) -> dict[str, Any]:
    """Where every packet a sender published went, per direction.

    published = arrived at the channel + lost on the way there;
    arrived (+ duplicates made) = dropped by cause + delivered + due after the end + in flight at the end;
    delivered = received (the receivers keep listening 0.25 s after their last tick);
    received = accepted + rejected by reason (stale and duplicate ones are superseded).
    ``unaccounted`` counts what no category explains; it should be 0.
    """
    out: dict[str, Any] = {}
    ch = processes.get("channel", {}).get("directions", {})
    for d, sender, receiver in (("m2s", "master", "slave"), ("s2m", "slave", "master")):
        s, r, c = processes.get(sender, {}), processes.get(receiver, {}), ch.get(d)
        if c is None or "published" not in s or "packets" not in r:
            out[d] = {"error": "incomplete stats (a process died before writing them)"}
            continue
        dropped = sum(c["dropped"].values())
        pk = r["packets"]
        out[d] = {
            "published": s["published"],
            "channel_in": c["in"],
            "lost_before_channel": s["published"] - c["in"],
            "dropped": c["dropped"],
            "duplicated": c["duplicated"],
            "delivered": c["delivered"],
            "in_flight_at_end": c["in_flight_at_end"],
            "due_after_end": c["due_after_end"],
            "received": pk["received"],
            "accepted": pk["accepted"],
            "rejected": pk["rejected"],
            "unaccounted": {
                "channel": c["in"]
                + c["duplicated"]
                - dropped
                - c["delivered"]
                - c["due_after_end"]
                - c["in_flight_at_end"],
                "channel_to_receiver": c["delivered"] - pk["received"],
                "receiver": pk["received"] - pk["accepted"] - sum(pk["rejected"].values()),
            },
        }
    return out


def _f(v: float | None, scale: float = 1.0, fmt: str = "{:.0f}") -> str:
    return "n/a" if v is None else fmt.format(v * scale)


def _print_summary(doc: dict[str, Any], out: Path, merged: Path | None) -> None:
    """A few lines for the terminal; everything is in run.json. Missing figures print as n/a."""
    p = doc["processes"]
    for name in ("master", "slave"):
        s = p.get(name, {})
        if "lateness_us" in s:
            lat, pk = s["lateness_us"], s["packets"]
            print(f"{name:<7} ticks {s['ticks']:>6}  overruns {s['overruns']:>4}  skipped {s['skipped']:>4}  "
                  f"lateness p50 {_f(lat['p50'])} p99 {_f(lat['p99'])} max {_f(lat['max'])} us  "
                  f"packets {pk['received']} in, {pk['accepted']} accepted, rejected {pk['rejected']}")  # fmt: skip
    c = p.get("channel", {})
    if "release_error_us" in c:
        e = c["release_error_us"]
        dirs = "; ".join(
            f"{d}: {v['in']} in, {v['delivered']} out, dropped {v['dropped']}, "
            f"delay mean {_f(v['delay_s']['mean'], 1e3, '{:.1f}')} ms"
            for d, v in c.get("directions", {}).items()
        )
        print(f"channel release error p50 {_f(e['p50'])} p99 {_f(e['p99'])} max {_f(e['max'])} us; {dirs}")
    m = doc.get("metrics", {})
    if "slave_impedance_rmse_m" in m:
        x = m["transport_extra_latency_us"]["m2s"]
        print(f"metrics: slave impedance {_f(m['slave_impedance_rmse_m'], 1e3, '{:.3f}')} mm, master impedance "
              f"{_f(m['master_impedance_rmse_m'], 1e3, '{:.3f}')} mm, force {_f(m['force_rmse_n'], 1, '{:.3f}')} N; "
              f"transport adds p50 {_f(x['p50'])} / p99 {_f(x['p99'])} us (m2s)")  # fmt: skip
    print(f"wrote {out / 'run.json'}" + (f" and {merged}" if merged else ""))
