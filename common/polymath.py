"""Branch-free sin/cos for the core: the same IEEE operations compiled and in Python.

``math.sin``/``math.cos`` are libm calls, which a compiler cannot spread over
SIMD lanes. ``sincos`` is plain arithmetic instead: Cody-Waite reduction of
x by the nearest multiple k of pi/2 (pi/2 in four parts, the first three of 33
bits, so k pi/2 is exact for |k| < 2^20), fdlibm's minimax polynomials of sin and cos on
[-pi/4, pi/4], and the quadrant picked by exact 0/1 arithmetic rather than a
branch. So a loop over independent runs (``common.plant.rk4_lanes``)
vectorizes, and every run, one lane or many, compiled or not, gets the
same bits.

Accuracy (``tests/test_polymath.py``): within 2 ulp of libm for |x| <= 1e5
rad (a joint that turned 16,000 times); beyond ~1.6e6 rad the reduction
loses digits, far past any state a run survives (``sim.max_joint_speed``).
NaN and +-inf give NaN, as libm does.
"""

from __future__ import annotations

import math

import numpy as np

from common.jit import ENABLED, kernel

PIO2_1 = 1.57079632673412561417e00  # first 33 bits of pi/2
PIO2_2 = 6.07710050630396597660e-11  # next 33 bits
PIO2_3 = 2.02226624871116645580e-21  # next 33 bits
PIO2_3T = 8.47842766036889956997e-32  # the rest
TWO_OVER_PI = 6.36619772367581382433e-01
# fdlibm's __kernel_sin and __kernel_cos coefficients
S1, S2, S3 = -1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04
S4, S5, S6 = 2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10
C1, C2, C3 = 4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05
C4, C5, C6 = -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11

if ENABLED:
    _floor = np.floor  # llvm.floor: one instruction, and it vectorizes
else:

    def _floor(x: float) -> float:
        """floor(x) as a float, NaN and +-inf passed through (exact, like the compiled one)."""
        return float(math.floor(x)) if math.isfinite(x) else x


@kernel(inline=True)
def sincos(x: float) -> tuple[float, float]:
    """(sin x, cos x) of ``x`` [rad], without a libm call or a branch."""
    k = _floor(x * TWO_OVER_PI + 0.5)  # the nearest quadrant
    r = (((x - k * PIO2_1) - k * PIO2_2) - k * PIO2_3) - k * PIO2_3T  # |r| <= pi/4 (+ rounding)
    z = r * r
    sp = r + r * z * (S1 + z * (S2 + z * (S3 + z * (S4 + z * (S5 + z * S6)))))
    cp = 1.0 - 0.5 * z + z * z * (C1 + z * (C2 + z * (C3 + z * (C4 + z * (C5 + z * C6)))))
    quad = k - 4.0 * _floor(k * 0.25)  # 0, 1, 2, 3
    odd = quad - 2.0 * _floor(quad * 0.5)  # 1 in quadrants 1, 3: sin and cos swap
    sin_neg = _floor(quad * 0.5)  # quadrants 2, 3
    q1 = quad + 1.0  # cos x = sin(x + pi/2): one quadrant on
    cos_neg = _floor((q1 - 4.0 * _floor(q1 * 0.25)) * 0.5)
    s = odd * cp + (1.0 - odd) * sp  # exact: a product with 0 or 1, plus a (signed) zero
    c = odd * sp + (1.0 - odd) * cp
    return s * (1.0 - 2.0 * sin_neg), c * (1.0 - 2.0 * cos_neg)
