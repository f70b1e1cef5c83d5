"""Branch-free sin/cos and exp for the core: the same IEEE operations compiled and in Python.

``math.sin``/``math.cos`` are libm calls, which a compiler cannot spread over
SIMD lanes. ``sincos`` is plain arithmetic instead: Cody-Waite reduction of
x by the nearest multiple k of pi/2 (pi/2 in four parts, the first three of 33
bits, so k pi/2 is exact for |k| < 2^20), fdlibm's minimax polynomials of sin and cos on
[-pi/4, pi/4], and the quadrant picked by exact 0/1 arithmetic rather than a
branch. So a loop over independent runs (``common.model.plant.plant_step_lanes``)
vectorizes, and every run, one lane or many, compiled or not, gets the
same bits.

Accuracy (``tests/test_polymath.py``): within 2 ulp of libm for |x| <= 1e5
rad (a joint that turned 16,000 times); beyond ~1.6e6 rad the reduction
loses digits, far past any state a run survives (``sim.max_joint_speed``).
NaN and +-inf give NaN, as libm does.

``exp`` is fdlibm's (reduction by the nearest multiple k of ln 2 in two parts,
its rational form on |r| <= ln(2)/2), with k found by the 1.5 * 2^52 rounding
trick and 2^k built from the exponent bits, so no float-to-int conversion
(scalar on AVX2) and no branch: the ANFIS rules' memberships vectorize
(``common.control.fuzzy``). Within 1 ulp of libm over the normal range; overflow gives
inf, and below fdlibm's underflow threshold (-745.13) it gives 0, NaN in NaN out.
In Python the scaling by 2^k is ``math.ldexp``, which rounds the same way.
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
    from numba import types
    from numba.extending import intrinsic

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


INV_LN2 = 1.44269504088896338700e00
LN2_HI = 6.93147180369123816490e-01  # ln 2's first 32 bits: k * LN2_HI is exact for |k| < 2^20
LN2_LO = 1.90821492927058770002e-10
SHIFT = 6755399441055744.0  # 1.5 * 2^52: adding it rounds to an integer, kept in the low mantissa bits
EXP_HI = 7.09782712893383973096e02  # fdlibm's overflow and underflow thresholds
EXP_LO = -7.45133219101941108420e02
# fdlibm's e_exp.c coefficients of R(r^2) on [0, 0.347^2]
P1, P2, P3 = 1.66666666666666019037e-01, -2.77777777770155933842e-03, 6.61375632143793436117e-05
P4, P5 = -1.65339022054652515390e-06, 4.13813679705723846039e-08

if ENABLED:
    SHIFT_BITS = int(np.array(SHIFT).view(np.int64))

    @intrinsic
    def _bits(typingctx, x):  # type: ignore[no-untyped-def]
        """The IEEE bits of a float64 as an int64 (one bitcast: it vectorizes)."""

        def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
            return builder.bitcast(args[0], context.get_value_type(types.int64))

        return types.int64(types.float64), codegen

    @intrinsic
    def _float(typingctx, x):  # type: ignore[no-untyped-def]
        """The float64 of IEEE bits given as an int64."""

        def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
            return builder.bitcast(args[0], context.get_value_type(types.float64))

        return types.float64(types.int64), codegen

    @kernel(inline=True)
    def _scale(p: float, kd: float) -> float:
        """p * 2^k for kd = SHIFT + k, |k| <= 1075: two exact powers of two, so a result in
        the subnormal range is rounded once, as ``math.ldexp`` rounds it."""
        k = _bits(kd) - SHIFT_BITS
        a = k >> 1
        return (p * _float((a + 1023) << 52)) * _float((k - a + 1023) << 52)
else:

    def _scale(p: float, kd: float) -> float:
        """p * 2^k for kd = SHIFT + k (exact integer arithmetic on floats)."""
        return math.ldexp(p, int(kd - SHIFT))


@kernel(inline=True)
def exp(x: float) -> float:
    """e^x, without a libm call or a branch (see the module docstring)."""
    xc = x if x > EXP_LO else EXP_LO  # NaN takes EXP_LO here, and is given back at the end
    xc = xc if xc < EXP_HI else EXP_HI
    kd = xc * INV_LN2 + SHIFT  # SHIFT + k, k the nearest integer to x / ln 2
    k = kd - SHIFT
    hi = xc - k * LN2_HI
    lo = k * LN2_LO
    r = hi - lo  # |r| <= ln(2)/2 (+ rounding)
    z = r * r
    c = r - z * (P1 + z * (P2 + z * (P3 + z * (P4 + z * P5))))
    y = _scale(1.0 - ((lo - (r * c) / (2.0 - c)) - hi), kd)  # 2 - c > 1.6: never zero
    y = y if x >= EXP_LO else 0.0
    y = y if x <= EXP_HI else math.inf
    return y if x == x else x
