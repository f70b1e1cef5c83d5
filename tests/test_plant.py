"""The underwater plant option and the target-impedance integrator."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.control.impedance import IdealResponse, ImpedanceParams, ideal_error_trajectory
from common.model import arm
from common.model.arm import ArmParams
from common.model.plant import DisturbanceParams, Plant, WaterParams

P = ArmParams()
PK = P.k
Y0 = (math.pi / 3, math.pi / 3, 1.0, -0.5)


def _coast(plant: Plant, seconds: float, y=Y0):
    """Free motion with gravity compensated by the dry model, nothing else acting."""
    dt = 1e-3
    for k in range(int(seconds / dt)):
        q = (y[0], y[1])
        g = arm.gravity(plant.k.dyn, q)
        y = plant.step(k * dt, y, g, dt)
    return y


def _ke(y) -> float:
    return arm.kinetic_energy(PK, (y[0], y[1]), (y[2], y[3]))


def test_drag_dissipates_energy_and_dry_arm_keeps_it() -> None:
    dry = _coast(Plant(P), 2.0)
    wet = _coast(Plant(P, water=WaterParams(enabled=True, drag_linear=2.0, drag_quadratic=5.0)), 2.0)
    assert _ke(dry) == pytest.approx(_ke(Y0), rel=0.05)  # ZOH gravity compensation: close, not exact
    assert _ke(wet) < 0.2 * _ke(Y0)


def test_buoyancy_reduces_the_gravity_load() -> None:
    plant = Plant(P, water=WaterParams(enabled=True, buoyancy=0.4))
    q = (0.3, 0.5)
    assert np.allclose(arm.gravity(plant.k.dyn, q), 0.6 * np.array(arm.gravity(PK, q)))


def test_a_current_pushes_a_resting_arm_along_it() -> None:
    water = WaterParams(enabled=True, drag_linear=5.0, current_velocity=(0.5, 0.0))
    plant = Plant(P, water=water)
    q = (math.pi / 3, math.pi / 3)
    tau_h = plant.hydro_torque(0.0, q, (0.0, 0.0))
    # joint torque of a +x force at the end effector and elbow: J^T [f, 0]
    j = arm.jacobian(PK, q)
    assert np.sign(tau_h[0]) == np.sign(j[0]) and np.sign(tau_h[1]) == np.sign(j[1])
    assert plant.hydro_torque(0.0, q, (0.0, 0.0)) != (0.0, 0.0)


def test_disturbance_sinusoid() -> None:
    plant = Plant(P, DisturbanceParams(constant=(1.0, 0.0), amplitude=(0.5, 0.5), omega=2.0))
    assert plant.disturbance(math.pi / 4) == pytest.approx((1.5, 0.5))


def test_ideal_response_settles_at_f_over_k_and_matches_the_ode() -> None:
    imp = ImpedanceParams(H=(1.0, 2.0), B=(10.0, 12.0), K=(100.0, 50.0))
    f = np.tile([5.0, -3.0], (5000, 1))
    e = ideal_error_trajectory(imp, 1e-3, (0.0, 0.0), (0.0, 0.0), f)
    assert e[-1] == pytest.approx([0.05, -0.06], abs=1e-6)
    # one step against a fine RK4 integration of H e'' + B e' + K e = f
    r = IdealResponse(imp, 0.01, (0.01, 0.0), (0.1, 0.0))
    r.step((5.0, 0.0))
    x, v = 0.01, 0.1
    h = 1e-5
    for _ in range(1000):
        a = (5.0 - 10.0 * v - 100.0 * x) / 1.0
        x, v = x + h * v + 0.5 * h * h * a, v + h * a
    assert r.e[0] == pytest.approx(x, abs=1e-7)
    assert r.de[0] == pytest.approx(v, abs=1e-5)
