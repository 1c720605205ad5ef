"""The sine and cosine of the compiled equations of motion, the same in scalar and vector code.

The angles the equations of motion take the sine and cosine of (pitch, flight-path angle,
elevator deflection) stay far inside +-pi/4 in flight: there :func:`sin_cos` is a polynomial,
branch-free, so that LLVM compiles the vector-lane loop's eight lanes (:mod:`l1hsv.sim.lanes`)
to packed instructions, and the single-run loop calls the same function: the two paths do
the same IEEE operations and agree bit for bit. Outside +-pi/4 (and for a non-finite angle)
it is the C library's ``sin`` and ``cos``.

The polynomials are the Taylor series of sin to x^17 and of cos to x^18, evaluated by Horner's
rule in z = x^2 (for cos, the rounding error of ``1 - z/2`` carried into the sum). Their
truncation error at |x| = pi/4 is below (pi/4)^19 / 19! = 8e-20 and (pi/4)^20 / 20! = 3e-21, far
below one unit in the last place (ulp, 2^-52 relative), so the error is that of the rounding:
at most about 0.8 ulp by its analysis. Measured against 40-digit values on 320 001 points of
[-pi/4, pi/4]: at most 0.72 ulp for sin and 0.74 ulp for cos (the C library's: 0.51 and 0.50);
the two differ from the library's results on 2.2 % and 3.4 % of the points, by one ulp
(``tests/test_trig.py``).
"""

from __future__ import annotations

import numpy as np

from l1hsv._numba import njit

#: The largest |angle| [rad] the polynomials take; beyond it the C library's functions.
SMALL_ANGLE = np.pi / 4

# Taylor coefficients: sin x = x + x z (S1 + z (S2 + ...)), cos x = 1 - z/2 + z^2 (C1 + ...)
S1, S2, S3, S4 = -1.0 / 6.0, 1.0 / 120.0, -1.0 / 5040.0, 1.0 / 362880.0
S5, S6, S7, S8 = -1.0 / 39916800.0, 1.0 / 6227020800.0, -1.0 / 1307674368000.0, \
    1.0 / 355687428096000.0
C1, C2, C3, C4 = 1.0 / 24.0, -1.0 / 720.0, 1.0 / 40320.0, -1.0 / 3628800.0
C5, C6, C7 = 1.0 / 479001600.0, -1.0 / 87178291200.0, 1.0 / 20922789888000.0


@njit(inline="always")
def sin_cos_poly(x):
    """(sin x, cos x) by the polynomials, for |x| <= :data:`SMALL_ANGLE` (no branch: the form
    the vector lanes compute for every lane)."""
    z = x * x
    s = x + x * z * (S1 + z * (S2 + z * (S3 + z * (S4 + z * (S5 + z * (S6 + z * (S7
                                                                                + z * S8)))))))
    r = z * z * (C1 + z * (C2 + z * (C3 + z * (C4 + z * (C5 + z * (C6 + z * C7))))))
    hz = 0.5 * z
    w = 1.0 - hz
    c = w + (((1.0 - w) - hz) + r)      # ((1 - w) - hz): the rounding error of w, exactly
    return s, c


@njit(inline="always")
def sin_cos(x):
    """(sin x, cos x): :func:`sin_cos_poly` for |x| <= :data:`SMALL_ANGLE`, else the C
    library's (also for a non-finite ``x``)."""
    if abs(x) <= SMALL_ANGLE:
        return sin_cos_poly(x)
    return np.sin(x), np.cos(x)
