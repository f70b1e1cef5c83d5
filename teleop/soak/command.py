"""``teleop soak``: the three processes under a latency-injection schedule, judged against bounds.

Order of events: validate the config and the profile (``teleop.soak.profile``) before
anything starts; start the Rerun hub and the children exactly as ``teleop
run`` does; then play the schedule on the run's clock: link changes through
the channel's link queryable (re-sent to a restarted channel), SIGKILL and
restart of a process (a restarted instance writes to
``OUT/restarts/<name>-<n>/``), and bursts of hostile packets from this
process's own Zenoh session. Meanwhile it samples every child's RSS once a
second, keeps the 1 Hz status of each process, and fails fast if a process
dies that should live. At the end ``teleop.soak.report`` judges the trace
files against the profile's bounds and writes ``OUT/soak.json``; the exit code
is 0 only if every invariant held.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from common.config import Config, ConfigError
from common.net.codec import KIND_MASTER, KIND_SLAVE, run_tag
from common.runtime import topics
from common.runtime.live_log import LiveLog
from common.runtime.stats import write_json
from teleop.hostinfo import host_facts
from teleop.live import supervisor
from teleop.live.supervisor import Child, Launch
from teleop.soak.hostile import REASONS, STALE_S, craft
from teleop.soak.profile import Action, Profile, Slot, load_profile, schedule
from teleop.soak.record import InstanceRecord, SoakRecord
from teleop.warm import warm

POLL_S = 0.02  # supervisor loop period [s]


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "soak",
        help="run the three processes under a latency-injection and fault schedule; check invariants",
        description="Play a soak profile (timed link phases, kills and restarts, hostile packets) against "
        "channel, slave and master; write OUT/soak.json with a per-phase table and the verdict; "
        "exit 1 if any invariant was violated.",
    )
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="S",
        help="soak length [s]; the profile's phases repeat (default: one cycle of the profile)",
    )
    p.add_argument(
        "--profile",
        type=Path,
        default=None,
        metavar="FILE",
        help="soak profile TOML (default: the shipped teleop/soak/default.toml)",
    )
    supervisor.add_launch_args(p)
    p.add_argument("--out", type=Path, default=Path("out/soak"), metavar="DIR", help="output folder")
    p.add_argument(
        "--rejudge",
        type=Path,
        default=None,
        metavar="DIR",
        help="judge a finished soak in DIR again, with the [bounds] of --profile if given; runs nothing",
    )


def probe_us() -> float:
    """Time a fixed pure-Python workload (~1 ms on a current CPU) [us]: how fast the machine is now."""
    t = time.perf_counter()
    x = 0.0
    for i in range(20_000):
        x += i * 0.5
    return (time.perf_counter() - t) * 1e6


def cpu_steal() -> tuple[int, int]:
    """(steal, total) jiffies of all CPUs since boot, from /proc/stat."""
    with open("/proc/stat", encoding="ascii") as f:
        v = [int(x) for x in f.readline().split()[1:]]
    return (v[7] if len(v) > 7 else 0), sum(v[:8])


def rss_mb(pid: int, children: dict[int, list[int]]) -> float | None:
    """Resident set size of a process and of its children (a live process's Rerun relay) [MB];
    None once the process is gone. ``children``: ``process_children()``."""
    own = _vm_rss_mb(pid)
    if own is None:
        return None
    return own + sum(_vm_rss_mb(k) or 0.0 for k in children.get(pid, ()))


def process_children() -> dict[int, list[int]]:
    """Parent pid -> its children's pids, from every /proc/PID/stat (once per sample: this
    kernel has no /proc/PID/task/PID/children)."""
    out: dict[int, list[int]] = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat", encoding="ascii", errors="replace") as f:
                    ppid = int(f.read().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            out.setdefault(ppid, []).append(int(d))
    return out


def _vm_rss_mb(pid: int) -> float | None:
    try:
        with open(f"/proc/{pid}/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


@dataclass
class Instance:
    """One life of one process: where it writes, when it started and ended (run time [s])."""

    name: str
    n: int
    out: Path
    child: Child
    started_t: float
    killed_t: float | None = None
    ended_t: float | None = None
    rss: list[tuple[float, float]] = field(default_factory=list)

    def describe(self) -> dict[str, Any]:
        c = self.child.proc
        return {"name": self.name, "instance": self.n, "out": str(self.out), "pid": c.pid,
                "started_t": self.started_t, "killed_t": self.killed_t, "ended_t": self.ended_t,
                "exit": self.child.describe_exit() if c.returncode is not None else "running",
                "rss_mb": self.rss}  # fmt: skip

    def record(self) -> InstanceRecord:
        return InstanceRecord(self.name, self.n, self.out, self.started_t, self.killed_t, self.ended_t,
                              list(self.rss), self.describe())  # fmt: skip


class Hostile(threading.Thread):
    """Throws crafted bad packets (every reason in turn) at one side's input topic."""

    def __init__(self, session: Any, soak: Soak, target: str, rate_hz: float, rng: np.random.Generator) -> None:
        super().__init__(daemon=True, name=f"hostile-{target}")
        rx_dir = "m2s" if target == "slave" else "s2m"
        self.pub = session.declare_publisher(topics.data(soak.run_id, rx_dir, "delayed"))
        self.kind = KIND_MASTER if target == "slave" else KIND_SLAVE
        self.soak, self.target, self.period, self.rng = soak, target, 1.0 / rate_hz, rng
        self.sent: dict[str, int] = dict.fromkeys(REASONS, 0)
        self.held = 0  # packets not sent because the target was not up (none of them could be received)
        self.halt = threading.Event()
        self.t_start = 0.0

    def run(self) -> None:
        tag, dt, i = run_tag(self.soak.run_id), self.soak.cfg.sim.dt, 0
        start = time.monotonic()
        while not self.halt.is_set():
            # Every packet due by now, in one burst: a thread that waits between packets it is
            # late for hands the GIL over each time, and a starved supervisor then sent half its rate.
            due = int((time.monotonic() - start) / self.period) + 1
            if not self.soak.is_up(self.target):  # a restart still starting: nobody would receive them
                self.held += due - i
                i = due
            while i < due and not self.halt.is_set():
                reason = REASONS[i % len(REASONS)]
                t = self.soak.now()
                if not (reason == "stale" and t <= STALE_S + 1.0):  # no packet that old exists yet
                    self.pub.put(craft(reason, self.rng, self.kind, tag, t, dt))
                    self.sent[reason] += 1
                i += 1
            self.halt.wait(max(0.0, start + i * self.period - time.monotonic()))
        self.pub.undeclare()


class Soak:
    """The supervisor: children, the schedule, the samples."""

    def __init__(self, cfg: Config, profile: Profile, args: argparse.Namespace, run_id: str, launch: Launch,
                 profile_text: str = "") -> None:  # fmt: skip
        self.cfg, self.profile, self.args, self.run_id, self.launch = cfg, profile, args, run_id, launch
        self.out: Path = args.out
        self.t0 = 0.0
        self.instances: list[Instance] = []
        self.current: dict[str, Instance] = {}
        self.events: list[dict[str, Any]] = []
        self.status: dict[str, dict[str, Any]] = {}
        self.status_lock = threading.Lock()
        self.hostile: dict[int, list[Hostile]] = {}  # slot -> injectors
        self.hostile_sent: list[dict[str, Any]] = []
        self.link: dict[str, Any] | None = None
        self.slots: list[Slot] = []
        self.profile_text = profile_text  # the profile as read at the start (soak_state.json keeps it for --rejudge)
        self.slot = -1
        self.link_resend = False
        self.failure: str | None = None
        self.rng = np.random.default_rng([args.seed, 0x50A4])
        self.machine: list[tuple[float, float, int, int]] = []  # (t, probe [us], steal, total jiffies)
        self.host = host_facts()  # CPU, kernel, preemption model: what the timing figures depend on
        off = launch.common.count("--no-rerun") > 0
        url = (
            None
            if off
            else next((launch.common[i + 1] for i, a in enumerate(launch.common) if a == "--rerun-url"), None)
        )
        self.log = LiveLog("soak", run_id, None if off else self.out / "soak.rrd", url, mode="thread")

    def now(self) -> float:
        return time.time() - self.t0

    def note(self, text: str, level: str = "INFO") -> None:
        t = self.now() if self.t0 else None
        self.events.append({"t": t, "level": level, "text": text})
        stamp = f"t = {t:7.2f} s: " if t is not None else ""
        self.log.event(max(0.0, t or 0.0), f"soak: {text}", level)
        print(f"teleop soak: {stamp}{text}", file=sys.stderr if level != "INFO" else sys.stdout, flush=True)

    def start(self, name: str, t: float) -> Instance:
        n = sum(1 for i in self.instances if i.name == name)
        out = self.out if n == 0 else self.out / "restarts" / f"{name}-{n}"
        out.mkdir(parents=True, exist_ok=True)
        extra = ("--adopt-timeout", "3") if name == "channel" and n else ()
        inst = Instance(name, n, out, Child(name, self.launch.argv(name, out, *extra), out), t)
        self.instances.append(inst)
        self.current[name] = inst
        return inst

    def on_status(self, sample: Any) -> None:
        try:
            doc = json.loads(sample.payload.to_bytes())
        except ValueError:
            return
        with self.status_lock:
            self.status[str(sample.key_expr).rsplit("/", 1)[-1]] = doc | {"_seen": time.time()}

    # ------------------------------------------------------------ actions

    def do(self, a: Action, session: Any) -> None:
        if a.kind == "link":
            if a.slot != self.slot:
                self.slot = a.slot
                s = self.slots[a.slot]
                self.note(f"phase {s.index}: {s.phase.name} ({s.t1 - s.t0:g} s)")
            self.link = a.link
            self.send_link(session, quiet=True)
        elif a.kind == "kill":
            inst = self.current[a.target]
            os.kill(inst.child.proc.pid, signal.SIGKILL)
            inst.killed_t = self.now()
            self.note(f"SIGKILL {a.target} (pid {inst.child.proc.pid})", "WARN")
        elif a.kind == "restart":
            inst = self.current[a.target]
            inst.child.proc.wait(timeout=10)
            new = self.start(a.target, self.now())
            self.note(f"restarted {a.target} (pid {new.child.proc.pid}, files in {new.out})")
            if a.target == "channel":
                self.link_resend = True
        elif a.kind == "hostile_start":
            h = Hostile(session, self, a.target, a.rate_hz, self.rng)
            h.t_start = self.now()
            self.hostile.setdefault(a.slot, []).append(h)
            h.start()
            self.note(f"hostile packets at the {a.target}, {a.rate_hz:g} Hz")
        elif a.kind == "hostile_stop":
            for h in self.hostile.get(a.slot, []):
                if h.target == a.target and not h.halt.is_set():
                    self.stop_hostile(h, a.slot)
                    held = f", {h.held} held back while the {h.target} was not up" if h.held else ""
                    self.note(f"hostile packets at the {a.target} stopped: {sum(h.sent.values())} sent{held}")

    def stop_hostile(self, h: Hostile, slot: int) -> None:
        """Stop one injector and record what it sent (slot -1: stopped by the run's end)."""
        h.halt.set()
        h.join(timeout=5)
        self.hostile_sent.append({"slot": slot, "target": h.target, "sent": dict(h.sent), "held": h.held,
                                  "t": [h.t_start, self.now()]})  # fmt: skip

    def send_link(self, session: Any, quiet: bool = False) -> bool:
        """Give the channel the current phase's link; False if no channel answered."""
        if self.link is None:
            return True
        replies = list(session.get(topics.link(self.run_id), payload=json.dumps(self.link), timeout=2.0))
        for r in replies:
            if r.ok is not None:
                doc = json.loads(r.ok.payload.to_bytes())
                if "error" in doc:
                    self.failure = f"the channel refused a link change: {doc['error']}"
                return True
        if not quiet:
            self.note("link change not delivered: no channel answered", "WARN")
        self.link_resend = True
        return False

    # ------------------------------------------------------------ loop

    def supervise(self, session: Any, actions: list[Action], duration: float, stop: threading.Event) -> None:
        pending = list(actions)
        next_rss = 0.0
        while not stop.is_set() and self.failure is None:
            t = self.now()
            while pending and pending[0].t <= t:
                self.do(pending.pop(0), session)
            if self.link_resend and self.is_up("channel"):
                self.link_resend = not self.send_link(session)
                if not self.link_resend:
                    self.note("link of the current phase re-sent to the restarted channel")
            if t >= next_rss:
                next_rss = t + 1.0
                self.machine.append((round(t, 3), round(probe_us(), 1), *cpu_steal()))
                kids = process_children()
                for inst in self.current.values():
                    mb = rss_mb(inst.child.proc.pid, kids) if inst.child.proc.poll() is None else None
                    if mb is not None:
                        inst.rss.append((round(t, 3), round(mb, 2)))
            for name, inst in self.current.items():
                rc = inst.child.proc.poll()
                if rc is None or inst.killed_t is not None:
                    continue
                if inst.ended_t is None:
                    inst.ended_t = t
                due = duration + (1.0 if name == "channel" else 0.0) - 0.25
                if rc != 0 or t < due:
                    self.failure = (
                        f"{name} died at t = {t:.2f} s ({inst.child.describe_exit()}); see {inst.child.log_path}"
                    )
            if all(i.child.proc.poll() is not None for i in self.current.values()):
                return
            if t > duration + supervisor.SHUTDOWN_GRACE_S:
                hung = [n for n, i in self.current.items() if i.child.proc.poll() is None]
                self.failure = f"{', '.join(hung)} did not stop within {supervisor.SHUTDOWN_GRACE_S:.0f} s of the end"
            time.sleep(POLL_S)

    def state(self, interrupted: bool) -> dict[str, Any]:
        a = self.args
        return {"run_id": self.run_id, "failure": self.failure, "interrupted": interrupted,
                "args": {"controller": a.controller, "duration": a.duration, "rt_priority": a.rt_priority,
                         "seed": a.seed, "config": None if a.config is None else str(a.config.resolve()),
                         "profile": str(Path(self.profile.source).resolve())},
                "profile_text": self.profile_text,
                "instances": [i.describe() | {"rel_out": os.path.relpath(i.out, self.out)} for i in self.instances],
                "hostile_sent": self.hostile_sent,
                "machine": self.machine, "host": self.host, "events": self.events}  # fmt: skip

    def record(self) -> SoakRecord:
        """What the judge reads of this soak (``teleop.soak.record``)."""
        a = self.args
        return SoakRecord(self.run_id, self.cfg, self.profile, a.duration, a.controller, a.rt_priority, self.failure,
                          [i.record() for i in self.instances], self.hostile_sent, self.machine, self.host,
                          self.events)  # fmt: skip

    def is_up(self, name: str) -> bool:
        """Whether the current instance of ``name`` runs and has published a status since it started."""
        inst = self.current[name]
        with self.status_lock:
            st = self.status.get(name)
        return st is not None and st["_seen"] - self.t0 > inst.started_t and inst.child.proc.poll() is None


def main(cfg: Config, args: argparse.Namespace) -> int:
    from teleop.soak import report as soakreport
    from teleop.soak.invariants import judge

    # Each hostile put releases the GIL; with CPython's 5 ms switch interval, taking it back
    # from the supervisor's busy threads capped an injector at ~100 packets/s on a starved host.
    sys.setswitchinterval(2e-4)
    if args.rejudge is not None:
        try:
            return soakreport.rejudge(args.rejudge, args.profile)
        except (ConfigError, ValueError, OSError, KeyError) as err:
            print(f"teleop soak --rejudge: {err}", file=sys.stderr)
            return 2

    try:
        profile = load_profile(args.profile, {"m2s": cfg.channel.m2s, "s2m": cfg.channel.s2m})
        profile_text = Path(profile.source).read_text(encoding="utf-8")
        mode, arg = supervisor.parse_rerun(args.rerun)
        run_id = topics.check_run_id(args.run_id or f"soak-{time.strftime('%Y%m%d-%H%M%S')}-{uuid.uuid4().hex[:4]}")
    except (ConfigError, ValueError) as err:
        print(f"teleop soak: {err}", file=sys.stderr)
        return 2
    args.duration = profile.cycle_s if args.duration is None else args.duration
    if args.duration <= 0:
        print("teleop soak: --duration must be > 0", file=sys.stderr)
        return 2
    supervisor.resolve_rt(args)
    slots, actions = schedule(profile, args.duration)
    out: Path = args.out
    if out.exists() and any(out.iterdir()):
        import shutil

        for p in out.iterdir():  # leftovers of an earlier soak must never be judged as this one's
            shutil.rmtree(p) if p.is_dir() else p.unlink()
    out.mkdir(parents=True, exist_ok=True)
    config = supervisor.write_config(out, cfg)
    warm(cfg, "live", "teleop soak", args.quiet)  # into numba's cache before any child (or a restarted one) needs it
    hub = None
    try:
        grpc_url = arg if mode == "connect" else None
        if mode in ("serve", "spawn"):
            try:
                hub, grpc_url = supervisor.start_hub(mode, args, out, "teleop soak")
            except (ValueError, RuntimeError) as err:
                print(f"teleop soak: {err}", file=sys.stderr)
                return 2 if isinstance(err, ValueError) else 1
        launch = Launch(args, run_id, mode, grpc_url, config)
        soak = Soak(cfg, profile, args, run_id, launch, profile_text)
        try:
            interrupted = _run(soak, slots, actions)
        finally:
            soak.log.close()
        write_json(out / "soak_state.json", soak.state(interrupted))  # enough to judge again (--rejudge)
        merged = supervisor.merge_recordings(out, mode, arg) if mode != "off" else None
        doc = judge(soak.record(), slots, interrupted)
        write_json(out / "soak.json", doc)
        soakreport.print_table(doc)
        print(f"wrote {out / 'soak.json'}" + (f" and {merged}" if merged else ""))
        if interrupted:
            return 130
        return 0 if doc["verdict"] == "pass" else 1
    finally:
        if hub is not None:
            supervisor.kill_group(hub)


def _run(soak: Soak, slots: list[Slot], actions: list[Action]) -> bool:
    """Start everything, supervise to the end, stop everything; True if interrupted."""
    import zenoh

    args, launch = soak.args, soak.launch
    stop = threading.Event()
    old = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        ch = soak.start("channel", 0.0)
        if not supervisor.wait_port(launch.port, 30.0, ch.child.proc):
            soak.failure = f"channel did not listen on {launch.endpoint} ({ch.child.describe_exit()})"
            return stop.is_set()
        soak.start("slave", 0.0)
        soak.start("master", 0.0)
        children = [i.child for i in soak.instances]
        pids = {i.name: i.child.proc.pid for i in soak.instances} | {"supervisor": os.getpid()}
        write_json(soak.out / "session.json", {"run_id": soak.run_id, "zenoh_endpoint": launch.endpoint, "pids": pids})
        t0, soak.failure = supervisor.wait_connected(launch, args.connect_timeout, children, stop)
        if t0 is None:
            return stop.is_set()
        soak.t0 = t0
        for i in soak.instances:
            i.started_t = soak.now()
        with zenoh.open(launch.watcher()) as session:
            sub = session.declare_subscriber(f"teleop/{soak.run_id}/status/*", soak.on_status)
            soak.note(f"{soak.run_id}: connected at {launch.endpoint}; {len(slots)} phases over "
                      f"{args.duration:g} s (profile {soak.profile.name!r}); Ctrl-C stops")  # fmt: skip
            soak.slots = slots
            soak.supervise(session, actions, args.duration, stop)
            for hs in soak.hostile.values():
                for h in hs:
                    if not h.halt.is_set():
                        soak.stop_hostile(h, -1)
            sub.undeclare()
    finally:
        supervisor.stop_all([i.child for i in soak.current.values()])
        t_end = soak.now() if soak.t0 else 0.0
        for i in soak.current.values():
            i.ended_t = i.ended_t if i.ended_t is not None else t_end
        for s, h in old.items():
            signal.signal(s, h)
    if soak.failure:
        soak.note(f"FAILED: {soak.failure}", "ERROR")
    return stop.is_set()
