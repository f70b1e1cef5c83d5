"""Discretization of the controllers' small LTI filters on numpy and ``scipy.linalg`` only.

These are ``scipy.signal.cont2discrete``'s algorithms (a transfer function goes
to controllable canonical state space as ``tf2ss`` does, through the generalized
bilinear, zero- or first-order-hold transform, and back as ``ss2tf`` does), in
the same operations and order, so the same bits: ``tests/test_discrete.py``
compares every method with scipy's. Why not call scipy.signal: importing it
imports ``scipy.stats``, which was 1.8-2.2 s of a real-time process's 3.5-5.5 s
start-up on a 2-core host (``python -X importtime -m slave ...``), for two
2x2 filters.
"""

from __future__ import annotations

import numpy as np
from scipy import linalg

METHODS = ("bilinear", "zoh", "foh", "backward_diff", "euler")
_GBT_ALPHA = {"bilinear": 0.5, "euler": 0.0, "backward_diff": 1.0}  # generalized bilinear transform


def ss_discretize(
    a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray, dt: float, method: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(Ad, Bd, Cd, Dd) of dx/dt = A x + B u, y = C x + D u, A (n, n), B (n, m), C (p, n),
    D (p, m), held over periods of ``dt`` [s] by ``method`` (one of METHODS)."""
    n, m = a.shape[0], b.shape[1]
    if method in _GBT_ALPHA:
        alpha = _GBT_ALPHA[method]
        ima = np.eye(n) - alpha * dt * a
        ad = linalg.solve(ima, np.eye(n) + (1.0 - alpha) * dt * a)
        bd = linalg.solve(ima, dt * b)
        cd = linalg.solve(ima.transpose(), c.transpose()).transpose()
        return ad, bd, cd, d + alpha * np.dot(c, bd)
    if method == "zoh":
        em = np.vstack((np.hstack((a, b)), np.hstack((np.zeros((m, n)), np.zeros((m, m))))))
        ms = linalg.expm(dt * em)[:n, :]
        return ms[:, 0:n], ms[:, n:], c, d
    if method == "foh":
        em_upper = linalg.block_diag(np.block([a, b]) * dt, np.eye(m))
        ms = linalg.expm(np.block([[em_upper], [np.zeros((m, n + 2 * m))]]))
        ms11, ms12, ms13 = ms[:n, 0:n], ms[:n, n : n + m], ms[:n, n + m :]
        return ms11, ms12 - ms13 + ms11 @ ms13, c, d + c @ ms13
    raise ValueError(f"method: must be one of {', '.join(METHODS)}, got {method!r}")


def tf_discretize(num: list[float], den: list[float], dt: float, method: str) -> tuple[np.ndarray, np.ndarray]:
    """The discrete transfer function (numerator (1, K), denominator (K,), in powers of z
    from the highest) of num(s)/den(s), both from the highest power, at ``dt`` [s]; proper
    (len(num) <= len(den) = K >= 2), den[0] != 0."""
    a_s = np.asarray(den, dtype=float)
    b_s = np.atleast_2d(np.asarray(num, dtype=float))
    if a_s.ndim != 1 or len(a_s) < 2 or a_s[0] == 0.0 or b_s.shape[1] > len(a_s):
        raise ValueError(f"not a proper transfer function of order >= 1: {num!r} / {den!r}")
    b_s, a_s = b_s / a_s[0], a_s / a_s[0]
    k = len(a_s)
    b_s = np.hstack((np.zeros((1, k - b_s.shape[1])), b_s))
    A = np.r_[-np.array([a_s[1:]]), np.eye(k - 2, k - 1)]  # controllable canonical form (tf2ss)
    B = np.eye(k - 1, 1)
    C = b_s[:, 1:] - np.outer(b_s[:, 0], a_s[1:])
    D = np.atleast_2d(b_s[:, 0]).reshape((1, 1))
    ad, bd, cd, dd = ss_discretize(A, B, C, D, dt, method)
    den_d = np.poly(ad)  # ss2tf
    num_d = np.empty((1, k))
    num_d[0] = np.poly(ad - np.dot(bd, np.atleast_2d(cd[0, :]))) + (dd[0] - 1) * den_d
    return num_d, den_d
