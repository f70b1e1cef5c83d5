"""What a soak leaves to be judged: ``SoakRecord``, made by the live supervisor at the end of a
soak or read back from its ``soak_state.json`` (``teleop soak --rejudge``).

The judge (``teleop.soak.invariants``) reads only this record and the files the processes
wrote, so a finished soak can be judged again, with other bounds, long after it ran.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from common.config import Config, from_toml
from common.runtime.configfile import load
from teleop.soak.profile import Profile, load_profile, profile_from_toml


@dataclass
class InstanceRecord:
    """One life of one process: where it wrote, when it started and ended (run time [s]), its
    RSS samples ((t [s], MB)), and how it is described in soak.json (``info``)."""

    name: str
    n: int
    out: Path
    started_t: float
    killed_t: float | None = None
    ended_t: float | None = None
    rss: list[tuple[float, float]] = field(default_factory=list)
    info: dict[str, Any] = field(default_factory=dict)


@dataclass
class SoakRecord:
    """A finished soak: its run, config, profile and arguments, its failure (if the supervisor
    saw one), the process instances, the hostile packets sent, the host probes and events."""

    run_id: str
    cfg: Config
    profile: Profile
    duration: float
    controller: str
    rt_priority: int | None
    failure: str | None
    instances: list[InstanceRecord]
    hostile_sent: list[dict[str, Any]]
    machine: list[tuple[float, float, int, int]]  # (t [s], probe [us], steal, total jiffies)
    host: dict[str, Any] | None
    events: list[dict[str, Any]]


def read_state(out: Path, profile: Path | None = None) -> tuple[SoakRecord, bool]:
    """The record of the soak in ``out`` from its ``soak_state.json``, and whether it was
    interrupted; ``profile``: a profile whose ``[bounds]`` replace the soak's own."""
    st = json.loads((out / "soak_state.json").read_text())
    a = st["args"]
    effective = out / "config.toml"  # the run's effective config; an older soak has only its --config
    cfg = from_toml(effective.read_text(encoding="utf-8"), str(effective)) if effective.exists() else load(a["config"])
    base = {"m2s": cfg.channel.m2s, "s2m": cfg.channel.s2m}
    # the phases that ran (as read at the start); another profile contributes only its [bounds]
    text = st.get("profile_text") or Path(a["profile"]).read_text(encoding="utf-8")
    prof = profile_from_toml(text, base, a["profile"])
    if profile is not None:
        prof = replace(prof, bounds=load_profile(profile, base).bounds)
    instances = [
        InstanceRecord(
            d["name"],
            d["instance"],
            out / d["rel_out"] if "rel_out" in d else Path(d["out"]),
            d["started_t"],
            d["killed_t"],
            d["ended_t"],
            [tuple(x) for x in d["rss_mb"]],
            d,
        )
        for d in st["instances"]
    ]  # fmt: skip  (re-rooted at ``out``: the folder may have moved)
    rec = SoakRecord(st["run_id"], cfg, prof, a["duration"], a["controller"], a["rt_priority"], st["failure"],
                     instances, st["hostile_sent"], [tuple(x) for x in st["machine"]], st.get("host"),
                     st["events"])  # fmt: skip
    return rec, st["interrupted"]
