"""Soak profiles: timed phases of link conditions plus scheduled faults, and the bounds to hold.

Pure: parsing, validation and the schedule. ``teleop soak`` (the shell)
executes the schedule against three live processes and judges the result.

A profile is one TOML file::

    name = "default"
    [bounds]                      # every key optional (defaults: Bounds)
    lateness_p99_us = 1000.0
    [[phase]]
    name = "paper delays"
    duration_s = 8.0
    both = { delay = { model = "normal", mean = 0.1, std = 0.01 } }   # or m2s = ..., s2m = ...
    ramp = [ { key = "delay.mean", start = 0.1, end = 0.5 } ]          # linear over the phase
    fault = [ { kind = "kill", target = "channel", at_s = 2.0, restart_after_s = 1.0 } ]

Each phase's link is the config's link with the phase's changes applied
(phases do not inherit from each other), validated like a config file
before any process starts. The phases repeat until ``--duration``.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from common.config import ConfigError, build, to_dict, update_link
from common.net.link import LinkParams
from common.runtime.configfile import checked_trace

FaultKind = Literal["kill", "hostile"]
TARGETS: dict[str, tuple[str, ...]] = {"kill": ("channel", "slave", "master"), "hostile": ("slave", "master")}
RAMP_STEP_S = 0.25  # a ramp is applied as a staircase of link changes this far apart [s]
DEFAULT_PROFILE = Path(__file__).with_name("default.toml")


@dataclass(frozen=True)
class Bounds:
    """What a soak must hold; per phase unless said otherwise.

    lateness_p99_us / overrun_fraction: each live side's loop, every phase
    (a killed side is exempt in its own fault phase); release_error_p99_us:
    the channel's, outside its own kill phases, over the packets at the head
    of a burst (one queued behind another due at the same instant, as FIFO
    order, a rate limit or a duplicate make them, is released after it: that
    serialization is reported, not judged). The defaults are the real-time
    targets of ``teleop run`` (docs/performance.md); slave_impedance_rmse_m: outside
    fault phases and ``recovery_s`` after them; rss_growth_mb: per process
    instance, from ``warmup_s`` after its start to its end (instances that live
    less than ``warmup_s + 10`` s are not judged); restart_s: a restarted
    process must be working (ticking, forwarding) within this long of its
    restart; watchdog_recovery_s: the other sides' watchdogs must have
    recovered within this long of that; detect_s: every other process must log
    a killed one as gone (liveliness) within this long of the kill (the Zenoh
    lease is 1 s; a SIGKILL closes the socket, so it is usually milliseconds).
    """

    lateness_p99_us: float = 200.0
    overrun_fraction: float = 0.001
    release_error_p99_us: float = 500.0
    slave_impedance_rmse_m: float = 0.005
    rss_growth_mb: float = 50.0
    warmup_s: float = 20.0
    recovery_s: float = 2.0
    watchdog_recovery_s: float = 3.0
    restart_s: float = 10.0
    detect_s: float = 1.5

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if not v > 0.0:
                raise ValueError(f"{f.name}: must be > 0, got {v!r}")


@dataclass(frozen=True)
class Ramp:
    """A link parameter (dotted key below a direction) moved linearly over the phase."""

    key: str
    start: float
    end: float
    directions: tuple[str, ...] = ("m2s", "s2m")


@dataclass(frozen=True)
class Fault:
    """kill: SIGKILL ``target`` at ``at_s`` into the phase, restart it ``restart_after_s`` later.
    hostile: throw crafted bad packets at ``target`` from ``at_s`` for ``for_s`` at ``rate_hz``."""

    kind: FaultKind
    target: str
    at_s: float
    restart_after_s: float = 1.0
    for_s: float = 1.0
    rate_hz: float = 200.0

    @property
    def end_s(self) -> float:
        return self.at_s + (self.restart_after_s if self.kind == "kill" else self.for_s)


@dataclass(frozen=True)
class Phase:
    name: str
    duration_s: float
    link: dict[str, LinkParams]  # the phase's full link per direction ("m2s", "s2m")
    ramps: tuple[Ramp, ...] = ()
    faults: tuple[Fault, ...] = ()

    @property
    def is_fault(self) -> bool:
        return bool(self.faults)


@dataclass(frozen=True)
class Profile:
    name: str
    phases: tuple[Phase, ...]
    bounds: Bounds = field(default_factory=Bounds)
    source: str = "<profile>"

    @property
    def cycle_s(self) -> float:
        return sum(p.duration_s for p in self.phases)


# ---------------------------------------------------------------- parsing


def _number(v: Any, key: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise ConfigError(f"{key}: expected a finite number, got {v!r}")
    return float(v)


def _table(v: Any, key: str) -> dict[str, Any]:
    if not isinstance(v, dict):
        raise ConfigError(f"{key}: expected a table, got {type(v).__name__}")
    return v


def _check_keys(d: dict[str, Any], known: tuple[str, ...], key: str) -> None:
    for k in d:
        if k not in known:
            raise ConfigError(f"{key}.{k}: unknown key (known here: {', '.join(known)})")


def _parse_ramp(d: Any, key: str, link: dict[str, LinkParams]) -> Ramp:
    d = _table(d, key)
    _check_keys(d, ("key", "start", "end", "directions"), key)
    if not isinstance(d.get("key"), str) or not d["key"]:
        raise ConfigError(f"{key}.key: expected a dotted link key such as 'delay.mean'")
    dirs = tuple(d.get("directions", ("m2s", "s2m")))
    if not dirs or not set(dirs) <= {"m2s", "s2m"}:
        raise ConfigError(f"{key}.directions: expected a list of 'm2s' and/or 's2m', got {d.get('directions')!r}")
    ramp = Ramp(d["key"], _number(d.get("start"), f"{key}.start"), _number(d.get("end"), f"{key}.end"), dirs)
    for v in (ramp.start, ramp.end):  # both ends must make a valid link
        for dr in dirs:
            update_link(link[dr], _nested(ramp.key, v), f"{key}({dr}: {ramp.key} = {v})")
    return ramp


def _parse_fault(d: Any, key: str, duration: float) -> Fault:
    d = _table(d, key)
    names = tuple(f.name for f in dataclasses.fields(Fault))
    _check_keys(d, names, key)
    kind = d.get("kind")
    if kind not in TARGETS:
        raise ConfigError(f"{key}.kind: must be one of {', '.join(map(repr, TARGETS))}, got {kind!r}")
    target = d.get("target")
    if target not in TARGETS[kind]:
        raise ConfigError(f"{key}.target: a {kind} fault takes one of {', '.join(TARGETS[kind])}, got {target!r}")
    nums = {n: _number(d[n], f"{key}.{n}") for n in names[2:] if n in d}
    if "at_s" not in nums:
        raise ConfigError(f"{key}.at_s: required (seconds into the phase)")
    f = Fault(kind, target, **nums)
    if f.at_s < 0 or f.restart_after_s <= 0 or f.for_s <= 0 or f.rate_hz <= 0 or f.rate_hz > 5000:
        raise ConfigError(f"{key}: need at_s >= 0, restart_after_s > 0, for_s > 0, 0 < rate_hz <= 5000")
    if f.end_s > duration:
        raise ConfigError(f"{key}: ends at {f.end_s:g} s, after the phase's {duration:g} s")
    return f


def _nested(dotted: str, value: Any) -> dict[str, Any]:
    out: Any = value
    for part in reversed(dotted.split(".")):
        out = {part: out}
    return out


def _merge(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    out = dict(a)
    for k, v in b.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _parse_phase(d: Any, key: str, base: dict[str, LinkParams]) -> Phase:
    d = _table(d, key)
    _check_keys(d, ("name", "duration_s", "both", "m2s", "s2m", "ramp", "fault"), key)
    name = d.get("name", key)
    if not isinstance(name, str):
        raise ConfigError(f"{key}.name: expected a string")
    duration = _number(d.get("duration_s"), f"{key}.duration_s")
    if duration <= 0:
        raise ConfigError(f"{key}.duration_s: must be > 0, got {duration!r}")
    both = _table(d.get("both", {}), f"{key}.both")
    link = {}
    for dr in ("m2s", "s2m"):
        changes = _merge(both, _table(d.get(dr, {}), f"{key}.{dr}"))
        link[dr] = update_link(base[dr], changes, f"{key}.{dr}")
        if link[dr].delay.model == "trace":  # its file is read now, not when the phase begins
            checked_trace(link[dr], f"{key}.{dr}")
    ramps = d.get("ramp", [])
    faults = d.get("fault", [])
    if not isinstance(ramps, list) or not isinstance(faults, list):
        raise ConfigError(f"{key}: ramp and fault must be arrays of tables")
    phase = Phase(
        name,
        duration,
        link,
        tuple(_parse_ramp(r, f"{key}.ramp[{i}]", link) for i, r in enumerate(ramps)),
        tuple(_parse_fault(f, f"{key}.fault[{i}]", duration) for i, f in enumerate(faults)),
    )
    _check_overlaps(phase, key)
    for i in range(_ramp_steps(phase)):  # the ramps together, at every step, make valid links
        _ramped(phase, _ramp_frac(phase, i))
    return phase


def _check_overlaps(phase: Phase, key: str) -> None:
    """A process can only be killed when it runs: no two kills of one target overlap, nor a
    hostile burst at a target while it is down; faults of different targets may overlap."""
    fs = phase.faults
    for i, a in enumerate(fs):
        for j, b in enumerate(fs[:i]):
            if a.target != b.target or (a.kind == "hostile" and b.kind == "hostile"):
                continue
            if a.at_s <= b.end_s and b.at_s <= a.end_s:
                spans = f"{b.kind} {b.at_s:g}-{b.end_s:g} s, {a.kind} {a.at_s:g}-{a.end_s:g} s"
                raise ConfigError(f"{key}.fault[{i}]: overlaps fault[{j}] on the {a.target} ({spans})")


def profile_from_toml(text: str, base: dict[str, LinkParams], source: str = "<profile>") -> Profile:
    """Parse and validate a profile against the config's links ``base`` ({"m2s": ..., "s2m": ...}).

    Raises ConfigError naming the key (``phase[2].fault[0].target: ...``).
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{source}: not valid TOML: {err}") from None
    _check_keys(data, ("name", "description", "bounds", "phase"), source)
    bounds = build(Bounds, _table(data.get("bounds", {}), "bounds"), "bounds", None)
    phases = data.get("phase")
    if not isinstance(phases, list) or not phases:
        raise ConfigError(f"{source}: needs at least one [[phase]]")
    return Profile(
        name=str(data.get("name", Path(source).stem)),
        phases=tuple(_parse_phase(p, f"phase[{i}]", base) for i, p in enumerate(phases)),
        bounds=bounds,
        source=source,
    )


def load_profile(path: Path | None, base: dict[str, LinkParams]) -> Profile:
    """A profile file, or the shipped default for None."""
    p = DEFAULT_PROFILE if path is None else path
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as err:
        raise ConfigError(f"{p}: cannot read the profile: {err.strerror}") from None
    return profile_from_toml(text, base, str(p))


# ---------------------------------------------------------------- schedule


@dataclass(frozen=True)
class Slot:
    """One phase as it runs: index in the run, run-time window [t0, t1) [s]."""

    index: int
    phase: Phase
    t0: float
    t1: float


@dataclass(frozen=True)
class Action:
    """Something the shell does at run time ``t`` [s]."""

    t: float
    kind: Literal["link", "kill", "restart", "hostile_start", "hostile_stop"]
    slot: int
    target: str = ""
    link: dict[str, dict[str, Any]] | None = None  # full TOML-shaped link per direction
    rate_hz: float = 0.0


def slots(profile: Profile, duration: float) -> list[Slot]:
    """The phases, cycled, that fill [0, duration); the last one may be cut short."""
    out: list[Slot] = []
    t = 0.0
    while t < duration - 1e-9:
        for p in profile.phases:
            if t >= duration - 1e-9:
                break
            out.append(Slot(len(out), p, t, min(t + p.duration_s, duration)))
            t += p.duration_s
    return out


def _ramp_steps(phase: Phase) -> int:
    """Link changes a ramped phase makes: one every RAMP_STEP_S, the first at its start."""
    return max(2, int(phase.duration_s / RAMP_STEP_S)) if phase.ramps else 1


def _ramp_frac(phase: Phase, i: int) -> float:
    """Where step i of ``_ramp_steps`` is along the ramps: 0 at the first, 1 at the last."""
    n = _ramp_steps(phase)
    return i / (n - 1) if n > 1 else 0.0


def _ramped(phase: Phase, frac: float) -> dict[str, dict[str, Any]]:
    link = dict(phase.link)
    for r in phase.ramps:
        v = r.start + (r.end - r.start) * frac
        for dr in r.directions:
            link[dr] = update_link(link[dr], _nested(r.key, v), f"ramp {r.key} = {v:g}")
    return {dr: to_dict(link[dr]) for dr in ("m2s", "s2m")}


def schedule(profile: Profile, duration: float) -> tuple[list[Slot], list[Action]]:
    """Every slot and every action, in time order. Faults cut off by the end are left out."""
    ss = slots(profile, duration)
    actions: list[Action] = []
    for s in ss:
        p = s.phase
        n = _ramp_steps(p)
        for i in range(n):  # step i at t0 + i * D / n; the last one reaches the ramps' end values
            t = s.t0 + i * p.duration_s / n
            if t < s.t1 - 1e-9:
                actions.append(Action(t, "link", s.index, link=_ramped(p, _ramp_frac(p, i))))
        for f in p.faults:
            if s.t0 + f.end_s > s.t1:
                continue
            if f.kind == "kill":
                actions.append(Action(s.t0 + f.at_s, "kill", s.index, f.target))
                actions.append(Action(s.t0 + f.end_s, "restart", s.index, f.target))
            else:
                actions.append(Action(s.t0 + f.at_s, "hostile_start", s.index, f.target, rate_hz=f.rate_hz))
                actions.append(Action(s.t0 + f.end_s, "hostile_stop", s.index, f.target))
    actions.sort(key=lambda a: a.t)
    return ss, actions


def link_summary(link: dict[str, dict[str, Any]]) -> str:
    """A short human description of one direction's link (m2s) for tables."""
    d = link["m2s"]
    dl = d["delay"]
    parts = [f"{dl['model']} {dl['mean'] * 1e3:.0f}±{dl['std'] * 1e3:.0f} ms"]
    if d["loss_model"] == "gilbert_elliott":
        parts.append(f"GE p={d['ge_p']:g} r={d['ge_r']:g}")
    elif d["loss"]:
        parts.append(f"loss {d['loss']:.0%}")
    for k in ("duplicate", "corrupt"):
        if d[k]:
            parts.append(f"{k} {d[k]:.0%}")
    if d["order"] == "fifo":
        parts.append("fifo")
    if d["rate"]:
        parts.append(f"rate {d['rate']:g} B/s")
    return ", ".join(parts)
