"""The core's branch-free sin/cos and exp (common.model.polymath) against libm, and the plant's SIMD lanes."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from common import jit
from common.control.fuzzy import memberships
from common.model.arm import ArmParams, trig
from common.model.integrate import combine
from common.model.plant import (
    DisturbanceParams,
    WaterParams,
    plant_params,
    plant_step,
    plant_step_lanes,
    rk4_dry,
    rk4_general,
)
from common.model.polymath import EXP_HI, EXP_LO, exp, sincos

ROOT = Path(__file__).resolve().parents[1]


def _ulps(got: float, ref: float) -> float:
    return abs(got - ref) / float(np.spacing(abs(ref))) if ref != 0.0 else abs(got)


@pytest.mark.parametrize("lim", [math.pi, 100.0, 1e5])
def test_sincos_is_within_two_ulp_of_libm(lim: float) -> None:
    xs = np.random.default_rng(1).uniform(-lim, lim, 20_000)
    xs = np.concatenate([xs, np.arange(-8, 9) * math.pi / 4, [0.0, -0.0, 1e-300, 5e-324]])
    worst = max(max(_ulps(s, math.sin(x)), _ulps(c, math.cos(x))) for x in xs for s, c in [sincos(float(x))])
    assert worst <= 2.0


def test_sincos_of_nan_and_inf_is_nan_and_of_zero_exact() -> None:
    for x in (math.nan, math.inf, -math.inf):
        assert all(math.isnan(v) for v in sincos(x))
    assert sincos(0.0) == (0.0, 1.0)


def test_the_general_rk4_gives_the_dry_one_bits_on_a_dry_plant() -> None:
    """Two tableaux, one for dry plants (branch-free, vectorized) and one for wet: they must agree."""
    pk = plant_params(ArmParams(), DisturbanceParams(), WaterParams(), 1)
    rng = np.random.default_rng(2)
    for _ in range(200):
        y = tuple(float(v) for v in rng.uniform(-3, 3, 4))
        u = tuple(float(v) for v in rng.uniform(-20, 20, 2))
        sc = trig((y[0], y[1]))
        assert rk4_general(pk, 0.3, y, sc, u, 1e-3) == rk4_dry(pk.dyn, y, sc, u, 1e-3)


WET = WaterParams(enabled=True, drag_linear=1.0, current_velocity=(0.1, 0.0))  # floats: the types a config gives


@pytest.mark.slow
@pytest.mark.parametrize("water", [WaterParams(), WET])
@pytest.mark.parametrize("substeps", [1, 3])
def test_plant_lanes_give_each_run_the_bits_of_its_own_step(water: WaterParams, substeps: int) -> None:
    pk = plant_params(ArmParams(), DisturbanceParams(), water, substeps)
    rng = np.random.default_rng(3)
    b = 11  # a full 8-wide vector and a remainder
    ys, us = rng.uniform(-2, 2, (4, b)), rng.uniform(-5, 5, (2, b))
    live = np.ones(b, dtype=np.bool_)
    ref = ys.copy()
    for _ in range(50):
        for i in range(b):
            ref[:, i] = plant_step(pk, 0.1, tuple(ref[:, i]), tuple(us[:, i]), 1e-3)
        plant_step_lanes(pk, 0.1, ys, us, live, 1e-3, b)
    assert np.array_equal(ys, ref)


@pytest.mark.slow
@pytest.mark.skipif(jit.python_mode(), reason="numba is off: nothing is vectorized")
def test_the_dry_plant_lanes_are_vectorized() -> None:
    """The point of the lanes: LLVM turned the loop over runs into packed SIMD arithmetic."""
    import numba

    pk = plant_params(ArmParams(), DisturbanceParams(), WaterParams(), 1)
    ys, us, live = np.zeros((4, 8)), np.zeros((2, 8)), np.ones(8, dtype=np.bool_)
    fresh = numba.njit(error_model="numpy", _nrt=False)(plant_step_lanes.py_func)  # not from the cache
    fresh(pk, 0.0, ys, us, live, 1e-3, 8)
    llvm = fresh.inspect_llvm(fresh.signatures[0])
    assert "x double>" in llvm and "fdiv <" in llvm  # packed doubles, and packed divisions


@pytest.mark.skipif(jit.python_mode(), reason="numba is off: nothing is vectorized")
def test_the_slp_vectorizer_packs_the_same_operation_on_neighbouring_scalars() -> None:
    """``common.jit`` switches on LLVM's SLP vectorizer (numba's default is off): straight-line
    code doing the same on each component of a state (no loop for the loop vectorizer) comes
    out packed (measured: 5-7 % off the offline loop)."""
    import numba
    from numba.core import config

    def packed() -> bool:
        fresh = numba.njit(_nrt=False)(combine.py_func)  # RK4's update of the 4 states; not from the cache
        fresh(*[(0.1, 0.2, 0.3, 0.4)] * 5, 1e-3)
        return "x double>" in fresh.inspect_llvm(fresh.signatures[0])

    assert packed()
    try:  # and it is the SLP vectorizer that packs it (numba re-reads its config from the environment)
        os.environ["NUMBA_SLP_VECTORIZE"], config.SLP_VECTORIZE = "0", 0
        assert not packed()
    finally:
        os.environ["NUMBA_SLP_VECTORIZE"], config.SLP_VECTORIZE = "1", 1


def _exp_sample() -> np.ndarray:
    rng = np.random.default_rng(4)
    return np.concatenate([rng.uniform(-745.2, 709.8, 20_000), rng.uniform(-40.0, 0.0, 20_000),
                           rng.uniform(-1e-3, 1e-3, 2_000), np.arange(-1075, 1025) * math.log(2.0),
                           [0.0, -0.0, 1e-300, -5e-324, EXP_HI, EXP_LO, -708.4, -708.39]])  # fmt: skip


def test_exp_is_within_one_ulp_of_libm_and_rounds_subnormals_as_libm_nearly_does() -> None:
    xs = _exp_sample()
    got = np.array([exp(float(x)) for x in xs])
    ref = np.array([math.exp(float(x)) for x in xs])
    normal = ref >= np.finfo(float).tiny
    assert np.max(np.abs(got[normal] - ref[normal]) / np.spacing(ref[normal])) <= 1.0
    assert np.max(np.abs(got[~normal] - ref[~normal])) <= 5e-324  # one unit of the subnormal grid


def test_exp_at_its_edges() -> None:
    assert exp(0.0) == exp(-0.0) == 1.0
    assert math.isnan(exp(math.nan))
    assert exp(math.inf) == math.inf and exp(710.0) == math.inf
    assert exp(-math.inf) == 0.0 and exp(-746.0) == 0.0
    assert math.isfinite(exp(EXP_HI)) and exp(EXP_LO) > 0.0


@pytest.mark.skipif(jit.python_mode(), reason="numba is off: nothing to compare against")
def test_exp_compiled_vectorized_and_as_python_gives_the_same_bits(tmp_path: Path) -> None:
    xs = _exp_sample()
    out = tmp_path / "exp.npy"
    script = ("import sys, numpy as np; sys.path.insert(0, sys.argv[2]); from common.model.polymath import exp; "
              "from tests.test_polymath import _exp_sample; "
              "np.save(sys.argv[1], np.array([exp(float(x)) for x in _exp_sample()]))")  # fmt: skip
    env = {**os.environ, "TELEOP_JIT": "0"}
    subprocess.run([sys.executable, "-c", script, str(out), str(ROOT)], check=True, env=env, timeout=300)
    python = np.load(out)
    scalar = np.array([exp(float(x)) for x in xs])
    assert np.array_equal(python.view(np.int64), scalar.view(np.int64))
    # The rules' vectorized loop: exp(-|z - a|^2) with z = 0 and a = (u, 0, 0, 0) is exp(-u * u).
    u = np.sqrt(-xs[xs <= 0.0])
    n = len(u) - 3  # not a whole number of vectors: the padding is computed, and not compared
    cen, h = np.zeros((4, len(u) + 4)), np.zeros(len(u) + 4)
    cen[0, : len(u)] = u
    dmin = memberships(cen, h, (0.0, 0.0, 0.0, 0.0), n, 1.0)
    want = np.array([exp(-(v * v)) for v in u[:n]])
    assert np.array_equal(h[:n].view(np.int64), want.view(np.int64))
    assert dmin == np.min(u[:n] * u[:n])


@pytest.mark.parametrize("n", range(14))
def test_memberships_return_the_least_distance_of_the_rules_in_use(n: int) -> None:
    """The least |z - a_i|^2 over the first n rules (four running minima, then their least),
    wherever it is, with a NaN distance (never the least) and the rules beyond n nearest of all."""
    rng = np.random.default_rng(n)
    for at in range(max(n, 1)):
        cen = rng.uniform(1.0, 2.0, (4, 16))
        cen[:, n:] = 0.0  # not in use: must not count
        if n:
            cen[:, at] = 0.5
            cen[0, (at + 1) % n] = math.nan
        got = memberships(cen, np.zeros(16), (0.0, 0.0, 0.0, 0.0), n, 1.0)
        a, b, c, d = cen[:, :n]
        dist = a * a + b * b + c * c + d * d
        dist = dist[~np.isnan(dist)]
        assert got == (dist.min() if len(dist) else math.inf)
    if n > 1:  # nothing finite and below inf: inf, as one running minimum gives
        cen = np.full((4, 16), math.inf)
        cen[1, : n // 2] = math.nan
        assert memberships(cen, np.zeros(16), (0.0, 0.0, 0.0, 0.0), n, 1.0) == math.inf
