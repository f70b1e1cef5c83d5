"""The life cycle every process shell shares: build, trap signals, run, always save and flush."""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

import zenoh

from common.config import ConfigError
from teleop.live_log import LiveLog
from teleop.stats import write_json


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
