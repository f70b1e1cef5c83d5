"""Zenoh deployment flags (in the style of zenoh-python's examples) into a ``zenoh.Config``.

Every process takes the same flags: ``--connect`` / ``--listen`` ENDPOINT
(repeatable), ``--mode peer|client|router``, ``--no-multicast-scouting`` and
``--zenoh-config FILE`` (a JSON5 Zenoh config, e.g. with credentials, ACL and
TLS; the flags are applied on top of it).
"""

from __future__ import annotations

import argparse
import json
import threading
import time
from pathlib import Path

import zenoh

# A peer that loses its last link notices within the lease; 10 s (Zenoh's
# default) is too slow for a teleoperator, so default to 1 s unless a config
# file says otherwise.
DEFAULT_LEASE_MS = 1000
# A client whose router died retries every 1, 2, 4, 4 ... s by Zenoh's default, so a
# channel back after 2.1 s is only found at 3 s, or at 7 s; retry every 250-500 ms.
DEFAULT_RETRY = {"period_init_ms": 250, "period_max_ms": 500, "period_increase_factor": 1.5}


def add_zenoh_args(p: argparse.ArgumentParser, default_mode: str) -> None:
    g = p.add_argument_group("zenoh")
    g.add_argument(
        "--mode",
        choices=("peer", "client", "router"),
        default=default_mode,
        help=f"zenoh session mode (default: {default_mode})",
    )
    g.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)",
    )
    g.add_argument(
        "--listen",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="endpoint to listen on, e.g. tcp/0.0.0.0:7447 (repeatable)",
    )
    g.add_argument(
        "--no-multicast-scouting",
        action="store_true",
        help="disable multicast scouting (explicit endpoints only; teleop run always sets it)",
    )
    g.add_argument(
        "--connect-timeout",
        type=float,
        default=30.0,
        metavar="S",
        help="keep retrying to reach a --connect endpoint for S s (default: 30)",
    )
    g.add_argument("--zenoh-config", type=Path, default=None, metavar="FILE",
                   help="zenoh JSON5 config file applied before the flags (auth, ACL, TLS, ...)")  # fmt: skip


def zenoh_config(args: argparse.Namespace) -> zenoh.Config:
    """Build the session config from the parsed flags (raises ValueError on a bad file)."""
    if args.zenoh_config is not None:
        try:
            cfg = zenoh.Config.from_file(str(args.zenoh_config))
        except Exception as err:  # zenoh raises its own error type with a useful message
            raise ValueError(f"--zenoh-config {args.zenoh_config}: {err}") from None
    else:
        cfg = zenoh.Config()
        cfg.insert_json5("transport/link/tx/lease", str(DEFAULT_LEASE_MS))
        cfg.insert_json5("connect/retry", json.dumps(DEFAULT_RETRY))
    cfg.insert_json5("mode", json.dumps(args.mode))
    if args.connect:
        cfg.insert_json5("connect/endpoints", json.dumps(args.connect))
    if args.listen:
        cfg.insert_json5("listen/endpoints", json.dumps(args.listen))
    if args.no_multicast_scouting:
        cfg.insert_json5("scouting/multicast/enabled", "false")
        cfg.insert_json5("scouting/gossip/enabled", "false")
    return cfg


def open_session(cfg: zenoh.Config, stop: threading.Event, timeout_s: float) -> zenoh.Session:
    """Open a session, retrying while the endpoint it connects to is not up yet.

    A Zenoh *client* whose router is not listening fails at once; a process
    started before its peer (or a restarted channel) should wait instead.
    """
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return zenoh.open(cfg)
        except zenoh.ZError as err:
            if stop.is_set() or time.monotonic() > deadline:
                raise zenoh.ZError(f"gave up after {timeout_s:.0f} s: {err}") from None
            time.sleep(0.25)


def publisher(session: zenoh.Session, key: str) -> zenoh.Publisher:
    """A real-time data publisher: BLOCK congestion control, so a scheduler stall
    never silently drops a burst (express + DROP lost ~19-message bursts here)."""
    return session.declare_publisher(
        key,
        congestion_control=zenoh.CongestionControl.BLOCK,
        priority=zenoh.Priority.REAL_TIME,
        express=True,
        reliability=zenoh.Reliability.RELIABLE,
    )
