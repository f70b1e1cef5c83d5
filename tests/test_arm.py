"""Plant properties that must hold for any correct 2-link model (docs/model.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.model import arm
from common.model.arm import ArmParams
from common.model.integrate import State, rk4_step

P = ArmParams().k


def _states(n: int, seed: int = 0) -> list[tuple[tuple[float, float], tuple[float, float]]]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        q = tuple(rng.uniform(-math.pi, math.pi, 2))
        dq = tuple(rng.uniform(-3, 3, 2))
        out.append((q, dq))
    return out


def _m(q) -> np.ndarray:
    return np.array(arm.mass_matrix(P, q)).reshape(2, 2)


@pytest.mark.parametrize("q,dq", _states(50))
def test_mass_matrix_symmetric_positive_definite(q, dq) -> None:
    m = _m(q)
    assert np.allclose(m, m.T)
    assert np.all(np.linalg.eigvalsh(m) > 0)


@pytest.mark.parametrize("q,dq", _states(50, seed=1))
def test_mdot_minus_2c_is_skew_symmetric(q, dq) -> None:
    h = 1e-6
    qp = (q[0] + h * dq[0], q[1] + h * dq[1])
    qm = (q[0] - h * dq[0], q[1] - h * dq[1])
    mdot = (_m(qp) - _m(qm)) / (2 * h)
    c = np.array(arm.coriolis(P, q, dq)).reshape(2, 2)
    n = mdot - 2 * c
    assert np.allclose(n, -n.T, atol=1e-6)


@pytest.mark.parametrize("q,dq", _states(20, seed=2))
def test_jacobian_and_its_derivative_match_finite_differences(q, dq) -> None:
    h = 1e-6
    j = np.array(arm.jacobian(P, q)).reshape(2, 2)
    for i in range(2):
        dqi = [0.0, 0.0]
        dqi[i] = h
        xp = np.array(arm.forward_kinematics(P, (q[0] + dqi[0], q[1] + dqi[1])))
        xm = np.array(arm.forward_kinematics(P, (q[0] - dqi[0], q[1] - dqi[1])))
        assert np.allclose((xp - xm) / (2 * h), j[:, i], atol=1e-6)
    jp = np.array(arm.jacobian(P, (q[0] + h * dq[0], q[1] + h * dq[1]))).reshape(2, 2)
    jm = np.array(arm.jacobian(P, (q[0] - h * dq[0], q[1] - h * dq[1]))).reshape(2, 2)
    assert np.allclose((jp - jm) / (2 * h), np.array(arm.jacobian_dot(P, q, dq)).reshape(2, 2), atol=1e-6)


@pytest.mark.parametrize("q,dq", _states(20, seed=3))
def test_terms_bundle_agrees_with_the_separate_functions(q, dq) -> None:
    p = ArmParams(m1=0.7, m2=1.3, l1=0.9, l2=1.1).k
    k = arm.terms(p, q, dq)
    assert np.allclose(k.M, arm.mass_matrix(p, q))
    assert np.allclose(k.G, arm.gravity(p, q))
    assert np.allclose(k.J, arm.jacobian(p, q))
    assert np.allclose(k.dJ, arm.jacobian_dot(p, q, dq))
    assert np.allclose(k.x, arm.forward_kinematics(p, q))
    c = arm.coriolis(p, q, dq)
    assert np.allclose(k.Cdq, arm.mat_times(c, dq))
    assert np.allclose(k.CTdq, arm.transpose_times(c, dq))
    # forward dynamics inverts M ddq + C dq + G = tau
    tau = (0.3, -1.2)
    ddq = arm.forward_dynamics(p, q, dq, tau)
    lhs = np.array(k.M).reshape(2, 2) @ ddq + np.array(k.Cdq) + np.array(k.G)
    assert np.allclose(lhs, tau)


def test_gravity_is_the_gradient_of_the_potential() -> None:
    for q, _ in _states(20, seed=4):
        h = 1e-6
        grad = [
            (arm.potential_energy(P, (q[0] + h, q[1])) - arm.potential_energy(P, (q[0] - h, q[1]))) / (2 * h),
            (arm.potential_energy(P, (q[0], q[1] + h)) - arm.potential_energy(P, (q[0], q[1] - h))) / (2 * h),
        ]
        assert np.allclose(grad, arm.gravity(P, q), atol=1e-6)


def _run(deriv, y: State, steps: int, dt: float) -> list[State]:
    out = [y]
    for k in range(steps):
        y = rk4_step(deriv, k * dt, y, dt)
        out.append(y)
    return out


def test_energy_conserved_with_gravity_compensation() -> None:
    """tau = G(q) at every stage, no damping, no force: kinetic energy is conserved."""

    def deriv(t: float, s: State) -> State:
        q, dq = (s[0], s[1]), (s[2], s[3])
        a = arm.forward_dynamics(P, q, dq, arm.gravity(P, q))
        return (s[2], s[3], a[0], a[1])

    ys = _run(deriv, (math.pi / 3, math.pi / 3, 1.0, -0.7), 10_000, 1e-3)
    e = [arm.kinetic_energy(P, (y[0], y[1]), (y[2], y[3])) for y in ys]
    drift = max(abs(v - e[0]) for v in e) / e[0]
    assert drift < 1e-6, drift
    assert max(abs(ys[-1][0] - ys[0][0]), abs(ys[-1][1] - ys[0][1])) > 1.0  # it really moved


def test_total_energy_conserved_when_swinging_under_gravity() -> None:
    def deriv(t: float, s: State) -> State:
        a = arm.forward_dynamics(P, (s[0], s[1]), (s[2], s[3]), (0.0, 0.0))
        return (s[2], s[3], a[0], a[1])

    ys = _run(deriv, (math.pi / 3, math.pi / 3, 0.0, 0.0), 10_000, 1e-3)

    def energy(y: State) -> float:
        return arm.kinetic_energy(P, (y[0], y[1]), (y[2], y[3])) + arm.potential_energy(P, (y[0], y[1]))

    e = [energy(y) for y in ys]
    scale = max(abs(v) for v in e) + 1.0
    assert max(abs(v - e[0]) for v in e) / scale < 1e-6


BAD_ARMS = [
    ({"m1": 1e-17}, "m1: must be in"),
    ({"m1": 1e-6, "m2": 10.0}, "m1: must be >= 1e-6"),
    ({"l1": 1e-80}, "l1: must be in"),
    ({"l2": 1e7}, "l2: must be in"),
    ({"m2": math.nan}, "m2: must be > 0"),
]


@pytest.mark.parametrize("kw,msg", BAD_ARMS)
def test_arm_parameters_that_would_make_m_singular_are_refused(kw: dict, msg: str) -> None:
    """det M = m1 m2 l1^2 l2^2 at q2 = 0 cancels to exactly 0 for an elbow mass far below the
    tip's (the compiled loop divides by it unchecked): a clear error instead."""
    with pytest.raises(ValueError, match=msg):
        ArmParams(**kw)
    m = arm.mass_matrix(ArmParams(m1=1e-6, m2=1.0).k, (0.0, 0.0))  # the smallest ratio allowed
    assert m[0] * m[3] - m[1] * m[2] > 0.0
