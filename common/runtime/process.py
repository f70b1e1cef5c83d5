"""What every process shell shares: its common flags, its status, and its life cycle (build,
trap signals, run, always save and flush)."""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

import zenoh

from common.config import ConfigError
from common.runtime.live_log import LiveLog
from common.runtime.stats import write_json
from common.runtime.tracefile import PAGE_BYTES, Checkpoint, IOThread
from common.runtime.zsession import add_zenoh_args

EVENTS_IN_STATUS = 20  # the newest events in each status (and checkpoint), so a SIGKILL keeps them


def publish_status(pub: zenoh.Publisher, io: IOThread, checkpoint: Checkpoint, doc: dict[str, Any]) -> None:
    """A process's status, encoded once: on its topic, and (by the I/O thread) into
    ``checkpoint``, the file a SIGKILL leaves. Its oldest events are left out while it is
    longer than one page, the most a SIGKILL cannot tear (``Checkpoint``)."""
    text = json.dumps(doc)  # ASCII: as many bytes as characters
    while len(text) > PAGE_BYTES and doc.get("events"):
        doc["events"] = doc["events"][1:]
        text = json.dumps(doc)
    pub.put(text)
    io.submit(checkpoint.write, text)


def add_common_args(p: argparse.ArgumentParser, default_mode: str) -> None:
    """Flags every process shares: config, run id, output, Rerun, Zenoh."""
    p.add_argument("--config", type=Path, default=None, metavar="FILE", help="TOML config (see teleop config --dump)")
    p.add_argument(
        "--set",
        nargs="+",
        action="extend",
        default=[],
        metavar="KEY=VALUE",
        dest="sets",
        help="set config keys over the file's, e.g. --set channel.m2s.loss=0.1 (repeatable)",
    )
    p.add_argument("--run-id", default="run", help="run id: scopes the topics and names the Rerun recording")
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="S",
        help="stop S seconds after the run's origin (default: run until SIGINT/SIGTERM)",
    )
    p.add_argument("--out", type=Path, default=Path("out"), metavar="DIR", help="folder for stats, trace and .rrd")
    p.add_argument(
        "--t0",
        type=float,
        default=None,
        metavar="UNIX",
        help="the run's time origin (Unix s); default: take it from the channel",
    )
    p.add_argument(
        "--switch-interval-us",
        type=float,
        default=100.0,
        metavar="US",
        help="Python's GIL switch interval (default: 100; CPython's own is 5000)",
    )
    p.add_argument(
        "--rerun-url",
        default=None,
        metavar="URL",
        help="stream live to a Rerun gRPC hub, e.g. rerun+http://127.0.0.1:9876/proxy",
    )
    p.add_argument("--no-rerun", action="store_true", help="no Rerun at all (not even the .rrd tee file)")
    add_zenoh_args(p, default_mode)  # fmt: skip


class Process(Protocol):
    stop: threading.Event

    def run(self) -> int: ...

    def save(self) -> None: ...

    def close(self) -> None: ...


def save_stats(path: Path, results: Callable[[], dict[str, Any]], log: LiveLog) -> None:
    """A process's stats JSON at ``path``, with what its Rerun log lost (``rerun``: dropped
    items, relay error). ``results`` runs first (its trace syncs hand their last rows to the
    log), then the log is closed (the relay finishes the .rrd), so those counts are final."""
    doc = results()
    log.close()
    doc["rerun"] = {"dropped": log.dropped, "relay_error": log.relay_error}
    write_json(path, doc)


def serve(name: str, make: Callable[[], Process], switch_interval_us: float) -> int:
    """Run one process to its end; SIGINT/SIGTERM stop it cleanly; its files are written on every path.

    Exit codes: 0 done, 2 bad configuration or a failure to start or connect,
    3 the controller diverged (set by the process itself).
    """
    import signal

    # Zenoh callbacks share the GIL with the loop; CPython's default 5 ms switch
    # interval would let one of them stall a 1 ms tick.
    sys.setswitchinterval(switch_interval_us * 1e-6)
    try:
        proc = make()
    except (ConfigError, ValueError) as err:
        print(f"{name}: error: {err}", file=sys.stderr)
        return 2

    def on_signal(signum: int, frame: object) -> None:
        proc.stop.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    t_start = time.monotonic()
    try:
        code = proc.run()
    except (OSError, ValueError, TimeoutError, zenoh.ZError) as err:
        print(f"{name}: error: {err}", file=sys.stderr)
        code = 2
    finally:
        proc.save()
        proc.close()
    print(f"[{name}] stopped after {time.monotonic() - t_start:.1f} s, exit {code}", file=sys.stderr, flush=True)
    return code
