"""The soak's terminal table, and ``teleop soak --rejudge``: a finished soak judged again
(``teleop.soak.invariants``) from its ``soak_state.json`` and files, with its own bounds or
another profile's."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from common.runtime.stats import write_json
from teleop.soak.invariants import judge
from teleop.soak.profile import schedule
from teleop.soak.record import read_state


def _fmt(v: float | None, scale: float = 1.0, f: str = "{:.0f}") -> str:
    return "-" if v is None else f.format(v * scale)


def print_table(doc: dict[str, Any]) -> None:
    """The per-phase table and the verdict, for the terminal."""
    print(f"{'#':>3} {'t [s]':>11}  {'phase':<38} {'lat p99 m/s [us]':>17} {'ovr m/s':>8} "
          f"{'rel p99':>7} {'m2s delay':>10} {'drop':>5} {'imp [mm]':>8} {'trips':>5} {'slow':>5}  ok")  # fmt: skip
    for p in doc["phases"]:
        m, s, c = p["master"], p["slave"], p["channel"]
        drop = sum(c["m2s"]["dropped"].values()) + sum(c["s2m"]["dropped"].values())
        lat = f"{_fmt(m['lateness_us']['p99'])}/{_fmt(s['lateness_us']['p99'])}"
        ovr = f"{m['overruns']}/{s['overruns']}"
        dl = c["m2s"]["delay_s"]["mean"]
        print(f"{p['index']:>3} {p['t0']:>5.0f}-{p['t1']:<5.0f}  {p['name'][:38]:<38} {lat:>17} {ovr:>8} "
              f"{_fmt(c['release_error_burst_heads_us']['p99']):>7} {_fmt(dl, 1e3, '{:.0f} ms'):>10} {drop:>5} "
              f"{_fmt(p['slave_impedance_rmse_m'], 1e3, '{:.3f}'):>8} "
              f"{m['watchdog_trips'] + s['watchdog_trips']:>5} {_fmt(p['machine']['slowdown'], 1, '{:.1f}x'):>5}  "
              f"{'ok' if not p['violations'] else 'FAIL'}")  # fmt: skip
    for d, lg in doc["ledger"].items():
        print(f"ledger {d}: {lg['published']} published, {lg['arrived']} arrived, dropped {lg['dropped']}, "
              f"corrupted {lg['corrupted']}, due after end {lg['due_after_end']}, lost in faults "
              f"{lg['lost_in_fault']}, unaccounted {lg['unaccounted']}")  # fmt: skip
    for k in doc["kills"]:
        seen = ", ".join(f"{w} {_fmt(v, 1e3, '{:.0f} ms')}" for w, v in k.get("detected_s", {}).items())
        print(f"{k['name']} killed at {k['killed_t']:.2f} s, noticed by {seen or '-'}; working again after "
              f"{_fmt(k['outage_s'], 1, '{:.2f}')} s")  # fmt: skip
    for v in doc["violations"]:
        print(f"VIOLATION: {v}")
    print(f"verdict: {doc['verdict'].upper()} ({len(doc['violations'])} violations)")


def rejudge(out: Path, profile: Path | None) -> int:
    """Judge a finished soak again from OUT/soak_state.json and its files (``--profile``: other bounds)."""
    soak, interrupted = read_state(out, profile)
    slots, _ = schedule(soak.profile, soak.duration)
    doc = judge(soak, slots, interrupted)
    write_json(out / "soak.json", doc)
    print_table(doc)
    return 0 if doc["verdict"] == "pass" else 1
