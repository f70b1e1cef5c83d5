"""What the slave touches: a stiff wall as a spring-damper contact (beyond the paper's f_e).

The wall is the line through ``point`` [m] with unit ``normal`` pointing into
the free side. Penetration delta = -(x - point) . normal [m] when positive; the
contact pushes along the normal with f = max(0, k delta + b d(delta)/dt) (a
Kelvin-Voigt contact that never pulls: Hunt and Crossley's observation that a
linear damper would otherwise glue the tool to the wall on the way out).
"""

from __future__ import annotations

from common.jit import kernel
from common.model.arm import Vec2


@kernel
def wall_force(point: Vec2, normal: Vec2, stiffness: float, damping: float, x: Vec2, dx: Vec2) -> Vec2:
    """Contact force on a tool at ``x`` [m] moving at ``dx`` [m/s], (2,) [N]; zero off the wall.
    ``stiffness`` [N/m], ``damping`` [N s/m]; ``normal`` of unit length."""
    delta = -((x[0] - point[0]) * normal[0] + (x[1] - point[1]) * normal[1])
    if delta <= 0.0:
        return (0.0, 0.0)
    rate = -(dx[0] * normal[0] + dx[1] * normal[1])
    push = stiffness * delta + damping * rate
    if push <= 0.0:
        return (0.0, 0.0)
    return (push * normal[0], push * normal[1])
