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
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.parse
import uuid
from pathlib import Path
from typing import Any

from common.config import Config, to_dict
from common.controller import CONTROLLERS
from teleop import topics
from teleop.stats import write_json
from teleop.warm import warm

NAMES = ("channel", "slave", "master")
SHUTDOWN_GRACE_S = 30.0
PREFIX = {"channel": "channel", "slave": "slave  ", "master": "master "}


def add_launch_args(r: argparse.ArgumentParser) -> None:
    """Flags of every command that launches the three processes (teleop run, teleop soak)."""
    r.add_argument("--config", type=Path, default=None, metavar="FILE", help="TOML config")
    r.add_argument("--controller", choices=CONTROLLERS, default="anfis-dob", help="controller (default: anfis-dob)")
    r.add_argument("--seed", type=int, default=1, help="seed of the channel's delay draws (default: 1)")
    r.add_argument("--run-id", default=None, help="run id (default: generated)")
    r.add_argument(
        "--rerun",
        nargs="+",
        default=["serve"],
        metavar="MODE",
        help="serve (web viewer on localhost, default), spawn (native viewer, needs a display), "
        "connect URL, save FILE.rrd (also save:FILE), or off",
    )
    r.add_argument("--web-port", type=int, default=9090, help="web viewer port for --rerun serve (default: 9090)")
    r.add_argument("--grpc-port", type=int, default=None, help="Rerun hub gRPC port (default: a free port)")
    r.add_argument("--zenoh-port", type=int, default=None, help="channel's Zenoh listen port (default: a free port)")
    r.add_argument(
        "--rt-priority",
        type=int,
        default=None,
        metavar="N",
        help="SCHED_FIFO priority for all three processes; the sides then sleep, never spin "
        "(default: 10 where permitted, i.e. as root or with an RLIMIT_RTPRIO; else none)",
    )
    r.add_argument("--no-rt", action="store_true", help="never use SCHED_FIFO, even where permitted")
    r.add_argument("--connect-timeout", type=float, default=60.0, metavar="S",
                   help="give up if the processes are not all connected after S s (default: 60)")  # fmt: skip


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


def parse_rerun(tokens: list[str]) -> tuple[str, str | None]:
    """(mode, argument) from ``--rerun`` tokens; raises ValueError with a clear message."""
    first = tokens[0]
    if ":" in first and first.split(":", 1)[0] in ("save", "connect"):
        mode, arg = first.split(":", 1)
        rest = tokens[1:]
    else:
        mode, arg = first, (tokens[1] if len(tokens) > 1 else None)
        rest = tokens[2:]
    if rest or mode not in ("serve", "spawn", "connect", "save", "off"):
        raise ValueError(f"--rerun: expected serve | spawn | connect URL | save FILE | off, got {' '.join(tokens)!r}")
    if mode in ("connect", "save") and not arg:
        raise ValueError(f"--rerun {mode}: needs {'a URL' if mode == 'connect' else 'a FILE'}")
    if mode in ("serve", "spawn", "off") and arg:
        raise ValueError(f"--rerun {mode}: takes no argument, got {arg!r}")
    return mode, arg


def rt_permitted() -> bool:
    """Whether this user may use SCHED_FIFO (root, or a non-zero RLIMIT_RTPRIO)."""
    import resource

    return os.geteuid() == 0 or resource.getrlimit(resource.RLIMIT_RTPRIO)[0] > 0


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_port(port: int, timeout: float, alive: Any = None) -> bool:
    """Poll until something accepts TCP connections on 127.0.0.1:port."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if alive is not None and alive.poll() is not None:
            return False
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.2):
                return True
        except OSError:
            time.sleep(0.05)
    return False


def port_free(port: int) -> bool:
    with socket.socket() as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def _kill_group(p: subprocess.Popen) -> None:
    """Stop a child and everything it spawned (the venv's ``rerun`` is a wrapper around the binary)."""
    with contextlib.suppress(ProcessLookupError):
        os.killpg(p.pid, signal.SIGTERM)
    try:
        p.wait(timeout=10)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(p.pid, signal.SIGKILL)
        p.wait()


def rerun_binary() -> str:
    exe = Path(sys.executable).parent / "rerun"
    return str(exe) if exe.exists() else "rerun"


class Child:
    """A child process whose stderr is copied to OUT/<name>.log and to ours, prefixed."""

    def __init__(self, name: str, argv: list[str], out: Path) -> None:
        self.name = name
        self.log_path = out / f"{name}.log"
        self.proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                     stderr=subprocess.PIPE, start_new_session=True)  # fmt: skip
        self._relay = threading.Thread(target=self._copy, daemon=True)
        self._relay.start()

    def _copy(self) -> None:
        with self.log_path.open("wb") as f:
            for line in self.proc.stderr:
                f.write(line)
                f.flush()
                text = line.decode("utf-8", "replace").rstrip()
                if text.startswith("[") or "error" in text.lower() or "Traceback" in text:
                    print(f"{PREFIX.get(self.name, self.name)} | {text}", file=sys.stderr, flush=True)

    def signal(self, sig: int) -> None:
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                self.proc.send_signal(sig)

    def describe_exit(self) -> str:
        rc = self.proc.returncode
        if rc is None:
            return "still running"
        if rc < 0:
            return f"killed by {signal.Signals(-rc).name}"
        return f"exit code {rc}"


def _stop_all(children: list[Child], grace: float = 10.0) -> None:
    for c in children:
        c.signal(signal.SIGINT)
    deadline = time.monotonic() + grace
    for c in children:
        try:
            c.proc.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            c.proc.kill()
            c.proc.wait()


def _wait_connected(
    endpoint: str, run_id: str, zenoh_config: Path | None, timeout: float, children: list[Child],
    interrupted: threading.Event,
) -> tuple[float | None, str | None]:  # fmt: skip
    """Watch liveliness and the origin from a client session: (t0, error); (None, None) if interrupted."""
    import zenoh

    from teleop import origin as origin_mod

    cfg = zenoh.Config.from_file(str(zenoh_config)) if zenoh_config else zenoh.Config()
    cfg.insert_json5("mode", '"client"')
    cfg.insert_json5("connect/endpoints", json.dumps([endpoint]))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    seen: set[str] = set()
    with zenoh.open(cfg) as s:
        sub = s.liveliness().declare_subscriber(
            topics.alive(run_id), lambda smp: seen.add(str(smp.key_expr).rsplit("/", 1)[-1]), history=True
        )
        deadline = time.monotonic() + timeout
        try:
            while time.monotonic() < deadline:
                if interrupted.is_set():
                    return None, None
                for c in children:
                    if c.proc.poll() is not None:
                        return None, f"{c.name} exited while connecting ({c.describe_exit()}); see {c.log_path}"
                if seen >= set(NAMES):
                    try:
                        t0, _, _ = origin_mod.fetch(s, run_id, interrupted, timeout_s=5.0, samples=1)
                        return t0, None
                    except TimeoutError:
                        pass
                    except origin_mod.StoppedError:
                        return None, None
                interrupted.wait(0.05)
        finally:
            sub.undeclare()
    missing = sorted(set(NAMES) - seen)
    return None, f"not connected after {timeout:.0f} s: no liveliness from {', '.join(missing)}"


def _start_hub(mode: str, args: argparse.Namespace, out: Path,
               who: str = "teleop run") -> tuple[subprocess.Popen | None, str | None]:  # fmt: skip
    """Start the Rerun hub for serve/spawn and wait for it: (process, gRPC URL).

    Raises ValueError for a usage problem, RuntimeError when the hub fails.
    """
    if mode == "spawn" and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise ValueError("--rerun spawn needs a display (DISPLAY is not set); use --rerun serve")
    gport = args.grpc_port or free_port()
    if mode == "serve" and not port_free(args.web_port):
        web = free_port()
        print(f"{who}: web port {args.web_port} is busy; using {web}", file=sys.stderr)
        args.web_port = web
    cmd = [rerun_binary(), "--port", str(gport), "--bind", "127.0.0.1", "--expect-data-soon"]
    if mode == "serve":
        cmd += ["--serve-web", "--web-viewer-port", str(args.web_port), "--server-memory-limit", "2GiB"]
    hub = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=(out / "rerun.log").open("wb"),
                           stderr=subprocess.STDOUT, start_new_session=True)  # fmt: skip
    ok = wait_port(gport, 20.0, hub) and (mode != "serve" or wait_port(args.web_port, 20.0, hub))
    if not ok or hub.poll() is not None:
        _kill_group(hub)
        raise RuntimeError(f"the Rerun hub did not come up; see {out / 'rerun.log'}")
    url = f"rerun+http://127.0.0.1:{gport}/proxy"
    if mode == "serve":
        q = urllib.parse.quote(url, safe="")
        print(f"{who}: live viewer at http://127.0.0.1:{args.web_port}/?url={q}", flush=True)
    return hub, url


STALE = ("master", "slave", "channel")


def main(cfg: Config, args: argparse.Namespace) -> int:
    try:
        mode, arg = parse_rerun(args.rerun)
        run_id = topics.check_run_id(args.run_id or f"run-{time.strftime('%Y%m%d-%H%M%S')}-{uuid.uuid4().hex[:4]}")
        if getattr(args, "input", None) is not None:  # a bad --input stops the run before any process starts
            from teleop.sideproc import operator_input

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
    if args.no_rt:
        args.rt_priority = None
    elif args.rt_priority is None and rt_permitted():
        args.rt_priority = 10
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
    warm(cfg)  # compiled kernels into numba's cache before any child needs them
    hub: subprocess.Popen | None = None
    keep_viewer = False
    try:
        grpc_url: str | None = arg if mode == "connect" else None
        if mode in ("serve", "spawn"):
            try:
                hub, grpc_url = _start_hub(mode, args, out)
            except (ValueError, RuntimeError) as err:
                print(f"teleop run: {err}", file=sys.stderr)
                return 2 if isinstance(err, ValueError) else 1
        code, failure, interrupted = _run_children(cfg, args, out, run_id, mode, grpc_url)
        merged = _merge_recordings(out, mode, arg) if mode != "off" else None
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
            _kill_group(hub)


class Launch:
    """How to start each child of one run (also used by ``teleop soak`` to restart one)."""

    def __init__(self, args: argparse.Namespace, run_id: str, mode: str, grpc_url: str | None) -> None:
        self.args = args
        self.run_id = run_id
        zport = args.zenoh_port or free_port()
        self.port = zport
        self.secure: Path | None = getattr(args, "secure", None)
        self.endpoint = f"tls/localhost:{zport}" if self.secure else f"tcp/127.0.0.1:{zport}"
        common = ["--run-id", run_id, "--duration", str(args.duration), "--no-multicast-scouting"]
        if args.config is not None:
            common += ["--config", str(args.config)]
        if mode == "off":
            common += ["--no-rerun"]
        elif grpc_url:
            common += ["--rerun-url", grpc_url]
        self.common = common

    def zconf(self, name: str) -> list[str]:
        """Each process's Zenoh config: its own identity in a secured run, else the shared file, if any."""
        if self.secure:
            return ["--zenoh-config", str(self.secure / f"{name}.json5")]
        zc = getattr(self.args, "zenoh_config", None)
        return ["--zenoh-config", str(zc)] if zc is not None else []

    def watcher_config(self) -> Path | None:
        """The Zenoh config of a supervisor's own client session."""
        return self.secure / "operator.json5" if self.secure else getattr(self.args, "zenoh_config", None)

    def argv(self, name: str, out: Path, *extra: str) -> list[str]:
        args = self.args
        py = [sys.executable, "-m"]
        if name == "channel":
            own = ["--listen", self.endpoint, "--mode", "router", "--seed", str(args.seed)]
            if args.rt_priority is not None:
                own += ["--rt-priority", str(args.rt_priority)]
        else:
            own = ["--connect", self.endpoint, "--mode", "client", "--controller", args.controller]
            if args.rt_priority is not None:
                # A spinning SCHED_FIFO loop would starve the other two processes on 2 cores.
                own += ["--rt-priority", str(args.rt_priority), "--spin-us", "0"]
            if getattr(args, "pin", False):
                own += ["--cpu", "0" if name == "master" else "1"]
            if name == "master" and getattr(args, "input", None) is not None:
                own += ["--input", args.input]
        return [*py, name, *own, *self.common, "--out", str(out), *self.zconf(name), *extra]


def _run_children(cfg: Config, args: argparse.Namespace, out: Path, run_id: str, mode: str,
                  grpc_url: str | None) -> tuple[int, str | None, bool]:  # fmt: skip
    """Start, supervise and stop the three children; write run.json: (exit code, failure, interrupted)."""
    launch = Launch(args, run_id, mode, grpc_url)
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
            pids = {c.name: c.proc.pid for c in children} | {"supervisor": os.getpid()}
            write_json(out / "session.json", {"run_id": run_id, "zenoh_endpoint": endpoint, "pids": pids})
            t0, failure = _wait_connected(endpoint, run_id, launch.watcher_config(), args.connect_timeout,
                                          children, interrupted)  # fmt: skip
            if t0 is not None:
                rt = f"SCHED_FIFO {args.rt_priority}" if args.rt_priority is not None else "no real-time priority"
                print(f"teleop run: {run_id}: channel, slave and master connected at {endpoint} ({rt}); "
                      f"origin in {t0 - time.time():.2f} s; running {args.duration:g} s (Ctrl-C stops)",
                      flush=True)  # fmt: skip
                failure = _supervise(children, t0, args.duration, interrupted)
    finally:
        _stop_all(children)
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
        from teleop.runmetrics import live_metrics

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


def _merge_recordings(out: Path, mode: str, arg: str | None) -> Path | None:
    parts = [out / f"{n}.rrd" for n in ("master", "slave", "channel", "soak") if (out / f"{n}.rrd").exists()]
    parts += sorted(out.glob("restarts/*/*.rrd"))  # instances a soak restarted
    if not parts:
        return None
    target = Path(arg) if mode == "save" and arg else out / "recording.rrd"
    target.parent.mkdir(parents=True, exist_ok=True)
    r = subprocess.run([rerun_binary(), "rrd", "merge", "--continue-on-error", *map(str, parts), "-o", str(target)],
                       capture_output=True, text=True)  # fmt: skip
    if r.returncode != 0:
        print(f"teleop run: merging the recordings failed: {r.stderr.strip()[-500:]}", file=sys.stderr)
        return None
    return target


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
