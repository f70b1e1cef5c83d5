"""The Morison per-link model: drag, added mass and buoyancy checked against independent
line integrals over the link geometry, and energy conservation of the wet arm."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad

from common.config import ConfigError, from_dict
from common.model.arm import ArmParams, kinetic_energy, potential_energy
from common.model.hydro import MorisonParams, added_mass, buoyancy_potential, morison_torque, strip_drag
from common.model.plant import DisturbanceParams, Plant, WaterParams
from common.sim.lockstep import simulate
from common.sim.metrics import compute

ARM = ArmParams(l1=1.0, l2=0.8)
RNG = np.random.default_rng(3)


def _points(q: np.ndarray, dq: np.ndarray, link: int, s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position, velocity Jacobian (2, 2) and unit normal of the point s [m] along ``link``."""
    l1 = ARM.l1
    q12 = q[0] + q[1]
    if link == 1:
        n = np.array([-math.sin(q[0]), math.cos(q[0])])
        return s * np.array([math.cos(q[0]), math.sin(q[0])]), np.column_stack([s * n, [0.0, 0.0]]), n
    n = np.array([-math.sin(q12), math.cos(q12)])
    n1 = np.array([-math.sin(q[0]), math.cos(q[0])])
    x = l1 * np.array([math.cos(q[0]), math.sin(q[0])]) + s * np.array([math.cos(q12), math.sin(q12)])
    return x, np.column_stack([l1 * n1 + s * n, s * n]), n


def _brute_force(mp: MorisonParams, q: np.ndarray, dq: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Generalized drag force and added inertia by numerical line integrals of point velocities."""
    tau, ma = np.zeros(2), np.zeros((2, 2))
    for i, length in ((1, ARM.l1), (2, ARM.l2)):
        k = 0.5 * mp.rho * mp.drag_coefficient[i - 1] * mp.diameter[i - 1]
        m_a = mp.rho * mp.added_mass_coefficient[i - 1] * math.pi * mp.diameter[i - 1] ** 2 / 4

        def f(s: float, j: int, i: int = i, k: float = k) -> float:
            _, jp, n = _points(q, dq, i, s)
            w = n @ (jp @ dq - u)
            return float(-k * abs(w) * w * (n @ jp)[j])

        def a(s: float, r: int, c: int, i: int = i, m_a: float = m_a) -> float:
            _, jp, n = _points(q, dq, i, s)
            row = n @ jp
            return float(m_a * row[r] * row[c])

        for j in range(2):
            tau[j] += quad(f, 0.0, length, args=(j,), epsabs=1e-13, limit=200)[0]
            for c in range(2):
                ma[j, c] += quad(a, 0.0, length, args=(j, c))[0]
    return tau, ma


def test_strip_drag_is_the_exact_integral_also_across_a_sign_change() -> None:
    cases = [(0.3, -1.0, 1.0), (-0.2, 0.7, 0.8), (0.5, 0.0, 1.0), (0.0, 2.0, 1.0), (1e-9, -3.0, 0.5)]
    for alpha, beta, length in cases:
        kink = [-alpha / beta] if beta and 0 < -alpha / beta < length else None

        def f(s: float, n: int, alpha: float = alpha, beta: float = beta) -> float:
            return abs(alpha + beta * s) * (alpha + beta * s) * s**n

        i0, i1 = (quad(f, 0.0, length, args=(n,), points=kink, epsabs=1e-15)[0] for n in (0, 1))
        assert strip_drag(alpha, beta, length) == pytest.approx((i0, i1), abs=1e-13)


def test_drag_and_added_mass_equal_line_integrals_over_the_links() -> None:
    mp = MorisonParams(diameter=(0.05, 0.03), drag_coefficient=(1.1, 1.3), added_mass_coefficient=(1.0, 0.8))
    no_buoyancy_no_added = MorisonParams(rho=mp.rho, diameter=mp.diameter, drag_coefficient=mp.drag_coefficient,
                                         added_mass_coefficient=(0.0, 0.0))  # fmt: skip
    for _ in range(6):
        q, dq, u = RNG.uniform(-3, 3, 2), RNG.uniform(-2, 2, 2), RNG.uniform(-0.5, 0.5, 2)
        tau_ref, ma_ref = _brute_force(mp, q, dq, u)
        mk = no_buoyancy_no_added.k(ARM.k)
        state = (ARM.k, tuple(q), tuple(dq), tuple(u))
        tau = np.subtract(morison_torque(mk, *state), morison_torque(mk._replace(drag=(0.0, 0.0)), *state))
        assert tau == pytest.approx(tau_ref, abs=1e-9)
        assert np.reshape(added_mass(mp.k(ARM.k), ARM.k, tuple(q)), (2, 2)) == pytest.approx(ma_ref, abs=1e-12)


def test_drag_only_takes_energy_in_still_water() -> None:
    mk = MorisonParams(added_mass_coefficient=(0.0, 0.0), rho=1000.0).k(ARM.k)
    mk = mk._replace(buoyancy=(0.0, 0.0))
    for _ in range(200):
        q, dq = tuple(RNG.uniform(-3, 3, 2)), tuple(RNG.uniform(-3, 3, 2))
        tau = morison_torque(mk, ARM.k, q, dq, (0.0, 0.0))
        assert tau[0] * dq[0] + tau[1] * dq[1] <= 1e-15


def test_buoyancy_is_the_gradient_of_its_potential() -> None:
    mk = MorisonParams(buoyancy_centre=(0.4, 0.6)).k(ARM.k)
    mk = mk._replace(drag=(0.0, 0.0), added=(0.0, 0.0))
    assert mk.buoyancy[0] == pytest.approx(1025.0 * 9.8 * math.pi * 0.03**2 / 4 * 1.0)
    for _ in range(5):
        q = RNG.uniform(-3, 3, 2)
        tau = morison_torque(mk, ARM.k, tuple(q), (0.0, 0.0), (0.0, 0.0))
        h = 1e-6
        for j in range(2):
            e = np.eye(2)[j] * h
            grad = (buoyancy_potential(mk, ARM.k, tuple(q + e)) - buoyancy_potential(mk, ARM.k, tuple(q - e))) / (2 * h)
            assert tau[j] == pytest.approx(-grad, abs=1e-7)
        # the potential is -B times the height of each centre of buoyancy
        y1 = 0.4 * ARM.l1 * math.sin(q[0])
        y2 = ARM.l1 * math.sin(q[0]) + 0.6 * ARM.l2 * math.sin(q[0] + q[1])
        assert buoyancy_potential(mk, ARM.k, tuple(q)) == pytest.approx(-mk.buoyancy[0] * y1 - mk.buoyancy[1] * y2)


def test_the_wet_arm_without_drag_conserves_its_energy() -> None:
    # Added mass (large, to make its velocity terms matter) and buoyancy, no drag: a conservative system.
    # Dropping the added mass's Christoffel terms makes the energy drift by ~0.1 J here.
    mp = MorisonParams(diameter=(0.3, 0.3), drag_coefficient=(0.0, 0.0), added_mass_coefficient=(1.0, 1.0))
    plant = Plant(ARM, DisturbanceParams(), WaterParams(enabled=True, model="morison", morison=mp))
    mk, p = plant.k.mk, plant.k.arm

    def energy(y: tuple[float, ...]) -> float:
        q, dq = (y[0], y[1]), (y[2], y[3])
        a = added_mass(mk, p, q)
        t_a = 0.5 * (a[0] * dq[0] ** 2 + 2 * a[1] * dq[0] * dq[1] + a[3] * dq[1] ** 2)
        return kinetic_energy(p, q, dq) + t_a + potential_energy(p, q) + buoyancy_potential(mk, p, q)

    y = (0.3, 1.2, 2.0, -3.0)
    e0 = energy(y)
    for k in range(4000):
        y = plant.step(k * 1e-3, y, (0.0, 0.0), 1e-3)
    assert abs(energy(y) - e0) < 1e-6 * max(1.0, abs(e0))
    assert max(abs(y[2]), abs(y[3])) > 0.1  # it did move


def test_a_morison_slave_runs_and_differs_from_the_dry_one() -> None:
    base = {"sim": {"duration": 3.0}, "coupling": {"architecture": "position-force", "environment": "viscous"}}
    dry = simulate(from_dict(base), "anfis-dob", seed=1)
    cfg = from_dict({**base, "slave": {"water": {"enabled": True, "model": "morison", "current_velocity": [0.2, 0.0]}}})
    wet = simulate(cfg, "anfis-dob", seed=1)
    assert not wet.diverged
    assert not np.array_equal(dry.slave["q"], wet.slave["q"])
    # the DOB sees the water as disturbance: its estimate moves away from the dry run's
    assert np.abs(wet.slave["d_hat"][-500:].mean(0) - dry.slave["d_hat"][-500:].mean(0)).max() > 0.5
    assert compute(cfg, wet)["slave_impedance_rmse_m"] < 0.01


@pytest.mark.parametrize("water,match", [
    ({"model": "morison", "drag_quadratic": 1.0}, r"slave\.water\.drag_quadratic: belongs to the point model"),
    ({"model": "foam"}, r"slave\.water\.model"),
    ({"morison": {"diameter": [0.03, -1.0]}}, r"slave\.water\.morison\.diameter: must be >= 0"),
    ({"morison": {"buoyancy_centre": [0.5, 1.5]}}, r"slave\.water\.morison\.buoyancy_centre: must be in \[0, 1\]"),
])  # fmt: skip
def test_bad_morison_config_names_the_key(water: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        from_dict({"slave": {"water": water}})
