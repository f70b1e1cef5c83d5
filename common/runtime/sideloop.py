"""The loop master and slave share: one ``Side`` against the wall clock on Zenoh.

``SideProcess`` is the shell both side processes are made of (``master.process``,
``slave.process`` add what is their own: the operator's input device, their Rerun
entities). A thin shell around the pure step function (``common.side.handle.Side``): each tick it
waits for its absolute deadline, reads the receiver's newest remote state,
runs ``Side.step`` (one compiled call: control, the packet written in place,
the plant over the period, the divergence test) with its row written straight
into the trace's buffer, and publishes the sealed packet. Zenoh callbacks only
feed the ``Receiver``. Every tick goes to ``OUT/<role>.ticks.trace`` and to
Rerun (each batch of the trace, as one block), and every valid received
packet to ``OUT/<role>.rx.trace``, in batches of 200 (``common.runtime.tracefile``),
and the status counters to ``OUT/<role>.status.json`` once a second, so a
SIGKILL loses at most the last batch and memory does not grow with the run.
SIGINT / SIGTERM stop the loop; the process then writes ``OUT/<role>.json``
(stats, computed from the trace files), flushes Rerun, closes its session
and exits 0.
"""

from __future__ import annotations

import argparse
import math
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from common.build import make_side
from common.control.controller import CONTROLLERS
from common.model.arm import elbow_position
from common.net.codec import KIND_MASTER, KIND_SLAVE, run_tag
from common.net.receiver import Receiver
from common.runtime import origin, topics
from common.runtime.clock import RunClock, Ticker, drop_realtime, freeze_heap, set_realtime
from common.runtime.configfile import load
from common.runtime.live_log import LiveLog
from common.runtime.process import EVENTS_IN_STATUS, add_common_args, publish_status, save_stats
from common.runtime.rerun_frames import Table
from common.runtime.stats import summary
from common.runtime.tracefile import Checkpoint, IOThread, TraceWriter, read_trace, trace_path
from common.runtime.zsession import open_session, publisher, zenoh_config
from common.side.handle import prime
from common.side.step import LOG, ROW, ROW_WIDTH, Role, divergence_reason

LINGER_S = 0.25  # after the last tick, keep receiving this long [s]
ARM_EVERY = 33  # ticks between arm drawings (~30 Hz at 1 kHz)
STATUS_EVERY = 1000  # ticks between status messages (1 Hz at 1 kHz)
ARM_COLOR = {"master": (40, 90, 220), "slave": (230, 230, 230)}


def parser(role: Role) -> argparse.ArgumentParser:
    """The flags of a side process (its own module adds any of its own)."""
    p = argparse.ArgumentParser(prog=f"python -m {role}", description=f"The {role} side as a soft real-time process.")
    p.add_argument("--controller", choices=CONTROLLERS, default="anfis-dob", help="controller (default: anfis-dob)")
    p.add_argument("--rt-priority", type=int, default=None, metavar="N", help="SCHED_FIFO priority (needs root)")
    p.add_argument("--cpu", type=int, default=None, metavar="N", help="pin the process to CPU N")
    p.add_argument("--spin-us", type=float, default=150.0, metavar="US",
                   help="busy-wait this long before each deadline instead of sleeping (default: 150)")  # fmt: skip
    add_common_args(p, default_mode="client")
    return p


class SideProcess:
    """State of one running side; ``run`` is the loop. A side's own module subclasses it:
    ``rerun_layout`` (its entities), ``declare_static`` (what it logs once) and
    ``tick_hook`` (called at each tick's start with its time, when not None)."""

    def __init__(self, role: Role, args: argparse.Namespace) -> None:
        self.role = role
        self.args = args
        self.cfg = load(args.config, args.sets)
        self.run_id = topics.check_run_id(args.run_id)
        self.tag = run_tag(self.run_id)
        self.side = make_side(self.cfg, role, args.controller, self.tag)
        self.tick_hook: Callable[[float], None] | None = None
        self._scratch = make_side(self.cfg, role, args.controller, self.tag)
        prime(self._scratch)  # numba loads every entry point now, not in the loop
        self.other = "slave" if role == "master" else "master"
        self.rx = Receiver(KIND_SLAVE if role == "master" else KIND_MASTER, self.tag, self.cfg.sim.dt)
        self.rx_lock = threading.Lock()
        self.stop = threading.Event()
        self.events: list[dict[str, Any]] = []
        self.clock: RunClock | None = None
        self.ticker: Ticker | None = None
        self.sync: dict[str, float] = {}
        self.published = 0
        self.exit_code = 0
        out = args.out
        self.io = IOThread()
        self.checkpoint = Checkpoint(out / f"{role}.status.json")
        rrd = None if args.no_rerun else out / f"{role}.rrd"
        self.log = LiveLog(role, self.run_id, rrd, None if args.no_rerun else args.rerun_url)
        on_batch = self._to_rerun if self.log.enabled else None
        self.trace = TraceWriter(trace_path(out, role, "ticks"), tick_columns(), io=self.io, on_batch=on_batch)
        self.rx_trace = TraceWriter(trace_path(out, role, "rx"), ("seq", "delay_s"), io=self.io)

    # -------------------------------------------------------------- callbacks

    def _now(self) -> float:
        return self.clock.now() if self.clock is not None else math.nan

    def on_packet(self, sample: zenoh.Sample) -> None:
        data = sample.payload.to_bytes()
        with self.rx_lock:
            self.rx.offer(data, self._now())

    def on_alive(self, sample: zenoh.Sample) -> None:
        who = str(sample.key_expr).rsplit("/", 1)[-1]
        if who == self.role:
            return
        gone = sample.kind == zenoh.SampleKind.DELETE
        self.note(f"{who} {'gone' if gone else 'present'} (liveliness)", "WARN" if gone else "INFO")

    def note(self, text: str, level: str = "INFO") -> None:
        t = self._now()
        self.events.append({"t": None if math.isnan(t) else t, "level": level, "text": text})
        print(f"[{self.role}] {text}", file=sys.stderr, flush=True)
        self.log.event(0.0 if math.isnan(t) else t, text, level)

    # -------------------------------------------------------------- main loop

    def run(self) -> int:
        args = self.args
        done = set_realtime(args.rt_priority, args.cpu)
        for d in done:
            self.note(d)
        self._declare_logging()
        with open_session(zenoh_config(args), self.stop, args.connect_timeout) as session:
            token = session.liveliness().declare_token(topics.alive(self.run_id, self.role))
            alive_sub = session.liveliness().declare_subscriber(topics.alive(self.run_id), self.on_alive, history=True)
            if args.t0 is not None:
                t0, offset, rtt = args.t0, 0.0, 0.0
            else:
                try:
                    t0, offset, rtt = origin.fetch(session, self.run_id, self.stop, args.connect_timeout)
                except origin.StoppedError:
                    self.note("stopped before the run began")
                    return 0
            self.clock = RunClock(t0, offset)
            self.sync = {"t0_unix": t0, "clock_offset_s": offset, "clock_rtt_s": rtt}
            origin_q = origin.serve(session, self.run_id, lambda: t0, lambda: time.time() + offset)
            sub = session.declare_subscriber(topics.data(self.run_id, self._rx_dir(), "delayed"), self.on_packet)
            pub = publisher(session, topics.data(self.run_id, self._tx_dir(), "raw"))
            status = session.declare_publisher(topics.status(self.run_id, self.role))
            try:
                self._loop(pub, status)
                # Linger: packets the channel released up to the run's end are still in
                # transit; receive (and count) them before unsubscribing.
                time.sleep(LINGER_S)
            finally:
                drop_realtime()
                origin_q.undeclare()
                sub.undeclare()
                alive_sub.undeclare()
                token.undeclare()
        return self.exit_code

    def _rx_dir(self) -> str:
        return "s2m" if self.role == "master" else "m2s"

    def _tx_dir(self) -> str:
        return "m2s" if self.role == "master" else "s2m"

    def _loop(self, pub: zenoh.Publisher, status: zenoh.Publisher) -> None:
        side, rx, log, dt = self.side, self.rx, self.log, self.cfg.sim.dt
        ticker = Ticker(self.clock, dt, self.args.spin_us * 1e-6, self.stop)
        self.ticker = ticker
        n_end = math.inf if self.args.duration is None else round(self.args.duration / dt)
        prime(self._scratch)  # again in the loop's own thread: microseconds now
        self.note(freeze_heap())
        k = ticker.first_tick()
        if k > 0:
            self.note(f"joined late: first tick {k} (t = {k * dt:.3f} s); the arm starts from q0 there", "WARN")
        trace, rx_trace, rx_lock = self.trace, self.rx_trace, self.rx_lock
        status_due = -(-k // STATUS_EVERY) * STATUS_EVERY  # the first tick index k % 1000 == 0 from here
        vmax, emax = self.cfg.sim.max_joint_speed, self.cfg.sim.max_task_error
        arm = (self.cfg.master.arm if self.role == "master" else self.cfg.slave.arm).k
        color = ARM_COLOR[self.role]
        hook = self.tick_hook
        row = slice(1, 1 + ROW_WIDTH)  # the side's row within a trace record: after k, before the timing
        q_at, x_at = 1 + COLUMN["q"], 1 + COLUMN["x"]
        while not self.stop.is_set() and k < n_end:
            late, missed = ticker.wait(k)
            if missed:
                for _ in range(missed):
                    side.hold()  # the plant moves on under the held torque; no catch-up control
                k += missed
                late -= missed * dt  # lateness against the tick that is run now
                if k >= n_end:
                    break
            t = k * dt
            if hook is not None:
                hook(t)
            rec = trace.slot()
            event, code = side.step(t, rx.newest, rec[row], vmax, emax)
            pub.put(side.packet.seal(k))  # the sequence number is the tick index (``Side.seq``)
            self.published += 1
            if event:
                text = side.event_text(event)
                self.note(text, "WARN" if "tripped" in text else "INFO")
            if k % ARM_EVERY == 0:
                q, x = (rec[q_at], rec[q_at + 1]), [rec[x_at], rec[x_at + 1]]
                log.strip(f"/arms/{self.role}", t, [[0.0, 0.0], list(elbow_position(arm, q)), x], color)
            if rx.delay_log:
                with rx_lock:
                    arrived, rx.delay_log = rx.delay_log, []
                for seq_delay in arrived:
                    rx_trace.append(seq_delay)
            rec[0], rec[-2], rec[-1] = k, late * 1e6, ticker.done(k)
            trace.commit()
            if code:
                why = divergence_reason(self.role, code, vmax, emax)
                self.note(f"diverged: {why}; stopping the loop (the arm is no longer driven)", "ERROR")
                self.exit_code = 3
                break
            if k >= status_due:  # in the slack: after the tick's work is timed and sent
                publish_status(status, self.io, self.checkpoint, self._status(t))
                status_due = (k // STATUS_EVERY + 1) * STATUS_EVERY  # a skipped k % 1000 == 0 must not skip a second
            k += 1

    def _to_rerun(self, block: np.ndarray) -> None:
        """A batch of trace records (n, tick_columns) to Rerun, as one block of rows."""
        self.log.rows("side", block[:, 0] * self.cfg.sim.dt, block)

    def _status(self, t: float) -> dict[str, Any]:
        """Once a second: counters and the last second's lateness.

        Built in the slack after a tick's work, and cheap: built inside the tick it cost 1.1-1.3
        ms (the tick's own work is ~0.1 ms; numpy's percentile alone took ~0.2 ms a call), so
        every status tick overran. Now ~0.2 ms (``common.quantiles.percentiles``, a ring buffer,
        one ``json.dumps`` for the topic and the file)."""
        st = self.ticker.stats
        with self.rx_lock:
            rx = self.rx.stats()
        return {
            "name": self.role, "t": t, "ticks": self.trace.records, "published": self.published, "rx": rx,
            "overruns": st.overruns, "skipped": st.skipped,
            "safe_state": self.side.watchdog.tripped, "safety": self.side.safety_stats(),
            "events": self.events[-EVENTS_IN_STATUS:],
            "lateness_us_last_s": summary(st.lateness_us.values()),  # the last RECENT (1000) ticks
        }  # fmt: skip

    def _declare_logging(self) -> None:
        """This side's Rerun entities (``docs/processes.md``: the live recording), and what it
        logs once."""
        self.log.table("side", self.rerun_layout())
        self.declare_static()

    def rerun_layout(self) -> Table:
        """The entities of this side's trace records: (path, first column, width, names)."""
        r, c = self.role, RECORD_COLUMN
        late = tick_columns().index("lateness_us")
        return [
            (f"/x/{r}", c["x"], 2, [f"{r} x", f"{r} y"]),
            (f"/q/{r}", c["q"], 2, [f"{r} q1", f"{r} q2"]),
            (f"/dq/{r}", c["dq"], 2, [f"{r} dq1", f"{r} dq2"]),
            (f"/tau/{r}", c["tau"], 2, [f"{r} tau1", f"{r} tau2"]),
            (f"/dob/{r}", c["d_hat"], 4, [f"{r} d_hat1", f"{r} d_hat2", f"{r} true d1", f"{r} true d2"]),
            (f"/anfis/{r}", c["w_norm"], 1, [f"{r} |W|"]),
            (f"/delay/{r}_remote_age", c["remote_age"], 1, [f"{r}: age of newest remote packet"]),
            (f"/passivity/{r}_energy", c["energy"], 2, [f"{r} E_in", f"{r} E_out"]),
            (f"/passivity/{r}_damper", c["pc"], 1, [f"{r} passivity controller"]),
            (f"/timing/{r}_lateness", late, 1, [f"{r} tick lateness"]),
        ]

    def declare_static(self) -> None:
        """What this side logs once, before its loop (nothing here)."""

    # -------------------------------------------------------------- results

    def results(self) -> dict[str, Any]:
        """Final stats: counters from memory, distributions from the trace files (flushed first)."""
        st = self.ticker.stats if self.ticker else None
        with self.rx_lock:
            rx = self.rx.stats()
            for seq_delay in self.rx.delay_log:  # what arrived after the last tick (the linger)
                self.rx_trace.append(seq_delay)
            self.rx.delay_log = []
        self.trace.sync()
        self.rx_trace.sync()
        ticks = read_trace(self.trace.path)
        return {
            "name": self.role,
            "controller": self.args.controller,
            "run_id": self.run_id,
            **self.sync,
            "ticks": self.trace.records,
            "overruns": st.overruns if st else 0,
            "skipped": st.skipped if st else 0,
            "lateness_us": summary(ticks["lateness_us"]),
            "work_us": summary(ticks["work_us"]),
            "cpu_s": time.process_time(),
            "published": self.published,
            "packets": rx,
            "safety": self.side.safety_stats(),
            "one_way_delay_s": summary(read_trace(self.rx_trace.path)["delay_s"]),
            "events": self.events,
            "exit_code": self.exit_code,
            "io_errors": self.io.errors,
        }

    def close(self) -> None:
        self.trace.close()
        self.rx_trace.close()
        self.checkpoint.close()  # after the closes above: their sync ran any pending write
        self.log.close()

    def save(self) -> None:
        """Stats JSON (the traces are already on disk but for their last batch); every exit path."""
        save_stats(self.args.out / f"{self.role}.json", self.results, self.log)


COLUMN = ROW.offsets  # where each value starts in a ``Side.step`` row: the log, then xd (2), dxd (2)
RECORD_COLUMN = {name: 1 + i for name, i in COLUMN.items()}  # within a trace record: after k


def tick_columns() -> list[str]:
    """Columns of ``<role>.ticks.trace``: k, the row's (``q.0``, ``q.1``, ..., ``xd.0``, ...), timing [us]."""
    return ["k", *ROW.columns(), "lateness_us", "work_us"]


def load_side_trace(out: Path, role: str) -> dict[str, np.ndarray]:
    """A side's trace files as arrays: k (N,), rows (N, LOG width), refs (N, 4) [m, m/s],
    lateness_us (N,), rx_seq (M,), rx_delay (M,) [s]."""
    t = read_trace(trace_path(out, role, "ticks"))
    cols = tick_columns()
    a = np.column_stack([t[c] for c in cols]) if len(t["k"]) else np.empty((0, len(cols)))
    width = LOG.width
    rx = read_trace(trace_path(out, role, "rx"))
    return {
        "k": a[:, 0].astype(np.int64),
        "rows": a[:, 1 : 1 + width],
        "refs": a[:, 1 + width : 5 + width],
        "lateness_us": a[:, -2],
        "rx_seq": rx["seq"].astype(np.int64),
        "rx_delay": rx["delay_s"],
    }
