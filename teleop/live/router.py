"""``teleop router``: a bare Zenoh router for the deployment where all three processes are clients.

zenoh-python's wheel has no ``zenohd``; a session in router mode does the
same job. With a separate router, a channel that dies no longer takes the
Zenoh network (and the others' liveliness) down with it.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading

import zenoh

from common.runtime.zsession import add_zenoh_args, zenoh_config


def add_parser(sub: argparse._SubParsersAction) -> None:
    r = sub.add_parser("router", help="run a bare Zenoh router that master, slave and channel connect to",
                       description="A Zenoh session in router mode; stops on SIGINT/SIGTERM.")  # fmt: skip
    add_zenoh_args(r, default_mode="router")


def main(args: argparse.Namespace) -> int:
    stop = threading.Event()
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: stop.set())
    if not args.listen:
        print("teleop router: give at least one --listen ENDPOINT, e.g. tcp/0.0.0.0:7447", file=sys.stderr)
        return 2
    try:
        cfg = zenoh_config(args)
    except ValueError as err:
        print(f"teleop router: {err}", file=sys.stderr)
        return 2
    with zenoh.open(cfg):
        print(f"teleop router: listening on {', '.join(args.listen)}", file=sys.stderr, flush=True)
        stop.wait()
    return 0
