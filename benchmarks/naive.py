"""The naive reference step: one side's tick written the straightforward way, numpy on 2x2.

This is what the per-side step would cost without ``common``'s scalar
kernels: ``M``, ``C``, ``G``, ``J`` as numpy arrays, ``np.linalg.solve``,
the rules as an (n, 4) array, RK4 on (4,) arrays. It is kept only as the
baseline ``teleop bench`` measures in the same run as the real step, so the
ratio between them is honest on a noisy machine. It covers the paper's
scenario (dry arm, no watchdog trip, no saturation) and is checked against
the core to 1e-9 in ``tests/test_bench.py`` so that it stays the same
computation; nothing else uses it.
"""

from __future__ import annotations

import math

import numpy as np

from common.config import Config
from common.control.controller import CONTROLLERS, controller_params
from common.control.fuzzy import lyapunov_gain
from common.coupling.scenario import DesiredPath
from common.model.arm import forward_kinematics


def _mcg(p, q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    m1, m2, l1, l2, g = p.m1, p.m2, p.l1, p.l2, p.g
    c2 = math.cos(q[1])
    m22 = m2 * l2 * l2
    m12 = m22 + m2 * l1 * l2 * c2
    M = np.array([[(m1 + m2) * l1 * l1 + m22 + 2 * m2 * l1 * l2 * c2, m12], [m12, m22]])
    h = -m2 * l1 * l2 * math.sin(q[1])
    C = np.array([[h * dq[1], h * (dq[0] + dq[1])], [-h * dq[0], 0.0]])
    g2 = m2 * l2 * g * math.cos(q[0] + q[1])
    G = np.array([(m1 + m2) * l1 * g * math.cos(q[0]) + g2, g2])
    return M, C, G


def _kin(p, q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    l1, l2 = p.l1, p.l2
    q12, w12 = q[0] + q[1], dq[0] + dq[1]
    x = np.array([l1 * math.cos(q[0]) + l2 * math.cos(q12), l1 * math.sin(q[0]) + l2 * math.sin(q12)])
    J = np.array([[-l1 * math.sin(q[0]) - l2 * math.sin(q12), -l2 * math.sin(q12)],
                  [l1 * math.cos(q[0]) + l2 * math.cos(q12), l2 * math.cos(q12)]])  # fmt: skip
    dJ = np.array([[-l1 * math.cos(q[0]) * dq[0] - l2 * math.cos(q12) * w12, -l2 * math.cos(q12) * w12],
                   [-l1 * math.sin(q[0]) * dq[0] - l2 * math.sin(q12) * w12, -l2 * math.sin(q12) * w12]])  # fmt: skip
    return x, J @ dq, J, dJ


class NaiveSide:
    """One side (``role``) of ``cfg`` with ``controller``; ``step(t, r)`` = control + plant."""

    def __init__(self, cfg: Config, role: str, controller: str) -> None:
        side = cfg.master if role == "master" else cfg.slave
        self.role, self.cfg, self.name = role, cfg, controller
        self.c = CONTROLLERS[controller]  # which compensators
        self.arm, self.nom = side.arm, side.nominal
        self.dt = cfg.sim.dt
        self.y = np.array([*side.q0, *side.dq0], dtype=float)
        self.path = DesiredPath(cfg.path, forward_kinematics(cfg.master.arm.k, cfg.master.q0))
        self.d = np.array(side.disturbance.constant)
        imp = cfg.impedance
        self.H, self.B, self.K = np.array(imp.H), np.array(imp.B), np.array(imp.K)
        ap = getattr(cfg, self.c.network or "anfis")
        self.ap = ap
        pb0, pb1 = lyapunov_gain(imp, ap.lyapunov_q)
        self.PB = np.column_stack([pb0, pb1])  # (4, 2)
        self.centres = np.zeros((0, 4))
        self.W = np.zeros((0, 2))
        k, _ = controller_params(controller, self.nom, cfg.controller_params(controller), self.dt)
        self.q1, self.q2 = k.dob.q1, k.dob.q2
        self.z = np.zeros((2, 2))
        self.p_prev: np.ndarray | None = None
        self.s_prev = np.zeros(2)
        self.u_applied = np.zeros(2)
        self.d_hat = np.zeros(2)
        self.ad = [np.array(k.pid.ideal.ad0).reshape(2, 2), np.array(k.pid.ideal.ad1).reshape(2, 2)]
        self.bd = [np.array(k.pid.ideal.bd0), np.array(k.pid.ideal.bd1)]
        self.ideal: np.ndarray | None = None
        self.integral = np.zeros(2)
        self.dx = np.zeros(2)
        self.ddx = np.zeros(2)

    def _net(self, z: np.ndarray, e: np.ndarray, de: np.ndarray) -> np.ndarray:
        ap = self.ap
        d2 = np.sum((self.centres - z) ** 2, axis=1)
        if ap.centres == "cluster" and (len(d2) == 0 or d2.min() > ap.radius**2) and len(d2) < ap.max_rules:
            self.centres = np.vstack([self.centres, z])
            self.W = np.vstack([self.W, np.zeros(2)])
            d2 = np.append(d2, 0.0)
        h = np.exp(-d2 / (2 * ap.width**2))
        phi = h / h.sum() if self.c.network != "rbf" else h
        f = self.W.T @ phi
        E = np.concatenate([e, de])
        self.W = self.W + self.dt * ap.gamma * (np.outer(phi, E @ self.PB) - ap.nu * np.linalg.norm(E) * self.W)
        return f

    def _pid(self, e: np.ndarray, de: np.ndarray, f_ext: np.ndarray) -> np.ndarray:
        p = self.cfg.pid
        if self.ideal is None:
            self.ideal = np.array([[e[0], de[0]], [e[1], de[1]]])
        err, derr = e - self.ideal[:, 0], de - self.ideal[:, 1]
        self.integral = np.clip(self.integral + err * self.dt, -p.integral_limit, p.integral_limit)
        out = np.array(p.kp) * err + np.array(p.ki) * self.integral + np.array(p.kd) * derr
        for i in range(2):
            self.ideal[i] = self.ad[i] @ self.ideal[i] + self.bd[i] * f_ext[i]
        return out

    def _dob(self, M: np.ndarray, C: np.ndarray, G: np.ndarray, dq: np.ndarray) -> np.ndarray:
        p, s = M @ dq, C.T @ dq - G
        if self.p_prev is not None:
            w = (p - self.p_prev) / self.dt - self.u_applied - 0.5 * (s + self.s_prev)
            for i, f in enumerate((self.q1, self.q2)):
                y = f.b[0] * w[i] + self.z[i, 0]
                self.z[i, 0] = f.b[1] * w[i] - f.a[0] * y + self.z[i, 1]
                self.z[i, 1] = f.b[2] * w[i] - f.a[1] * y
                self.d_hat[i] = y
        self.p_prev, self.s_prev = p, s
        return self.d_hat

    def step(self, t: float, r: np.ndarray) -> np.ndarray:
        """One tick at ``t`` [s] against the remote signal ``r`` (2,); the new state y (4,)."""
        cp = self.cfg.coupling
        q, dq = self.y[:2], self.y[2:]
        if self.role == "master":
            h = cp.human
            f_ext = np.array(h.offset) + np.array(h.amplitude) * math.sin(h.omega * t) + cp.k_fs * r
        else:
            f_ext = -cp.k_fe * r
        xd, dxd, ddxd = (np.array(v) for v in self.path(t))
        M, C, G = _mcg(self.nom, q, dq)
        x, dx, J, dJ = _kin(self.nom, q, dq)
        e, de = x - xd, dx - dxd
        a = ddxd + (f_ext - self.B * de - self.K * e) / self.H - dJ @ dq
        tau = M @ np.linalg.solve(J, a) + C @ dq + G - J.T @ f_ext
        if self.c.network:
            tau = tau - J.T @ self._net(np.concatenate([q, r]), e, de)
        if self.c.pid:
            tau = tau - J.T @ self._pid(e, de, f_ext)
        if self.c.dob:
            tau = tau - self._dob(M, C, G, dq)
        self.u_applied = tau + J.T @ f_ext
        # the sensors: the true arm's x, dx and ddx under this torque (what the packet carries)
        Mt, Ct, Gt = _mcg(self.arm, q, dq)
        _, self.dx, Jt, dJt = _kin(self.arm, q, dq)
        u = tau + Jt.T @ f_ext + self.d
        self.ddx = Jt @ np.linalg.solve(Mt, u - Ct @ dq - Gt) + dJt @ dq
        self.y = self._rk4(self.y, u)
        return self.y

    def _rk4(self, y: np.ndarray, u: np.ndarray) -> np.ndarray:
        def f(s: np.ndarray) -> np.ndarray:
            M, C, G = _mcg(self.arm, s[:2], s[2:])
            return np.concatenate([s[2:], np.linalg.solve(M, u - C @ s[2:] - G)])

        h = self.dt
        k1 = f(y)
        k2 = f(y + 0.5 * h * k1)
        k3 = f(y + 0.5 * h * k2)
        k4 = f(y + h * k3)
        return y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
