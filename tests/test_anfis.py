"""The ANFIS adaptive law lowers the impedance error under the default mass mismatch."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from common.config import Config
from common.control.fuzzy import AdaptiveBasis, AdaptiveParams
from common.control.impedance import ImpedanceParams
from common.sim.lockstep import simulate
from common.sim.metrics import compute


def _slave_error(cfg: Config, controller: str) -> float:
    return compute(cfg, simulate(cfg, controller, seed=1))["slave_impedance_rmse_m"]


@pytest.fixture(scope="module")
def short() -> Config:
    c = Config()
    return replace(c, sim=replace(c.sim, duration=10.0))


def test_anfis_at_the_papers_gamma_lowers_the_error(short: Config) -> None:
    assert short.slave.nominal != short.slave.arm  # the default really has a model mismatch
    assert _slave_error(short, "anfis") < _slave_error(short, "nominal")


def test_anfis_at_a_larger_gamma_lowers_it_clearly(short: Config) -> None:
    cfg = replace(short, anfis=replace(short.anfis, gamma=50.0))
    base, anfis = _slave_error(cfg, "nominal"), _slave_error(cfg, "anfis")
    assert anfis < 0.95 * base, (anfis, base)


def test_clustering_grows_rules_up_to_the_cap() -> None:
    net = AdaptiveBasis(AdaptiveParams(radius=0.1, max_rules=5), ImpedanceParams(), 1e-3, normalized=True)
    for i in range(20):
        net.output((0.2 * i, 0.0, 0.0, 0.0))
    assert len(net.centres) == 5


def test_normalized_strengths_sum_to_one_and_rbf_does_not() -> None:
    p = AdaptiveParams(centres="grid", grid_points=2)
    z = (0.9, 1.1, 0.1, -0.2)
    anfis = AdaptiveBasis(p, ImpedanceParams(), 1e-3, normalized=True)
    rbf = AdaptiveBasis(p, ImpedanceParams(), 1e-3, normalized=False)
    for net in (anfis, rbf):
        net.w[:, 0] = 1.0  # output = sum of strengths on the x axis
        net.w[:, 1] = 0.0
    assert len(anfis.centres) == 16
    assert anfis.output(z)[0] == pytest.approx(1.0)
    assert rbf.output(z)[0] != pytest.approx(1.0)


def test_adaptive_law_moves_weights_along_phi_times_e_p_b() -> None:
    imp = ImpedanceParams()
    net = AdaptiveBasis(AdaptiveParams(gamma=1.0, nu=0.0), imp, 1e-3, normalized=True)
    net.output((1.0, 1.0, 0.0, 0.0))
    net.adapt((0.01, 0.0), (0.0, 0.0))
    a, bm = imp.state_matrices()
    from scipy.linalg import solve_continuous_lyapunov

    p = solve_continuous_lyapunov(a.T, -10.0 * np.eye(4))
    expected = 1e-3 * (np.array([0.01, 0, 0, 0]) @ p @ bm)
    assert np.allclose(net.w[0], expected)
