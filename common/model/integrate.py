"""Classical 4th-order Runge-Kutta for the arm's 4-dimensional state.

The state is ``y = (q1, q2, dq1, dq2)`` [rad, rad, rad/s, rad/s]. A step
evaluates the derivative at ``y``, ``stage(y, a, dt/2)``, ``stage(y, b, dt/2)``
and ``stage(y, c, dt)``, then ``combine``s the four slopes. The two helpers
are kernels, so a compiled plant (``common.model.plant``) calls its derivative
directly (numba cannot pass closures around); ``rk4_step`` drives them
with any Python callable ``deriv(t, y)``.
"""

from __future__ import annotations

from collections.abc import Callable

from common.jit import kernel

State = tuple[float, float, float, float]
Derivative = Callable[[float, State], State]


@kernel(inline=True)
def stage(y: State, k: State, h: float) -> State:
    """y + h k, (4,) [SI]."""
    return (y[0] + h * k[0], y[1] + h * k[1], y[2] + h * k[2], y[3] + h * k[3])


@kernel(inline=True)
def combine(y: State, a: State, b: State, c: State, d: State, dt: float) -> State:
    """The RK4 update y + dt/6 (a + 2b + 2c + d) from the four slopes, (4,) [SI]."""
    s = dt / 6.0
    return (
        y[0] + s * (a[0] + 2.0 * (b[0] + c[0]) + d[0]),
        y[1] + s * (a[1] + 2.0 * (b[1] + c[1]) + d[1]),
        y[2] + s * (a[2] + 2.0 * (b[2] + c[2]) + d[2]),
        y[3] + s * (a[3] + 2.0 * (b[3] + c[3]) + d[3]),
    )


def rk4_step(deriv: Derivative, t: float, y: State, dt: float) -> State:
    """Advance ``y`` [SI] from ``t`` to ``t + dt`` [s] with one RK4 step."""
    h2 = 0.5 * dt
    a = deriv(t, y)
    b = deriv(t + h2, stage(y, a, h2))
    c = deriv(t + h2, stage(y, b, h2))
    d = deriv(t + dt, stage(y, c, dt))
    return combine(y, a, b, c, d, dt)
