"""The ocean current's bounded Gauss-Markov part: its statistics, its bound, and one current for every process."""

from __future__ import annotations

import numpy as np
import pytest

from common.config import ConfigError, from_dict
from common.model.arm import ArmParams
from common.model.plant import GM_RATE, DisturbanceParams, WaterParams, current, gauss_markov, plant_params
from common.sim.lockstep import simulate

GM = {"enabled": True, "current_gm_mu": 0.5, "current_gm_sigma": 0.05, "current_gm_bound": 1.0}


def test_the_process_has_the_ou_statistics_of_its_parameters() -> None:
    v = gauss_markov(WaterParams(**GM))
    assert v.shape == (36001, 2) and not np.any(v[0])
    # Stationary std sigma / sqrt(2 mu) = 0.05 m/s; correlation exp(-mu tau) at lag tau.
    assert np.std(v[1000:], axis=0) == pytest.approx([0.05, 0.05], rel=0.1)
    lag = int(2.0 * GM_RATE)  # 2 s
    for j in range(2):
        x = v[1000:, j] - v[1000:, j].mean()
        rho = float(np.dot(x[:-lag], x[lag:]) / np.dot(x, x))
        assert rho == pytest.approx(np.exp(-0.5 * 2.0), abs=0.05)


def test_the_bound_holds_and_the_seed_decides() -> None:
    tight = gauss_markov(WaterParams(**{**GM, "current_gm_bound": 0.03}))
    assert np.abs(tight).max() == pytest.approx(0.03)  # reached and never passed
    assert np.array_equal(gauss_markov(WaterParams(**GM)), gauss_markov(WaterParams(**GM)))
    assert not np.array_equal(gauss_markov(WaterParams(**GM)), gauss_markov(WaterParams(**GM, current_seed=2)))
    assert not np.any(gauss_markov(WaterParams(enabled=True)))  # sigma 0: off


def test_the_current_is_the_mean_plus_the_interpolated_process() -> None:
    w = WaterParams(**GM, current_velocity=(0.1, -0.2))
    pk = plant_params(ArmParams(), DisturbanceParams(), w, 1)
    v = gauss_markov(w)
    for k in (0, 1, 17, 35999):
        assert current(pk, k / GM_RATE) == pytest.approx((0.1 + v[k, 0], -0.2 + v[k, 1]), abs=1e-15)
    mid = current(pk, 17.25 / GM_RATE)
    assert mid[0] == pytest.approx(0.1 + 0.75 * v[17, 0] + 0.25 * v[18, 0], abs=1e-15)
    assert current(pk, 3600.0 + 0.5 / GM_RATE) == pytest.approx(current(pk, 0.5 / GM_RATE), abs=1e-15)  # repeats


def test_a_run_in_a_gauss_markov_current_feels_it() -> None:
    wet = {"enabled": True, "drag_linear": 2.0, "drag_quadratic": 5.0}
    calm = simulate(from_dict({"sim": {"duration": 3.0}, "slave": {"water": wet}}), "anfis-dob", seed=1)
    flow = simulate(from_dict({"sim": {"duration": 3.0}, "slave": {"water": {**wet, **GM}}}), "anfis-dob", seed=1)
    assert not flow.diverged and not np.array_equal(calm.slave["x"], flow.slave["x"])
    assert np.array_equal(calm.master["x"][:50], flow.master["x"][:50])  # only the slave is in the water


@pytest.mark.parametrize("key,value,match", [
    ("current_gm_sigma", -0.1, r"slave\.water\.current_gm_sigma: must be >= 0"),
    ("current_gm_horizon_s", 0.5, r"slave\.water\.current_gm_horizon_s: must be in \[1, 86400\] s"),
])  # fmt: skip
def test_bad_current_config_names_the_key(key: str, value: float, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        from_dict({"slave": {"water": {key: value}}})
