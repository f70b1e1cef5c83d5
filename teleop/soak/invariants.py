"""Judge a finished soak from the files its processes left: the invariants, the per-phase
table and the verdict.

``judge`` first measures (``Evidence``): everything is computed from the trace files of
every process instance (a killed one included: it lost at most its last batch), joined on
the run's clock, so the figures do not depend on what the supervisor happened to see
live. Then each invariant of INVARIANTS, a named check against the profile's bounds
(``teleop.soak.profile.Bounds``), returns its violations. ``soak.json`` lists them
(``violations``, one line each: the global ones, then the phases' in phase order, then
the ledger's, the hostile packets', the memory's), each phase's own, and per invariant
what it holds and how often it was broken (``invariants``).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from channel.fates import CAUSES
from common.config import to_dict
from common.runtime.sideloop import load_side_trace
from common.runtime.stats import summary
from common.runtime.tracefile import read_trace, trace_path
from common.sim.metrics import impedance_error, rms_norm, tick_periods
from common.sim.result import split_columns
from teleop.soak.hostile import REASONS
from teleop.soak.ledger import classify
from teleop.soak.profile import Bounds, Slot, link_summary
from teleop.soak.record import InstanceRecord as Instance
from teleop.soak.record import SoakRecord as Soak

# Reasons that genuine traffic (even corrupted by the channel) can also produce: a lower bound only.
NATURAL = ("bad_magic", "bad_version", "bad_checksum", "stale", "duplicate")
BURST_GAP_S = 200e-6  # a packet due within this of the one before it is released behind it [s]
RECORD_BATCH = 200  # records per trace batch (common.runtime.tracefile's default)


def _stats(inst: Instance) -> dict[str, Any]:
    """Final stats, or the last 1 Hz checkpoint of a killed instance."""
    for f in (f"{inst.name}.json", f"{inst.name}.status.json"):
        p = inst.out / f
        if p.exists():
            try:
                return json.loads(p.read_text()) | {"_final": f == f"{inst.name}.json"}
            except ValueError:
                pass
    return {"_final": False}


class Sides:
    """Both sides' ticks over all their instances: k, timing, and the log rows."""

    def __init__(self, soak: Soak) -> None:
        self.dt = soak.cfg.sim.dt
        self.by: dict[str, list[tuple[Instance, dict[str, np.ndarray]]]] = {"master": [], "slave": []}
        for inst in soak.instances:
            if inst.name in self.by and trace_path(inst.out, inst.name, "ticks").exists():
                tr = load_side_trace(inst.out, inst.name)
                ticks = read_trace(trace_path(inst.out, inst.name, "ticks"))
                tr["work_us"] = np.asarray(ticks["work_us"])
                tr["safe"] = np.asarray(ticks["safe"])
                self.by[inst.name].append((inst, tr))

    def window(self, role: str, t0: float, t1: float) -> list[tuple[Instance, dict[str, np.ndarray], np.ndarray]]:
        out = []
        for inst, tr in self.by[role]:
            t = tr["k"] * self.dt
            m = (t >= t0) & (t < t1)
            if m.any():
                out.append((inst, tr, m))
        return out


def side_row(sides: Sides, role: str, slot: Slot, dt: float) -> dict[str, Any]:
    parts = sides.window(role, slot.t0, slot.t1)
    late = np.concatenate([tr["lateness_us"][m] for _, tr, m in parts]) if parts else np.empty(0)
    work = np.concatenate([tr["work_us"][m] for _, tr, m in parts]) if parts else np.empty(0)
    over = int(np.sum(late + work > dt * 1e6))
    trips, safe_end, skipped = 0, False, 0
    for _, tr, m in parts:
        s = tr["safe"][m] > 0.5
        trips += int(np.sum(s[1:] & ~s[:-1]) + (1 if s[0] else 0))
        safe_end = bool(s[-1])
        # every due tick of the window while the instance lived, less those it ran: also a gap
        # that straddles the window's edge (a diff inside the window alone misses its part)
        k = tr["k"]
        alive = np.arange(int(k[0]), int(k[-1]) + 1) * dt
        skipped += int(np.sum((alive >= slot.t0) & (alive < slot.t1))) - int(np.sum(m))
    return {
        "ticks": len(late),
        "ticks_due": round((slot.t1 - slot.t0) / dt),
        "lateness_us": summary(late),
        "overruns": over,
        "overrun_fraction": over / max(1, len(late)),
        "skipped": skipped,
        "watchdog_trips": trips,
        "safe_at_end": safe_end,
    }


def _impedance(cfg: Any, sides: Sides, t0: float, t1: float) -> float | None:
    """Slave impedance RMSE [m] over [t0, t1): each instance's stretch on its own, pooled."""
    if t1 <= t0:
        return None
    errs = []
    for _, tr, m in sides.window("slave", t0, t1):
        side = split_columns(tr["rows"][m])
        refs = tr["refs"][m]
        periods = tick_periods(tr["k"][m] * cfg.sim.dt, cfg.sim.dt)  # an instance's stretch may skip ticks
        errs.append(impedance_error(cfg, side, refs[:, :2], refs[:, 2:], periods))
    return rms_norm(np.concatenate(errs)) if errs else None


def _channel(soak: Soak) -> dict[str, list[tuple[Instance, dict[str, np.ndarray], dict[str, np.ndarray]]]]:
    out: dict[str, list] = {"m2s": [], "s2m": []}
    for inst in soak.instances:
        if inst.name != "channel":
            continue
        for d in out:
            f, r = trace_path(inst.out, "channel", d), trace_path(inst.out, "channel", f"release_{d}")
            if f.exists() and r.exists():
                out[d].append((inst, {k: np.asarray(v) for k, v in read_trace(f).items()},
                               {k: np.asarray(v) for k, v in read_trace(r).items()}))  # fmt: skip
    return out


def _channel_row(ch: dict[str, list], slot: Slot) -> dict[str, Any]:
    row: dict[str, Any] = {}
    errs, heads = [], []
    for d, parts in ch.items():
        n_in, dropped, corrupted, delays = 0, {}, 0, []
        for _, f, r in parts:
            m = (f["arrival_s"] >= slot.t0) & (f["arrival_s"] < slot.t1)
            n_in += int(m.sum())
            for i, c in enumerate(CAUSES[1:], start=1):
                k = int(np.sum(m & (f["cause"] == i)))
                if k:
                    dropped[c] = dropped.get(c, 0) + k
            ok = m & (f["cause"] == 0)
            corrupted += int(np.sum(ok & (f["corrupted"] > 0)))
            delays.append(f["delay_s"][ok])
            rm = (r["due_s"] >= slot.t0) & (r["due_s"] < slot.t1)
            errs.append(r["error_s"][rm])
            heads.append(r["error_s"][rm & _burst_heads(r["due_s"])])
        dl = np.concatenate(delays) if delays else np.empty(0)
        row[d] = {"in": n_in, "dropped": dropped, "corrupted": corrupted, "delay_s": summary(dl)}
    row["release_error_us"] = summary(np.concatenate(errs) * 1e6 if errs else [])
    row["release_error_burst_heads_us"] = summary(np.concatenate(heads) * 1e6 if heads else [])
    return row


def _burst_heads(due: np.ndarray) -> np.ndarray:
    """Packets not queued behind another: due more than BURST_GAP_S after the previous one."""
    return np.concatenate([[True], np.diff(due) > BURST_GAP_S]) if len(due) else np.zeros(0, bool)


def _last_record(sides: Sides, ch: dict[str, list], inst: Instance) -> float | None:
    """Run time [s] of a (killed) instance's last record on disk; None if it has none.

    Later than that its records were lost with it: the last batch, or more if its IO thread was
    behind (a write can stall for a second when the disk is busy)."""
    ts = [-np.inf]
    if inst.name == "channel":
        for parts in ch.values():
            for i, f, _ in parts:
                a = f["arrival_s"][np.isfinite(f["arrival_s"])] if i is inst else np.empty(0)
                if len(a):
                    ts.append(float(a.max()))
        return max(ts) if len(ts) > 1 else None
    for i, tr in sides.by[inst.name]:
        if i is inst and len(tr["k"]):
            ticks = float(tr["k"][-1] * sides.dt)
            rx = float(np.max(tr["rx_seq"] * sides.dt + tr["rx_delay"])) if len(tr["rx_seq"]) else ticks
            ts.append(min(ticks, rx))
    return max(ts) if len(ts) > 1 else None


def _recovered(soak: Soak, sides: Sides, ch: dict[str, list], name: str, n: int) -> float | None:
    """When instance ``n`` of ``name`` first did its work (first tick / first packet) [s]."""
    if name == "channel":
        ts = [f["arrival_s"][np.isfinite(f["arrival_s"])] for parts in ch.values() for i, f, _ in parts if i.n == n]
        ts = [t for t in ts if len(t)]
        return float(min(t.min() for t in ts)) if ts else None
    for inst, tr in sides.by[name]:
        if inst.n == n and len(tr["k"]):
            return float(tr["k"][0] * sides.dt)
    return None


def _machine(soak: Soak, slot: Slot) -> dict[str, Any]:
    """The machine during a phase: probe time relative to the run's fastest decile, and CPU steal."""
    m = soak.machine
    if len(m) < 2:
        return {"slowdown": None, "steal_pct": None}
    probe = np.array([x[1] for x in m])
    fast = float(np.percentile(probe, 10))
    inside = [i for i, x in enumerate(m) if slot.t0 <= x[0] < slot.t1]
    if not inside:
        return {"slowdown": None, "steal_pct": None}
    a, b = max(0, inside[0] - 1), inside[-1]
    total = m[b][3] - m[a][3]
    return {"slowdown": round(float(np.median(probe[inside])) / fast, 2),
            "steal_pct": round(100.0 * (m[b][2] - m[a][2]) / total, 2) if total > 0 else None}  # fmt: skip


def _detections(soak: Soak, kill: dict[str, Any], until: float) -> dict[str, float | None]:
    """How long each process alive at a kill took to log the victim as gone (liveliness) [s].

    From the observer's final events, or from the newest events in its last checkpoint; an
    observer whose record ends less than 2 s after the kill (itself killed), or whose kept
    events do not reach back to the kill, is not judged. Events from ``until`` on (the victim's
    next kill) belong to another kill.
    """
    out: dict[str, float | None] = {}
    t_kill = kill["killed_t"]
    for inst in soak.instances:
        gone = inst.killed_t if inst.killed_t is not None else inst.ended_t
        if inst.name == kill["name"] or inst.started_t > t_kill or (gone is not None and gone < t_kill + 2.0):
            continue
        st = _stats(inst)
        events = st.get("events", [])
        hit = [e["t"] for e in events if e.get("t") is not None and t_kill - 0.05 <= e["t"] < until
               and e.get("text", "").startswith(f"{kill['name']} gone")]  # fmt: skip
        if hit:
            out[f"{inst.name}-{inst.n}"] = round(min(hit) - t_kill, 4)
        elif st["_final"] or _covers(events, t_kill):
            out[f"{inst.name}-{inst.n}"] = None  # its record covers the kill and has no such event
    return out


def _covers(events: list[dict[str, Any]], t: float) -> bool:
    """Whether a checkpoint's newest events span run time ``t`` (older ones may have dropped out)."""
    ts = [e["t"] for e in events if e.get("t") is not None]
    return bool(ts) and min(ts) <= t < max(ts)


def _ledger(soak: Soak, sides: Sides, ch: dict[str, list], windows: list, dt: float, end: float) -> dict[str, Any]:
    out = {}
    for d, sender, receiver in (("m2s", "master", "slave"), ("s2m", "slave", "master")):
        sent = [tr["k"] for _, tr in sides.by[sender]]
        arrived = [tr["rx_seq"] for _, tr in sides.by[receiver]]
        fates = [f for _, f, _ in ch[d]]
        out[d] = classify(sent, fates, arrived, windows, dt, end)
    return out


def _hostile(soak: Soak) -> dict[str, Any]:
    """Injected against rejected, per reason and target; exact where genuine traffic cannot add any."""
    out: dict[str, Any] = {}
    for target in ("slave", "master"):
        sent: dict[str, int] = dict.fromkeys(REASONS, 0)
        for h in soak.hostile_sent:
            if h["target"] == target:
                for r, n in h["sent"].items():
                    sent[r] += n
        if not any(sent.values()):
            continue
        rejected: dict[str, int] = {}
        final = True
        spans = [h["t"] for h in soak.hostile_sent if h["target"] == target]
        for inst in soak.instances:
            if inst.name != target:
                continue
            st = _stats(inst)
            gone = inst.killed_t if inst.killed_t is not None else inst.ended_t
            hit = [t1 for t0, t1 in spans if inst.started_t <= t1 and (gone is None or gone >= t0)]
            # a killed instance's last checkpoint is exact if it was written after every burst it lived through
            final &= st["_final"] or not hit or st.get("t", -1.0) >= max(hit) + 0.5
            rej = st.get("packets", st.get("rx", {})).get("rejected", {})
            for r, n in rej.items():
                rejected[r] = rejected.get(r, 0) + n
        rows = {r: {"sent": sent[r], "rejected": rejected.get(r, 0)} for r in REASONS}
        held = sum(h.get("held", 0) for h in soak.hostile_sent if h["target"] == target)
        out[target] = {"per_reason": rows, "from_final_stats": final, "held_while_down": held}
    return out


def _memory(soak: Soak) -> tuple[dict[str, Any], dict[tuple[str, int], float]]:
    """soak.json's memory rows, and each judged instance's RSS growth after warm-up [MB] unrounded."""
    b = soak.profile.bounds
    out: dict[str, Any] = {"instances": []}
    growths: dict[tuple[str, int], float] = {}
    end = soak.duration
    for inst in soak.instances:
        # while the run lasts: after it, a process computes its final stats from its memory-mapped
        # trace files, whose pages count in its RSS (file-backed, reclaimable; ~0.7 GB after 30 min)
        rss = [(t, m) for t, m in inst.rss if t <= end]
        row: dict[str, Any] = {"name": inst.name, "instance": inst.n, "samples": len(rss)}
        if rss:
            row["rss_first_mb"], row["rss_last_mb"], row["rss_max_mb"] = rss[0][1], rss[-1][1], max(m for _, m in rss)
            late = [(t, m) for t, m in rss if t >= rss[0][0] + b.warmup_s]
            if late and rss[-1][0] - rss[0][0] >= b.warmup_s + 10.0:
                growth = late[-1][1] - late[0][1]
                span = late[-1][0] - late[0][0]
                row["growth_after_warmup_mb"] = round(growth, 2)
                growths[inst.name, inst.n] = growth
                row["growth_mb_per_min"] = round(60.0 * growth / span, 3) if span > 0 else None
            else:
                row["growth_after_warmup_mb"] = None  # lived too short to judge
        out["instances"].append(row)
    return out, growths


# ---------------------------------------------------------------- the measurement


@dataclass
class Evidence:
    """What a soak's files say, measured once: its kills (with their recoveries and who noticed),
    per phase the sides' and the channel's rows and tracking, the ledger, the hostile packets'
    counts and the memory samples. The invariants judge it; soak.json reports it."""

    soak: Soak
    slots: list[Slot]
    kills: list[dict[str, Any]]
    phases: list[dict[str, Any]]
    killed_in: list[set[str]]  # per phase: the processes killed (and back) within it
    ledger: dict[str, Any]
    hostile: dict[str, Any]
    memory: dict[str, Any]
    rss_growth_mb: dict[tuple[str, int], float]  # per judged instance (name, n): unrounded


def measure(soak: Soak, slots: list[Slot]) -> Evidence:
    cfg, b, dt = soak.cfg, soak.profile.bounds, soak.cfg.sim.dt
    end = soak.duration
    sides, ch = Sides(soak), _channel(soak)
    kills = []
    for inst in soak.instances:
        if inst.killed_t is None:
            continue
        back = _recovered(soak, sides, ch, inst.name, inst.n + 1)
        restarted = next((i.started_t for i in soak.instances if i.name == inst.name and i.n == inst.n + 1), None)
        kills.append({"name": inst.name, "killed_t": inst.killed_t, "last_record_t": _last_record(sides, ch, inst),
                      "restarted_t": restarted, "recovered_t": back,
                      "outage_s": None if back is None else back - inst.killed_t})  # fmt: skip
    for k in kills:
        later = [j["killed_t"] for j in kills if j["name"] == k["name"] and j["killed_t"] > k["killed_t"]]
        k["detected_s"] = _detections(soak, k, min(later, default=float("inf")))
    loss_s = RECORD_BATCH * dt + 0.1  # a victim's unflushed last batch, with margin [s]
    windows = []
    for k in kills:
        t0 = k["killed_t"] - loss_s
        if k["last_record_t"] is not None:
            t0 = min(t0, k["last_record_t"] - 0.05)
        windows.append((t0, (k["recovered_t"] or end) + 0.1, f"{k['name']} killed"))
    phases, killed_in = [], []
    for s in slots:
        killed_here = {f.target for f in s.phase.faults if f.kind == "kill" and s.t0 + f.end_s <= s.t1}
        row: dict[str, Any] = {"index": s.index, "name": s.phase.name, "t0": s.t0, "t1": s.t1,
                               "link_m2s": link_summary({d: to_dict(s.phase.link[d]) for d in ("m2s", "s2m")}),
                               "faults": [f"{f.kind} {f.target}" for f in s.phase.faults]}  # fmt: skip
        for role in ("master", "slave"):
            row[role] = side_row(sides, role, s, dt) | {"exempt": role in killed_here}
        row["channel"] = _channel_row(ch, s)
        # tracking: not in kill phases, nor until recovery_s after a killed process came back
        t_from = s.t0
        for k in kills:
            if k["killed_t"] < s.t0 and k["recovered_t"] is not None:
                t_from = max(t_from, k["recovered_t"] + b.recovery_s)
        row["slave_impedance_rmse_m"] = None if killed_here else _impedance(cfg, sides, t_from, s.t1)
        row["tracking_judged_from_t"] = None if killed_here else t_from
        row["machine"] = _machine(soak, s)
        row["hostile_sent"] = {h["target"]: sum(h["sent"].values()) for h in soak.hostile_sent if h["slot"] == s.index}
        phases.append(row)
        killed_in.append(killed_here)
    ledger = _ledger(soak, sides, ch, windows, dt, end)
    memory, growths = _memory(soak)
    return Evidence(soak, slots, kills, phases, killed_in, ledger, _hostile(soak), memory, growths)


# ---------------------------------------------------------------- the invariants


class Violation(NamedTuple):
    """One broken invariant: its name, what happened, and the phase it happened in (if one)."""

    invariant: str
    text: str
    phase: int | None = None


class Invariant(NamedTuple):
    """A named check of a soak: what it holds, and the violations of it that the evidence shows."""

    name: str
    holds: str
    check: Callable[[Evidence, Bounds], list[Violation]]


def _survived(ev: Evidence, b: Bounds) -> list[Violation]:
    return [Violation("survived", ev.soak.failure)] if ev.soak.failure else []


def _restarted(ev: Evidence, b: Bounds) -> list[Violation]:
    out = []
    for k in ev.kills:
        back, restarted = k["recovered_t"], k["restarted_t"]
        if back is None and k["killed_t"] < ev.soak.duration - 5.0:
            out.append(Violation("restarted", f"{k['name']} killed at t = {k['killed_t']:.2f} s never came back"))
        elif back is not None and restarted is not None and back - restarted > b.restart_s:
            out.append(Violation("restarted", f"{k['name']} restarted at t = {restarted:.2f} s took "
                                              f"{back - restarted:.1f} s to work"))  # fmt: skip
    return out


def _noticed(ev: Evidence, b: Bounds) -> list[Violation]:
    out = []
    for k in ev.kills:
        for who, dt_ in k["detected_s"].items():
            if dt_ is None or dt_ > b.detect_s:
                late = "never" if dt_ is None else f"after {dt_:.2f} s"
                text = f"{who} noticed {k['name']}'s death at t = {k['killed_t']:.2f} s {late} (bound {b.detect_s:g} s)"
                out.append(Violation("deaths_noticed", text))
    return out


def _per_side(ev: Evidence, test: Callable[[str, dict[str, Any], dict[str, Any]], str | None], name: str,
              ) -> list[Violation]:  # fmt: skip
    """``test(role, side row, phase row)`` of each side in each phase: a violation's text or None."""
    return [Violation(name, text, row["index"]) for row in ev.phases for role in ("master", "slave")
            if (text := test(role, row[role], row)) is not None]  # fmt: skip


def _loop_timing(ev: Evidence, b: Bounds) -> list[Violation]:
    def lateness(role: str, r: dict[str, Any], row: dict[str, Any]) -> str | None:
        p99 = r["lateness_us"]["p99"]
        if not r["exempt"] and r["ticks"] and p99 is not None and p99 > b.lateness_p99_us:
            return f"{role} lateness p99 {p99:.0f} us > {b.lateness_p99_us:g}"
        return None

    def overruns(role: str, r: dict[str, Any], row: dict[str, Any]) -> str | None:
        if not r["exempt"] and r["ticks"] and r["overrun_fraction"] > b.overrun_fraction:
            return f"{role} overruns {r['overrun_fraction']:.2%} > {b.overrun_fraction:.2%}"
        return None

    return _per_side(ev, lateness, "loop_timing") + _per_side(ev, overruns, "loop_timing")


def _ticks_run(ev: Evidence, b: Bounds) -> list[Violation]:
    def test(role: str, r: dict[str, Any], row: dict[str, Any]) -> str | None:
        if not r["exempt"] and r["ticks"] < 0.5 * r["ticks_due"]:
            return f"{role} ran only {r['ticks']} of {r['ticks_due']} ticks"
        return None

    return _per_side(ev, test, "ticks_run")


def _watchdogs(ev: Evidence, b: Bounds) -> list[Violation]:
    def test(role: str, r: dict[str, Any], row: dict[str, Any]) -> str | None:
        if not r["safe_at_end"]:
            return None
        # excused only while a killed process is not back yet, or only just back
        backs = [k["recovered_t"] or ev.soak.duration for k in ev.kills if k["killed_t"] < row["t1"]]
        if not backs or row["t1"] - max(backs) > b.watchdog_recovery_s:
            return f"{role} still in its safe state at the end of the phase"
        return None

    return _per_side(ev, test, "watchdogs_recover")


def _release(ev: Evidence, b: Bounds) -> list[Violation]:
    out = []
    for row, killed in zip(ev.phases, ev.killed_in):
        rel = row["channel"]["release_error_burst_heads_us"]["p99"]
        if "channel" not in killed and rel is not None and rel > b.release_error_p99_us:
            out.append(Violation("release_timing", f"channel release error p99 (burst heads) {rel:.0f} us > "
                                                   f"{b.release_error_p99_us:g}", row["index"]))  # fmt: skip
    return out


def _tracking(ev: Evidence, b: Bounds) -> list[Violation]:
    return [Violation("tracking", f"slave impedance RMSE {imp * 1e3:.2f} mm > {b.slave_impedance_rmse_m * 1e3:g} mm",
                      row["index"])
            for row in ev.phases if (imp := row["slave_impedance_rmse_m"]) is not None
            and imp > b.slave_impedance_rmse_m]  # fmt: skip


def _accounted(ev: Evidence, b: Bounds) -> list[Violation]:
    return [Violation("packets_accounted", f"{d}: {lg['unaccounted']} sequence numbers unaccounted, e.g. "
                                           f"{lg['unaccounted_examples'][:3]}")
            for d, lg in ev.ledger.items() if lg["unaccounted"]]  # fmt: skip


def _hostile_rejected(ev: Evidence, b: Bounds) -> list[Violation]:
    out = []
    for target, h in ev.hostile.items():
        for r, x in h["per_reason"].items():
            short = x["rejected"] < x["sent"] if r in NATURAL else x["rejected"] != x["sent"]
            if short and h["from_final_stats"]:
                out.append(Violation("hostile_rejected", f"hostile at the {target}: {x['sent']} {r} packets sent, "
                                                         f"{x['rejected']} rejected as {r}"))  # fmt: skip
    return out


def _memory_bounded(ev: Evidence, b: Bounds) -> list[Violation]:
    return [Violation("memory", f"{name} (instance {n}) RSS grew {g:.1f} MB after warm-up > {b.rss_growth_mb:g} MB")
            for (name, n), g in ev.rss_growth_mb.items() if g > b.rss_growth_mb]  # fmt: skip


INVARIANTS: tuple[Invariant, ...] = (
    Invariant("survived", "no process died that should have lived", _survived),
    Invariant("restarted", "each killed process worked again within restart_s of its restart", _restarted),
    Invariant("deaths_noticed", "every other process logged a killed one as gone within detect_s", _noticed),
    Invariant("loop_timing", "each live side's lateness p99 and overrun fraction within bounds, every phase",
              _loop_timing),
    Invariant("ticks_run", "each live side ran at least half of every phase's ticks", _ticks_run),
    Invariant("watchdogs_recover", "no side still in its safe state at a phase's end, but just after a kill",
              _watchdogs),
    Invariant("release_timing", "the channel's release error p99 (burst heads) within bounds, outside its kills",
              _release),
    Invariant("tracking", "the slave's impedance RMSE within bounds, outside kills and recovery_s after",
              _tracking),
    Invariant("packets_accounted", "every published sequence number accounted for (the ledger)", _accounted),
    Invariant("hostile_rejected", "every hostile packet rejected, counted under its own reason",
              _hostile_rejected),
    Invariant("memory", "each process instance's RSS growth after warmup_s within bounds", _memory_bounded),
)  # fmt: skip


def judge(soak: Soak, slots: list[Slot], interrupted: bool) -> dict[str, Any]:
    """``soak.json``: the evidence, every invariant's violations, and the verdict."""
    ev = measure(soak, slots)
    b = soak.profile.bounds
    found = [(i, v) for i, inv in enumerate(INVARIANTS) for v in inv.check(ev, b)]
    # global ones first, then the phases' in phase order, then the ledger's and the rest
    ledger_at = next(i for i, inv in enumerate(INVARIANTS) if inv.name == "packets_accounted")
    found.sort(key=lambda iv: (0, 0, iv[0]) if iv[1].phase is None and iv[0] < ledger_at
               else (1, iv[1].phase, iv[0]) if iv[1].phase is not None else (2, 0, iv[0]))  # fmt: skip
    violations = [v for _, v in found]
    names = {row["index"]: row["name"] for row in ev.phases}
    for row in ev.phases:
        row["violations"] = [v.text for v in violations if v.phase == row["index"]]
    return {
        "run_id": soak.run_id,
        "profile": soak.profile.name,
        "profile_source": soak.profile.source,
        "controller": soak.controller,
        "duration_s": soak.duration,
        "rt_priority": soak.rt_priority,
        "bounds": {k: getattr(b, k) for k in b.__dataclass_fields__},
        "verdict": "interrupted" if interrupted else ("pass" if not violations else "fail"),
        "violations": [
            v.text if v.phase is None else f"phase {v.phase} ({names[v.phase]}): {v.text}" for v in violations
        ],
        "invariants": {
            inv.name: {"holds": inv.holds, "violations": sum(1 for v in violations if v.invariant == inv.name)}
            for inv in INVARIANTS
        },
        "phases": ev.phases,
        "kills": ev.kills,
        "ledger": ev.ledger,
        "hostile": ev.hostile,
        "memory": ev.memory,
        "instances": [i.info for i in soak.instances],
        "events": soak.events,
        "machine_samples": soak.machine,
        "host": soak.host,
    }
