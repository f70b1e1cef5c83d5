"""Classical 4th-order Runge-Kutta for the arm's 4-dimensional state.

The state is ``y = (q1, q2, dq1, dq2)`` [rad, rad, rad/s, rad/s]. ``deriv(t, y)``
returns ``dy/dt``; inputs that are held over the step (zero-order hold from
the controller) are closed over by the caller, inputs that depend on the state
(gravity compensation in a test, hydrodynamic drag) are evaluated per stage.
"""

from __future__ import annotations

from collections.abc import Callable

State = tuple[float, float, float, float]
Derivative = Callable[[float, State], State]


def rk4_step(deriv: Derivative, t: float, y: State, dt: float) -> State:
    """Advance ``y`` [SI] from ``t`` to ``t + dt`` [s] with one RK4 step."""
    h2 = 0.5 * dt
    a = deriv(t, y)
    b = deriv(t + h2, (y[0] + h2 * a[0], y[1] + h2 * a[1], y[2] + h2 * a[2], y[3] + h2 * a[3]))
    c = deriv(t + h2, (y[0] + h2 * b[0], y[1] + h2 * b[1], y[2] + h2 * b[2], y[3] + h2 * b[3]))
    d = deriv(t + dt, (y[0] + dt * c[0], y[1] + dt * c[1], y[2] + dt * c[2], y[3] + dt * c[3]))
    s = dt / 6.0
    return (
        y[0] + s * (a[0] + 2.0 * (b[0] + c[0]) + d[0]),
        y[1] + s * (a[1] + 2.0 * (b[1] + c[1]) + d[1]),
        y[2] + s * (a[2] + 2.0 * (b[2] + c[2]) + d[2]),
        y[3] + s * (a[3] + 2.0 * (b[3] + c[3]) + d[3]),
    )


def integrate(deriv: Derivative, t: float, y: State, dt: float, substeps: int) -> State:
    """Advance ``y`` by ``dt`` [s] in ``substeps`` equal RK4 steps."""
    h = dt / substeps
    for i in range(substeps):
        y = rk4_step(deriv, t + i * h, y, h)
    return y
