"""Starting, watching and stopping the three processes of a run: what ``teleop run`` and
``teleop soak`` share.

``Launch`` is the run's graph as data: the three processes (channel, slave, master),
the endpoint the sides connect to, each one's command line. ``start_hub`` starts the
Rerun hub (``serve``: web viewer, ``spawn``: native viewer) and waits for its port;
``Child`` starts a process with its stderr copied to ``OUT/<name>.log`` and to ours;
``wait_connected`` waits until all three hold their liveliness tokens and the channel
has fixed the origin; ``stop_all`` stops them (SIGINT: each flushes and exits 0);
``merge_recordings`` makes one .rrd of theirs.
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
from pathlib import Path
from typing import TYPE_CHECKING, Any

from common.config import Config, to_toml
from common.control.controller import CONTROLLERS
from common.runtime import topics
from common.runtime.zsession import DEFAULT_RETRY
from teleop.args import add_config_args, add_quiet_arg

if TYPE_CHECKING:
    import zenoh

NAMES = ("channel", "slave", "master")
SHUTDOWN_GRACE_S = 30.0
PREFIX = {"channel": "channel", "slave": "slave  ", "master": "master "}


def add_launch_args(r: argparse.ArgumentParser) -> None:
    """Flags of every command that launches the three processes (teleop run, teleop soak)."""
    add_config_args(r)
    add_quiet_arg(r)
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


def kill_group(p: subprocess.Popen) -> None:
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


def stop_all(children: list[Child], grace: float = 10.0) -> None:
    for c in children:
        c.signal(signal.SIGINT)
    deadline = time.monotonic() + grace
    for c in children:
        try:
            c.proc.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            c.proc.kill()
            c.proc.wait()


def wait_connected(
    launch: Launch, timeout: float, children: list[Child], interrupted: threading.Event
) -> tuple[float | None, str | None]:
    """Watch liveliness and the origin from a client session: (t0, error); (None, None) if interrupted."""
    import zenoh

    from common.runtime import origin as origin_mod

    run_id = launch.run_id
    seen: set[str] = set()
    with zenoh.open(launch.watcher(retry=False)) as s:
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


def start_hub(mode: str, args: argparse.Namespace, out: Path,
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
        kill_group(hub)
        raise RuntimeError(f"the Rerun hub did not come up; see {out / 'rerun.log'}")
    url = f"rerun+http://127.0.0.1:{gport}/proxy"
    if mode == "serve":
        q = urllib.parse.quote(url, safe="")
        print(f"{who}: live viewer at http://127.0.0.1:{args.web_port}/?url={q}", flush=True)
    return hub, url


def resolve_rt(args: argparse.Namespace) -> None:
    """``args.rt_priority`` as the processes get it: None under ``--no-rt``, else the flag's,
    else 10 where SCHED_FIFO is permitted."""
    if args.no_rt:
        args.rt_priority = None
    elif args.rt_priority is None and rt_permitted():
        args.rt_priority = 10


def write_config(out: Path, cfg: Config) -> Path:
    """The run's effective config (the file's, with every ``--set``) as ``OUT/config.toml``, the
    one file every process of the run reads; its absolute path."""
    path = (out / "config.toml").resolve()
    path.write_text(to_toml(cfg), encoding="utf-8")
    return path


class Launch:
    """The graph of one run as data: its three processes (NAMES), the endpoint the sides connect
    to, and each process's command line (``argv``), built once from the command's flags, so
    that ``teleop run`` starts them and ``teleop soak`` restarts one the same way.

    ``config``: the run's effective config file (``write_config``), which every process reads."""

    def __init__(self, args: argparse.Namespace, run_id: str, mode: str, grpc_url: str | None, config: Path) -> None:
        self.args = args
        self.run_id = run_id
        self.config = config
        zport = args.zenoh_port or free_port()
        self.port = zport
        self.secure: Path | None = getattr(args, "secure", None)
        self.endpoint = f"tls/localhost:{zport}" if self.secure else f"tcp/127.0.0.1:{zport}"
        common = ["--run-id", run_id, "--duration", str(args.duration), "--no-multicast-scouting",
                  "--config", str(config)]  # fmt: skip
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

    def watcher(self, retry: bool = True) -> zenoh.Config:
        """The Zenoh config of a supervisor's own client session to the run (liveliness, status,
        link changes, hostile packets); ``retry``: reconnect to a restarted channel (unless the
        run's secure config sets its own)."""
        import zenoh

        zc = self.watcher_config()
        cfg = zenoh.Config.from_file(str(zc)) if zc else zenoh.Config()
        cfg.insert_json5("mode", '"client"')
        cfg.insert_json5("connect/endpoints", json.dumps([self.endpoint]))
        cfg.insert_json5("scouting/multicast/enabled", "false")
        if retry and not zc:
            cfg.insert_json5("connect/retry", json.dumps(DEFAULT_RETRY))
        return cfg

    def argv(self, name: str, out: Path, *extra: str) -> list[str]:
        """The command line of process ``name`` writing into ``out`` (``extra``: flags of its own)."""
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


def merge_recordings(out: Path, mode: str, arg: str | None) -> Path | None:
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
