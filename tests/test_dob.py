"""The disturbance observer recovers known disturbances under a perfect nominal model."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.config import Config
from common.control.controller import ImpedanceController
from common.control.dob import Biquad
from common.coupling.scenario import DesiredPath, PathParams
from common.model.arm import ArmParams
from common.model.plant import DisturbanceParams, Plant

DT = 1e-3


def _closed_loop(dist: DisturbanceParams, seconds: float, nominal: ArmParams | None = None, hold_every: int = 0):
    """Run the 'dob' controller on one arm tracking a circle; return t, d_hat, d."""
    cfg = Config()
    arm = ArmParams()
    plant = Plant(arm, dist)
    ctrl = ImpedanceController("dob", nominal or arm, cfg.controller_params("dob"), DT)
    q0 = (math.pi / 3, math.pi / 3)
    path = DesiredPath(PathParams(), plant.terms(q0, (0.0, 0.0)).x)
    y = (*q0, 0.0, 0.0)
    ts, est, true = [], [], []
    for k in range(int(seconds / DT)):
        t = k * DT
        q, dq = (y[0], y[1]), (y[2], y[3])
        xd, dxd, ddxd = path(t)
        out = ctrl.update(q, dq, xd, dxd, ddxd, (0.0, 0.0), (q[0], q[1], 0.0, 0.0))
        u = plant.generalized_force(t, plant.terms(q, dq), out.tau, (0.0, 0.0))
        ts.append(t)
        est.append(out.d_hat)
        true.append(plant.disturbance(t))
        y = plant.step(t, y, u, DT)
        if hold_every and k % hold_every == hold_every - 1:  # a real-time overrun: 3 periods, torque held
            for i in range(3):
                y = plant.step(t + (i + 1) * DT, y, u, DT)
            ctrl.hold(3)
    return np.array(ts), np.array(est), np.array(true)


@pytest.mark.slow
def test_constant_disturbance_is_recovered() -> None:
    t, est, true = _closed_loop(DisturbanceParams(constant=(1.0, -0.5)), 2.0)
    late = t > 0.2
    assert np.max(np.abs(est[late] - true[late])) < 1e-3


def test_estimate_stays_right_across_missed_periods() -> None:
    """Overruns hold the torque for several periods; the DOB must span them, not assume one dt."""
    t, est, true = _closed_loop(DisturbanceParams(constant=(1.0, -0.5)), 2.0, hold_every=50)
    assert np.max(np.abs(est[t > 0.2] - true[t > 0.2])) < 5e-3


def test_slow_sinusoidal_disturbance_is_tracked() -> None:
    dist = DisturbanceParams(constant=(0.2, 0.0), amplitude=(0.8, 0.5), omega=2 * math.pi * 0.5)
    t, est, true = _closed_loop(dist, 4.0)
    late = t > 0.5
    err = np.max(np.abs(est[late] - true[late]))
    # Q's bandwidth is ~1/(6 ms): at 3.1 rad/s the phase lag alone is ~0.02 rad, 0.02 N m here.
    assert err < 0.03, err
    assert np.ptp(est[late, 0]) > 1.5  # it follows the sinusoid, not its mean


def test_model_error_is_part_of_the_lumped_estimate() -> None:
    """With a 20 % lighter nominal model, d_hat must differ from d: it also carries the model error."""
    t, est, true = _closed_loop(DisturbanceParams(constant=(1.0, 1.0)), 1.0, ArmParams(m1=0.8, m2=0.8))
    assert np.max(np.abs(est[t > 0.2] - true[t > 0.2])) > 0.1


@pytest.mark.parametrize("method", ["bilinear", "zoh", "foh", "backward_diff"])
def test_q_filters_have_unit_dc_gain(method: str) -> None:
    for taus in ((0.005, 0.001), (0.003, 0.002)):
        f = Biquad(taus, DT, method)
        y = 0.0
        for _ in range(2000):
            y = f(1.0)
        assert y == pytest.approx(1.0, abs=1e-9)
