"""``teleop link``: read or change a running channel's link parameters (for soak scripts).

    teleop link --run-id R --connect tcp/127.0.0.1:7447                      # print both directions
    teleop link --run-id R --connect ... --set m2s.loss=0.2 s2m.delay.mean=0.3

Keys are the config file's, below ``channel.`` (``m2s.delay.model="pareto"``);
values are TOML values. The channel validates the whole change before it
applies any of it and answers with the new parameters or the error.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import tomllib
from typing import Any

from common.runtime import topics
from common.runtime.zsession import add_zenoh_args, open_session, zenoh_config


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("link", help="get or change a running channel's link parameters",
                       description="Query teleop/<run>/channel/link on a running channel.")  # fmt: skip
    p.add_argument("--run-id", required=True, help="the run's id")
    p.add_argument("--set", nargs="+", action="extend", default=[], metavar="KEY=VALUE",
                   help="changes, e.g. m2s.loss=0.1 s2m.delay.mean=0.25 m2s.order='\"fifo\"'")  # fmt: skip
    add_zenoh_args(p, default_mode="client")


def parse_changes(items: list[str]) -> dict[str, Any]:
    """``["m2s.delay.mean=0.2", ...]`` into nested dicts; raises ValueError naming the item."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        parts = key.strip().split(".")
        if not sep or not all(parts) or parts[0] not in ("m2s", "s2m"):
            raise ValueError(f"--set {item!r}: expected DIRECTION.KEY=VALUE with DIRECTION m2s or s2m")
        try:
            value = tomllib.loads(f"v = {raw}")["v"]
        except tomllib.TOMLDecodeError:
            value = raw  # a bare word: a string
        node = out
        for p in parts[:-1]:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise ValueError(f"--set {item!r}: {p} is set twice")
        node[parts[-1]] = value
    return out


def main(args: argparse.Namespace) -> int:
    try:
        changes = parse_changes(args.set)
        topics.check_run_id(args.run_id)
        cfg = zenoh_config(args)
    except ValueError as err:
        print(f"teleop link: {err}", file=sys.stderr)
        return 2
    with open_session(cfg, threading.Event(), args.connect_timeout) as s:
        replies = list(s.get(topics.link(args.run_id), payload=json.dumps(changes) if changes else None, timeout=5.0))
    for r in replies:
        if r.ok is None:
            continue
        doc = json.loads(r.ok.payload.to_bytes())
        print(json.dumps(doc, indent=2))
        return 1 if "error" in doc else 0
    print(f"teleop link: no channel of run {args.run_id!r} answered", file=sys.stderr)
    return 2
