"""Watchdog, safe states and joint limits, in the pure core and in a lossy offline run."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from common.build import make_sides
from common.config import Config, ConfigError, from_dict
from common.control.safety import SafetyParams, Watchdog, limit
from common.net.link import LinkParams
from common.side.step import LOG_COLUMNS
from common.sim.lockstep import simulate
from common.sim.metrics import compute

DT = 1e-3
FC = sum(w for name, w in LOG_COLUMNS[: [n for n, _ in LOG_COLUMNS].index("f_coupling")])  # its log column


def test_watchdog_trips_after_the_timeout_and_recovers_on_its_own() -> None:
    w = Watchdog(0.25)
    events = [(k, w.update(k * DT, 0.0 if k < 100 else (k * DT if k > 600 else 0.1))) for k in range(700)]
    tripped = [k for k, e in events if e == "tripped"]
    recovered = [k for k, e in events if e == "recovered"]
    assert tripped == [351] and recovered == [601]  # 0.25 s after the last arrival at 0.1 s
    assert w.trips == 1 and w.tripped_ticks == 250


def test_never_hearing_from_the_other_side_trips_too() -> None:
    w = Watchdog(0.25)
    assert [w.update(k * DT, None) for k in range(300)].count("tripped") == 1


def test_limits_damp_speed_clip_torque_and_zero_nan() -> None:
    p = SafetyParams(tau_max=(10.0, 5.0), dq_max=(1.0, 1.0), dq_damping=(4.0, 4.0)).k
    assert limit(p, (3.0, -2.0), (0.5, -0.5)) == ((3.0, -2.0), 0, 0)
    tau, n_dq, n_tau = limit(p, (3.0, 0.0), (2.0, 0.0))  # 1 rad/s over: 4 N m of braking
    assert tau == (-1.0, 0.0) and (n_dq, n_tau) == (1, 0)
    assert limit(p, (50.0, -50.0), (0.0, 0.0)) == ((10.0, -5.0), 0, 2)
    assert limit(p, (math.nan, 1.0), (0.0, 0.0)) == ((0.0, 1.0), 0, 1)


def test_slave_holds_position_and_master_stops_reflecting_when_tripped() -> None:
    """0.5 s of healthy zero-delay traffic, 1 s of silence, then traffic again.

    As in a real receiver, the last good state is held through the silence,
    with its old arrival time: the watchdog must stop it being acted on.
    """
    master, slave = make_sides(Config(), "anfis-dob", 0)
    from_master = from_slave = None
    arrived = None
    events: dict[str, list[str]] = {"master": [], "slave": []}
    q_at_trip = None
    for k in range(2500):
        t = k * DT
        silent = 500 <= k < 1500
        tm = master.control(t, from_slave, arrived)
        ts = slave.control(t, from_master, arrived)
        master.advance()
        slave.advance()
        if not silent:
            from_master, from_slave, arrived = tm.msg, ts.msg, t
        for side, tick in (("master", tm), ("slave", ts)):
            if tick.event:
                events[side].append(tick.event)
        if ts.event and "tripped" in ts.event:
            q_at_trip = ts.msg.q
        if 900 <= k < 1500:  # well inside the safe state
            assert tm.log[FC : FC + 2] == (0.0, 0.0)  # master f_coupling: reflection off, not a stale force
            assert max(abs(ts.msg.dq[0]), abs(ts.msg.dq[1])) < 0.05  # the slave holds still
            assert np.allclose(ts.msg.q, q_at_trip, atol=0.02)
    assert events["slave"][0].startswith("watchdog tripped") and "holding position" in events["slave"][0]
    assert any("recovered" in e for e in events["slave"])
    assert any("force reflection off" in e for e in events["master"])
    assert slave.watchdog.trips == 1 and master.watchdog.trips == 1


def test_a_run_with_long_link_outages_trips_recovers_and_does_not_diverge() -> None:
    cfg = Config()
    outage = LinkParams(loss_model="gilbert_elliott", ge_p=0.0005, ge_r=0.002, ge_1_h=1.0, ge_1_k=0.0)
    cfg = replace(cfg, sim=replace(cfg.sim, duration=15.0), channel=replace(cfg.channel, m2s=outage, s2m=outage))
    m = compute(cfg, simulate(cfg, "anfis-dob", 2))
    assert not m["diverged"]
    s = m["safety"]["slave"]
    assert s["watchdog_trips"] >= 1 and 0.1 < s["watchdog_tripped_s"] < 14.0
    assert m["channel"]["m2s"]["dropped"]["loss"] > 1000


def test_a_tight_torque_limit_is_counted_and_the_run_stays_finite() -> None:
    cfg = Config()
    tight = replace(cfg.master.safety, tau_max=(15.0, 15.0))
    cfg = replace(cfg, sim=replace(cfg.sim, duration=3.0), master=replace(cfg.master, safety=tight))
    r = simulate(cfg, "anfis-dob", 1)
    assert r.safety["master"]["tau_clipped"] > 100
    assert np.all(np.abs(r.master["tau"]) <= 15.0 + 1e-12)
    assert np.all(np.isfinite(r.master["x"]))


def test_safety_config_errors_name_the_key() -> None:
    for bad, key in (({"slave": {"safety": {"watchdog_s": 0}}}, "slave.safety.watchdog_s"),
                     ({"master": {"safety": {"tau_max": [1.0, -1.0]}}}, "master.safety.tau_max")):  # fmt: skip
        try:
            from_dict(bad)
        except ConfigError as err:
            assert key in str(err)
        else:
            raise AssertionError(f"{bad} was accepted")
