"""The compiled core is the Python core: same source, same bits, and the compiled loop equals the stepped one."""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from common import jit
from common.config import from_dict
from common.net.link import LinkParams
from common.side.step import METRIC_COLUMNS
from common.sim.linkplan import _plan_per_packet, bucket_order, plan, stable_order
from common.sim.lockstep import simulate, simulate_lanes
from common.sim.metrics import compute
from common.sim.result import SimResult
from common.sim.stepwise import simulate_stepwise

ROOT = Path(__file__).resolve().parents[1]

# Every branch of the core at least once: all controllers below, water, grid rules, a
# sinusoidal disturbance, the Morison water, every channel impairment, a watchdog trip, a clipped torque,
# a divergent run, position-force with a viscous environment, wave variables under a chirp, and
# pd-damping with the spring-damper hand, tdpa against a wall, and a force-sensorless slave.
CASES = {
    "paper": {"sim": {"duration": 1.5}},
    "wet": {
        "sim": {"duration": 1.0, "plant_substeps": 2},
        "slave": {
            "water": {"enabled": True, "buoyancy": 0.3, "drag_linear": 1.0, "drag_quadratic": 2.0,
                      "current_velocity": [0.1, 0.0], "current_amplitude": [0.05, 0.0], "current_omega": 0.5,
                      "current_gm_sigma": 0.05, "current_gm_horizon_s": 60.0},
            "disturbance": {"constant": [1.0, 1.0], "amplitude": [0.5, 0.2], "omega": 3.0},
        },
        "anfis": {"centres": "grid", "grid_points": 2},
    },
    "morison": {
        "sim": {"duration": 1.0},
        "slave": {"water": {"enabled": True, "model": "morison", "current_velocity": [0.1, -0.05],
                            "current_gm_sigma": 0.05, "current_gm_horizon_s": 60.0}},
        "coupling": {"architecture": "position-force", "environment": "viscous"},
    },
    "lossy": {
        "sim": {"duration": 1.0},
        "channel": {
            "m2s": {"loss": 0.2, "duplicate": 0.1, "corrupt": 0.05, "order": "fifo",
                    "delay": {"model": "paretonormal"}},
            "s2m": {"loss_model": "gilbert_elliott", "ge_p": 0.05, "ge_r": 0.2, "rate": 100000.0,
                    "delay": {"model": "ou"}},
        },
    },
    "watchdog": {
        "sim": {"duration": 1.0},
        "channel": {"m2s": {"delay": {"model": "constant", "mean": 0.4}}},
        "slave": {"safety": {"tau_max": [20.0, 20.0]}},
    },
    "divergent": {"sim": {"duration": 3.0}, "impedance": {"K": [1e6, 1e6], "B": [0.01, 0.01]}},
    "position-force": {
        "sim": {"duration": 1.0},
        "coupling": {"architecture": "position-force", "environment": "viscous"},
        "channel": {"m2s": {"loss": 0.1}, "s2m": {"delay": {"model": "constant", "mean": 0.3}}},
    },
    "wave": {"sim": {"duration": 1.0}, "channel": {"m2s": {"duplicate": 0.1}},
             "coupling": {"architecture": "wave", "human": {"model": "chirp", "chirp_s": 0.5, "chirp_f1": 20.0}}},
    "pd-damping": {"sim": {"duration": 1.0}, "coupling": {"architecture": "pd-damping",
                                                          "human": {"model": "spring-damper"}}},
    "tdpa": {"sim": {"duration": 1.5}, "coupling": {"architecture": "tdpa", "environment": "wall",
                                                    "wall_point": [0.0, 1.75]},
             "channel": {"s2m": {"loss": 0.2}}},
    "sensorless": {"sim": {"duration": 1.0}, "coupling": {"architecture": "position-force",
                                                          "force_source": "estimated"}},
}  # fmt: skip
RUNS = [("paper", c) for c in ("anfis-dob", "anfis", "dob", "rbf", "pid", "nominal")] + [
    ("wet", "anfis-dob"), ("wet", "pid"), ("morison", "anfis-dob"), ("lossy", "anfis-dob"), ("watchdog", "dob"),
    ("divergent", "anfis-dob"), ("divergent", "pid"), ("position-force", "anfis-dob"), ("position-force", "pid"),
    ("wave", "anfis-dob"), ("pd-damping", "anfis-dob"), ("tdpa", "anfis-dob"), ("sensorless", "dob"),
]  # fmt: skip


def _run_all(sim=simulate, part: int = 0, parts: int = 1) -> dict[tuple[str, str], SimResult]:
    """Every run of RUNS, or the ``part``-th of ``parts`` interleaved shares of them."""
    return {(case, c): sim(from_dict(CASES[case]), c, seed=7) for case, c in RUNS[part::parts]}


def _assert_same(a: SimResult, b: SimResult, what: str) -> None:
    for name in a.__dataclass_fields__:
        x, y = getattr(a, name), getattr(b, name)
        if isinstance(x, dict) and isinstance(next(iter(x.values()), None), np.ndarray):
            assert x.keys() == y.keys(), (what, name)
            for k in x:
                assert np.array_equal(x[k], y[k], equal_nan=True), (what, name, k)
        elif isinstance(x, np.ndarray):
            assert np.array_equal(x, y, equal_nan=True), (what, name)
        else:
            assert x == y, (what, name, x, y)


def test_the_cases_reach_what_they_are_for() -> None:
    runs = _run_all()
    assert runs[("divergent", "anfis-dob")].diverged and runs[("divergent", "pid")].diverged
    assert runs[("watchdog", "dob")].safety["slave"]["watchdog_trips"] >= 1
    assert runs[("divergent", "pid")].safety["slave"]["tau_clipped"] > 0
    rej = runs[("lossy", "anfis-dob")].receivers["slave"]["rejected"]
    assert rej.get("bad_checksum", 0) > 0 and rej.get("duplicate", 0) > 0
    assert runs[("lossy", "anfis-dob")].channel["m2s"]["dropped"]["loss"] > 0


@pytest.mark.parametrize("case", ["watchdog", "lossy"])
def test_the_ring_of_sent_states_is_large_enough_and_its_size_matters(case: str, monkeypatch) -> None:
    """The loop keeps the sent states in a ring of ``ring_size`` rows: a ring as long as the run
    gives the same bits, and one a quarter the size (rows rewritten before their packets
    arrive) does not, so the comparisons above would catch a ring too small."""
    from common.sim import lanelinks

    cfg = from_dict(CASES[case])
    ref = simulate(cfg, "anfis-dob", seed=7)
    size = lanelinks.ring_size
    sizes = []
    monkeypatch.setattr(lanelinks, "ring_size", lambda d, n, dt: sizes.append(size(d, n, dt)) or 1 << n.bit_length())
    try:
        lanelinks.forget()  # the same seed's plans: the batch's ring would be kept from the run above
        _assert_same(simulate(cfg, "anfis-dob", seed=7), ref, f"{case}: a ring as long as the run")
        assert sizes[0] < len(ref.t)  # the ring is shorter than the run
        monkeypatch.setattr(lanelinks, "ring_size", lambda d, n, dt: size(d, n, dt) // 4)
        lanelinks.forget()
        small = simulate(cfg, "anfis-dob", seed=7)
    finally:
        lanelinks.forget()  # no odd ring left for the tests after this one
    assert not np.array_equal(small.slave["q"], ref.slave["q"])


@pytest.mark.slow
@pytest.mark.skipif(jit.python_mode(), reason="numba is off: nothing to compare against")
def test_compiled_kernels_are_bit_identical_to_the_same_source_run_as_python(tmp_path: Path) -> None:
    script = (
        "import pickle, sys; sys.path.insert(0, sys.argv[2]); from tests.test_kernels import _run_all; "
        "pickle.dump(_run_all(part=int(sys.argv[3]), parts=int(sys.argv[4])), open(sys.argv[1], 'wb'))"
    )
    env = {**os.environ, "TELEOP_JIT": "0"}
    parts = max(1, min(4, os.cpu_count() or 1))  # the Python runs take ~25 s in one process
    outs = [tmp_path / f"python-{i}.pkl" for i in range(parts)]
    procs = [subprocess.Popen([sys.executable, "-c", script, str(o), str(ROOT), str(i), str(parts)], env=env)
             for i, o in enumerate(outs)]  # fmt: skip
    assert [p.wait(timeout=600) for p in procs] == [0] * parts
    python: dict[tuple[str, str], SimResult] = {}
    for o in outs:
        with o.open("rb") as f:
            python.update(pickle.load(f))
    assert python.keys() == set(RUNS)
    compiled = _run_all()
    for key in RUNS:
        _assert_same(python[key], compiled[key], f"{key} python vs compiled")


def test_the_compiled_loop_equals_the_processes_parts_stepped_from_python() -> None:
    """Side handles + SimLink + real packets + Receiver, tick by tick, against the compiled loop."""
    stepped, looped = _run_all(simulate_stepwise), _run_all()
    for key in RUNS:
        _assert_same(stepped[key], looped[key], f"{key} stepwise vs compiled loop")


@pytest.mark.parametrize(
    "link",
    [
        LinkParams(),
        LinkParams(order="fifo"),
        LinkParams(delay=from_dict({"channel": {"m2s": {"delay": {"model": "uniform", "low": 0.01, "high": 0.3}}}})
                   .channel.m2s.delay),
        LinkParams(delay=from_dict({"channel": {"m2s": {"delay": {"model": "constant", "mean": 0.05}}}})
                   .channel.m2s.delay, order="fifo"),
    ],
)  # fmt: skip
def test_vectorized_fates_are_the_per_packet_ones(link: LinkParams) -> None:
    n, dt = 5000, 1e-3
    fast = plan(link, np.random.default_rng(3), n, dt)
    slow = _plan_per_packet(link, np.random.default_rng(3), n, np.arange(n) * dt, None)
    for a, b, name in zip(fast, slow, fast._fields):
        assert a.dtype == b.dtype and np.array_equal(a, b, equal_nan=True), name


def test_the_deliveries_order_is_numpys_stable_argsort() -> None:
    """Nearly sorted due times (with ties, a wide spread, or even shuffled) by the bucket sort;
    a NaN, a spread of far more ticks than packets, or many packets due within one tick in
    reverse order by numpy: numpy's stable argsort either way."""
    rng = np.random.default_rng(4)
    dt = 1e-3
    now = np.arange(20_000) * dt
    near = now + np.abs(rng.normal(0.1, 0.01, now.size))
    ties = np.round(near, 3)  # many equal due times: the sort must keep their send order
    wide = now + rng.uniform(0.01, 0.3, now.size)
    shuffled, nan, sparse = rng.permutation(near), near.copy(), now * 1000.0
    nan[500] = np.nan
    crowded = np.linspace(0.5 * dt, 0.0, now.size)  # one tick's bucket, reversed: n^2 / 2 moves
    cases = ((near, True), (ties, True), (wide, True), (now, True), (shuffled, True), (nan, False), (sparse, False),
             (crowded, False))  # fmt: skip
    for due, _ in (*cases, (np.zeros(0), True)):
        order, ordered = stable_order(due, dt)
        assert np.array_equal(order, np.argsort(due, kind="stable")) and order.dtype == np.int64
        assert np.array_equal(ordered, due[order], equal_nan=True)
    if not jit.python_mode():  # which path each took
        for i, (due, fast) in enumerate(cases):
            assert (bucket_order(due, dt) is not None) == fast, i


def test_a_queue_limit_the_vectorized_draw_would_break_falls_back_to_per_packet() -> None:
    link = LinkParams(limit=50)  # 0.1 s delays at 1 kHz: ~100 packets in flight, the limit bites
    p = plan(link, np.random.default_rng(3), 3000, 1e-3)
    assert np.count_nonzero(p.dropped == 2) > 0  # queue_full


def test_the_cache_is_keyed_on_the_whole_core(tmp_path: Path) -> None:
    """numba keys a cached function on its own file; an edit to a file it inlines must start a new cache."""
    assert jit.source_hash() in str(jit.cache_dir())
    for p in (ROOT / "common").rglob("*.py"):
        (tmp_path / p.relative_to(ROOT / "common")).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / p.relative_to(ROOT / "common")).write_bytes(p.read_bytes())
    before = jit.source_hash(tmp_path)
    assert before == jit.source_hash()
    runtime = tmp_path / "runtime" / "clock.py"  # the process runtime holds no kernel: not in the key
    runtime.write_text(runtime.read_text() + "\n# an edit\n")
    assert jit.source_hash(tmp_path) == before
    arm = tmp_path / "model" / "arm.py"
    arm.write_text(arm.read_text() + "\n# an edit\n")
    assert jit.source_hash(tmp_path) != before


def test_runs_in_lanes_are_bit_identical_to_runs_alone() -> None:
    """simulate_lanes steps LANES runs together (their plants in SIMD lanes); each run must come
    out as it does alone: in full batches and a partial one, with runs that diverge at different
    ticks, and on a wet plant (whose advance is not vectorized)."""
    for case, controller, seeds in (("paper", "anfis-dob", list(range(1, 11))), ("divergent", "pid", [1, 2, 3]),
                                    ("wet", "pid", [1, 2])):  # fmt: skip
        cfg = from_dict(CASES[case])
        together = simulate_lanes(cfg, controller, seeds)
        assert [r.seed for r in together] == seeds
        for r in together:
            _assert_same(simulate(cfg, controller, r.seed), r, f"{case} seed {r.seed} in lanes vs alone")
    steps = {r.steps for r in simulate_lanes(from_dict(CASES["divergent"]), "pid", [1, 2, 3])}
    assert len(steps) == 3  # the lanes really stopped at different ticks


def test_a_run_without_its_trace_has_the_same_metric_columns_and_metrics() -> None:
    """``simulate_lanes(trace=False)`` (a sweep's runs) keeps only METRIC_COLUMNS of each side's
    log: those are the full run's, bit for bit, everything else in the result too, and
    ``compute`` needs nothing else (every case: each architecture, the chirp's transparency,
    water, a watchdog trip, divergent lanes)."""
    full = _run_all()
    names = {name for name, _ in METRIC_COLUMNS} | {"xd", "dxd"}
    for (case, controller), a in full.items():
        cfg = from_dict(CASES[case])
        (b,) = simulate_lanes(cfg, controller, [7], trace=False)
        for side in ("master", "slave"):
            assert set(getattr(b, side)) == names and set(getattr(a, side)) > names, (case, controller, side)
            for k in names:
                assert np.array_equal(getattr(a, side)[k], getattr(b, side)[k], equal_nan=True), (case, side, k)
        for name in a.__dataclass_fields__:
            if name not in ("master", "slave"):
                x, y = getattr(a, name), getattr(b, name)
                assert np.array_equal(x, y, equal_nan=True) if isinstance(x, np.ndarray) else x == y, (case, name)
        assert compute(cfg, a) == compute(cfg, b), (case, controller)
    assert any("transparency" in compute(from_dict(CASES[c]), r) for (c, _), r in full.items())
    cfg = from_dict(CASES["divergent"])
    lanes = simulate_lanes(cfg, "pid", [1, 2, 3], trace=False)
    assert len({r.steps for r in lanes}) == 3
    for r in lanes:
        assert compute(cfg, r) == compute(cfg, simulate(cfg, "pid", r.seed))


@pytest.mark.parametrize("case,controller", [("paper", "anfis-dob"), ("paper", "rbf"), ("wave", "anfis-dob"),
                                             ("tdpa", "anfis-dob"), ("sensorless", "dob")])  # fmt: skip
def test_one_step_call_is_the_two_call_path(case: str, controller: str) -> None:
    """``Side.step`` (the processes' one compiled call a tick, its packet written in place) against
    ``Side.control`` + ``advance`` + ``divergence`` with Python values: the same rows, packets and
    states, bit for bit, through a watchdog trip (nothing from the other side for 300 ticks) and back."""
    from common.build import make_sides
    from common.net.codec import encode, fields
    from common.side.step import LOG_WIDTH, ROW_WIDTH

    cfg = from_dict(CASES[case])
    vmax, emax, dt, lag = cfg.sim.max_joint_speed, cfg.sim.max_task_error, cfg.sim.dt, 40
    one, two = make_sides(cfg, controller, 5), make_sides(cfg, controller, 5)
    sent_one: list[list[bytes]] = [[], []]
    sent_two: list[list] = [[], []]
    events = []
    row = np.empty(ROW_WIDTH)
    for k in range(700):
        t = k * dt
        for i in (0, 1):
            j, fresh = k - lag, not 300 <= k < 600
            a, b = one[i], two[i]
            newest = (fields(sent_one[1 - i][j]), t - 0.001) if j >= 0 and fresh else None
            event, code = a.step(t, newest, row, vmax, emax)
            packet = a.packet.seal(a.seq(t))
            tick = b.control(t, sent_two[1 - i][j] if j >= 0 and fresh else None, t - 0.001)
            b.advance()
            assert np.array_equal(row[:LOG_WIDTH], np.array(tick.log), equal_nan=True), (k, i)
            assert tuple(row[LOG_WIDTH:]) == (*tick.xd, *tick.dxd), (k, i)
            assert packet == encode(tick.msg), (k, i)
            assert np.array_equal(a.st.s, b.st.s, equal_nan=True), (k, i)
            assert a.event_text(event) == tick.event, (k, i)
            assert (code != 0) == (b.divergence(tick.msg.x, tick.xd, vmax, emax) is not None), (k, i)
            events += [tick.event] if tick.event else []
            sent_one[i].append(packet)
            sent_two[i].append(tick.msg)
    assert any("tripped" in e for e in events) and any("recovered" in e for e in events)
