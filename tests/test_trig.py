"""The sine and cosine of the compiled equations of motion (:mod:`l1hsv.vehicle.trig`): within
0.8 ulp of the exact values where the polynomials serve, the C library's beyond."""

from __future__ import annotations

import math

import mpmath
import numpy as np
import pytest

from l1hsv._numba import njit
from l1hsv.vehicle.trig import SMALL_ANGLE, sin_cos, sin_cos_poly


@njit
def _compiled(x):
    s, c = np.empty_like(x), np.empty_like(x)
    for i in range(x.size):
        s[i], c[i] = sin_cos(x[i])
    return s, c


def _ulps(values, exact):
    """|value - exact| in units of the last place of the exact value."""
    return np.array([float(abs(mpmath.mpf(float(v)) - e) / math.ulp(float(abs(e))))
                     for v, e in zip(values, exact, strict=True)])


def test_the_polynomials_are_within_0_8_ulp_of_the_exact_values():
    """The bound of the rounding analysis in the module's docstring (the truncation error is
    below 1e-19): on a grid of [-pi/4, pi/4], its ends included, and near zero."""
    rng = np.random.default_rng(5)
    x = np.concatenate([np.linspace(-SMALL_ANGLE, SMALL_ANGLE, 4001),
                        rng.uniform(-SMALL_ANGLE, SMALL_ANGLE, 4000),
                        rng.uniform(-1e-3, 1e-3, 1000), [0.0, -0.0, 5e-324, 1e-200]])
    s, c = _compiled(x)
    with mpmath.workdps(40):
        xs = [mpmath.mpf(float(v)) for v in x]
        us = _ulps(s[x != 0], [mpmath.sin(v) for v, nz in zip(xs, x != 0, strict=True) if nz])
        uc = _ulps(c, [mpmath.cos(v) for v in xs])
    assert us.max() <= 0.8, us.max()
    assert uc.max() <= 0.8, uc.max()
    assert np.array_equal(s[x == 0], x[x == 0])         # sin(+-0) = +-0, signs kept
    # the compiled function is the polynomial itself (no other operation in between)
    ps, pc = sin_cos_poly.py_func(x)
    assert np.array_equal(s, ps) and np.array_equal(c, pc)


@pytest.mark.parametrize("x", [np.nextafter(SMALL_ANGLE, 1.0), -1.0, 2.5, 1e6, np.inf, np.nan])
def test_beyond_the_polynomials_it_is_the_c_library(x):
    s, c = _compiled(np.array([x]))
    with np.errstate(invalid="ignore"):         # sin(inf): NaN
        want = np.sin(x), np.cos(x)
    assert np.array_equal(s, [want[0]], equal_nan=True)
    assert np.array_equal(c, [want[1]], equal_nan=True)
