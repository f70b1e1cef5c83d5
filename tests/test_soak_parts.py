"""The soak's pure parts: profiles, schedule, the per-packet ledger, hostile packets."""

from __future__ import annotations

import numpy as np
import pytest

from common.config import ConfigError
from common.net.codec import KIND_MASTER, StateMsg, encode, run_tag
from common.net.receiver import Receiver
from common.runtime.configfile import load
from teleop.soak.hostile import REASONS, craft
from teleop.soak.ledger import classify
from teleop.soak.profile import load_profile, profile_from_toml, schedule

CFG = load(None)
BASE = {"m2s": CFG.channel.m2s, "s2m": CFG.channel.s2m}


def test_the_default_profile_covers_every_feature_and_fault() -> None:
    p = load_profile(None, BASE)
    assert p.cycle_s == 60.0
    links = [ph.link["m2s"] for ph in p.phases]
    models = {lk.delay.model for lk in links}
    assert {"normal", "ou", "paretonormal"} <= models
    assert any(lk.loss_model == "gilbert_elliott" for lk in links)
    assert any(lk.duplicate and lk.corrupt and lk.order == "fifo" and lk.rate for lk in links)
    assert any(r.key == "delay.mean" and r.end == 0.5 for ph in p.phases for r in ph.ramps)
    faults = {(f.kind, f.target) for ph in p.phases for f in ph.faults}
    assert faults == {("kill", "channel"), ("kill", "slave"), ("hostile", "slave"), ("hostile", "master")}


def test_the_schedule_cycles_ramps_and_places_faults() -> None:
    p = load_profile(None, BASE)
    slots, actions = schedule(p, 130.0)
    assert [s.phase.name for s in slots[:9]] == [s.phase.name for s in slots[9:18]]
    assert slots[-1].t1 == 130.0 and slots[-1].t1 - slots[-1].t0 == 2.0  # the ramp phase, cut short
    ramp = [a.link["m2s"]["delay"]["mean"] for a in actions if a.kind == "link" and a.slot == 1]
    assert ramp[0] == pytest.approx(0.1) and ramp[-1] == pytest.approx(0.5) and np.all(np.diff(ramp) > 0)
    kills = [(a.t, a.kind, a.target) for a in actions if a.kind in ("kill", "restart")]
    assert kills[:4] == [(42.0, "kill", "channel"), (43.0, "restart", "channel"),
                         (50.0, "kill", "slave"), (51.0, "restart", "slave")]  # fmt: skip
    assert [a.t for a in actions] == sorted(a.t for a in actions)


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ("[[phase]]\nduration_s = 1\nboth = { loss = 2.0 }", "phase[0].m2s.loss"),
        ("[[phase]]\nduration_s = 1\nm2s = { delay = { modle = 'x' } }", "phase[0].m2s.delay.modle"),
        ("[[phase]]\nduration_s = -1", "phase[0].duration_s"),
        ("[[phase]]\nduration_s = 4\nfault = [{ kind = 'kill', target = 'router', at_s = 1 }]", "fault[0].target"),
        ("[[phase]]\nduration_s = 4\nfault = [{ kind = 'kill', target = 'slave', at_s = 3.5 }]", "fault[0]: ends"),
        ("[[phase]]\nduration_s = 4\nramp = [{ key = 'delay.mean', start = 0.1, end = -1 }]", "ramp[0]"),
        ("[bounds]\nlateness_p99_us = 0\n[[phase]]\nduration_s = 1", "bounds.lateness_p99_us"),
        (
            "[[phase]]\nduration_s = 6\nfault = [{ kind = 'kill', target = 'channel', at_s = 1, restart_after_s = 3 },"
            " { kind = 'kill', target = 'channel', at_s = 2 }]",
            "fault[1]: overlaps fault[0]",
        ),
        (
            "[[phase]]\nduration_s = 4\nboth = { delay = { model = 'uniform', low = 0.0, high = 1.0 } }\n"
            "ramp = [{ key = 'delay.low', start = 0.0, end = 0.6 }, { key = 'delay.high', start = 1.0, end = 0.5 }]",
            "low/high",  # each ramp alone is valid; together they cross
        ),
        ("name = 'x'", "at least one [[phase]]"),
        ("[[phase]\n", "not valid TOML"),
    ],
)
def test_a_bad_profile_is_refused_naming_the_key(text: str, key: str) -> None:
    with pytest.raises(ConfigError, match=key.replace("[", r"\[").replace("]", r"\]")):
        profile_from_toml(text, BASE)


def _fates(seq, arrival, delay, cause, corrupted=None) -> dict:
    flags = np.zeros(len(seq)) if corrupted is None else np.array(corrupted, float)
    cols = {"seq": seq, "arrival_s": arrival, "delay_s": delay, "cause": cause}
    return {k: np.array(v, float) for k, v in cols.items()} | {"corrupted": flags}


def test_the_ledger_puts_every_packet_in_one_category() -> None:
    dt = 0.001
    sent = [np.arange(0, 10)]
    fates = [_fates([0, 1, 2, 3, 4, 9], [0.0, 0.001, 0.002, 0.003, 0.004, 0.009], [0.1, np.nan, 0.1, 0.1, 0.1, 0.1],
                    [0, 2, 0, 0, 0, 0], [0, 0, 1, 0, 0, 0])]  # fmt: skip
    arrived = [np.array([0, 4])]
    # 3: delivered but never arrived, its release (0.103 s) inside a fault window; 5..8: never reached the
    # channel, sent at 5..8 ms: 5 and 6 inside the window, 7 and 8 not; 9: due after the end
    out = classify(sent, fates, arrived, [(0.005, 0.0065, "channel killed"), (0.1, 0.11, "slave killed")], dt, 0.105)
    assert out["published"] == 10 and out["arrived"] == 2
    assert out["dropped"] == {"loss": 1} and out["corrupted"] == 1 and out["due_after_end"] == 1
    assert out["lost_in_fault"] == {"channel killed": 2, "slave killed": 1}
    assert out["unaccounted"] == 2 and [e["seq"] for e in out["unaccounted_examples"]] == [7, 8]
    total = out["arrived"] + sum(out["dropped"].values()) + out["corrupted"] + out["due_after_end"]
    assert total + sum(out["lost_in_fault"].values()) + out["unaccounted"] == out["published"]


def test_the_ledger_counts_what_only_the_channel_saw_as_published() -> None:
    # a killed sender's last batch never reached its trace, but the channel logged and delivered it
    out = classify([np.arange(5)], [_fates([5, 6], [0.005, 0.006], [0.1, 0.1], [0, 0])], [np.arange(7)], [], 1e-3, 1)
    assert out["published"] == 7 and out["arrived"] == 7 and out["unaccounted"] == 0


@pytest.mark.parametrize("reason", REASONS)
def test_each_hostile_packet_is_rejected_for_its_reason(reason: str) -> None:
    rng = np.random.default_rng(0)
    tag = run_tag("soak")
    for _ in range(50):
        rx = Receiver(KIND_MASTER, tag, 1e-3)
        z = (0.0, 0.0)
        assert rx.offer(encode(StateMsg(KIND_MASTER, 30_000, 30.0, z, z, z, z, z, z, z, tag)), 30.1)
        assert not rx.offer(craft(reason, rng, KIND_MASTER, tag, 30.2, 1e-3), 30.2)
        assert rx.rejected == {reason: 1}, reason
        assert rx.latest.seq == 30_000 and rx.delay_log == [(30_000, pytest.approx(0.1))]  # none logged


def test_ticks_skipped_across_a_phase_edge_are_counted_in_both_phases() -> None:
    from teleop.soak.invariants import Sides, side_row
    from teleop.soak.profile import Slot

    sides = Sides.__new__(Sides)
    sides.dt = 1e-3
    k = np.array([*range(0, 998), *range(1003, 2000)], dtype=float)  # 998..1002 skipped, across t = 1 s
    zeros = np.zeros(len(k))
    sides.by = {"master": [(None, {"k": k, "lateness_us": zeros, "work_us": zeros, "safe": zeros})], "slave": []}
    first = side_row(sides, "master", Slot(0, None, 0.0, 1.0), 1e-3)
    second = side_row(sides, "master", Slot(1, None, 1.0, 2.0), 1e-3)
    assert (first["ticks"], first["skipped"]) == (998, 2)
    assert (second["ticks"], second["skipped"]) == (997, 3)
    # before an instance's first tick and after its last, nothing is counted as skipped
    late = side_row(sides, "master", Slot(2, None, 1.5, 2.5), 1e-3)
    assert (late["ticks"], late["skipped"]) == (500, 0)


def test_a_non_finite_packet_put_late_is_still_rejected_as_non_finite() -> None:
    """A starved supervisor crafts at t = 30.2 s and puts it after a genuine packet of t = 30.3 s
    was accepted: the NaN is in the payload, which only a packet newer than the newest is
    decoded for, so it must not be superseded (soak: 3 of ~3,000 were counted as stale)."""
    rng = np.random.default_rng(1)
    tag = run_tag("soak")
    z = (0.0, 0.0)
    for _ in range(50):
        rx = Receiver(KIND_MASTER, tag, 1e-3)
        assert rx.offer(encode(StateMsg(KIND_MASTER, 30_300, 30.3, z, z, z, z, z, z, z, tag)), 30.35)
        assert not rx.offer(craft("non_finite", rng, KIND_MASTER, tag, 30.2, 1e-3), 30.35)
        assert rx.rejected == {"non_finite": 1} and rx.latest.seq == 30_300
