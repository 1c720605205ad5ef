"""Cantilever (clamped-free) mode shapes of the aft-fuselage beam and their integrals.

Paper, Section II: ``w(x, t) = phi(x)^T xi(t)`` with

    phi_i(x) = cosh(b x) - cos(b x) - s_i (sinh(b x) - sin(b x)),
    s_i = (cosh(b l) + cos(b l)) / (sinh(b l) + sin(b l)),

where ``b = beta_i`` solves ``cosh(beta l) cos(beta l) + 1 = 0``. With this normalisation
``int_0^l phi_i phi_j dx = l delta_ij``, ``int_0^l phi_i'' phi_j'' dx = beta_i^4 l delta_ij`` and
``phi_i(l) = 2 (-1)^(i+1)``. The integrals the equations of motion need (appendix of the paper) are

    b1 = int phi dx,  b2 = int x phi dx,  K1 = int phi phi^T dx,  K3 = int phi'' phi''^T dx,

together with the tip values ``phi(l)`` and ``phi'(l)``. They are computed once by Gauss-Legendre
quadrature (exact to rounding for these smooth integrands) and tested against the analytic facts.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache, lru_cache

import numpy as np
from scipy.optimize import brentq

from l1hsv._blas import one_blas_thread
from l1hsv.errors import ParameterError

MAX_MODES = 8
_QUAD_POINTS = 256


def _characteristic(z: float) -> float:
    # cosh(z) cos(z) + 1, scaled by 1/cosh(z) so that it stays O(1) for large z.
    return np.cos(z) + 1.0 / np.cosh(z)


def eigenvalue_parameters(n: int) -> tuple[float, ...]:
    """The first ``n`` roots ``beta_i l`` of ``cosh(z) cos(z) + 1 = 0`` (1.8751, 4.6941, ...)."""
    return _roots(_check_modes(n))


@cache
def _roots(n: int) -> tuple[float, ...]:
    roots = []
    for i in range(1, n + 1):
        # The i-th root lies within (i - 1/2) pi +- pi/2; it tends to (i - 1/2) pi.
        lo, hi = (i - 0.5) * np.pi - 0.5 * np.pi + 1e-9, (i - 0.5) * np.pi + 0.5 * np.pi
        roots.append(brentq(_characteristic, lo, hi, xtol=1e-15, rtol=4 * np.finfo(float).eps))
    return tuple(roots)


def _check_modes(n) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)):
        raise ParameterError("n_modes", f"must be an integer from 1 to {MAX_MODES}, got {n!r}")
    if not 1 <= int(n) <= MAX_MODES:
        raise ParameterError("n_modes", f"must be from 1 to {MAX_MODES}, got {n}")
    return int(n)


def _shape_coefficients(z: float) -> float:
    return (np.cosh(z) + np.cos(z)) / (np.sinh(z) + np.sin(z))


def phi(x, length: float, n: int, derivative: int = 0) -> np.ndarray:
    """Mode shapes (or their ``derivative``-th x-derivative, 0..2) at ``x``: shape (n, len(x))."""
    x = np.atleast_1d(np.asarray(x, dtype=float))
    out = np.empty((n, x.size))
    for i, z in enumerate(eigenvalue_parameters(n)):
        beta = z / length
        s = _shape_coefficients(z)
        bx = beta * x
        ch, sh, c, sn = np.cosh(bx), np.sinh(bx), np.cos(bx), np.sin(bx)
        if derivative == 0:
            val = ch - c - s * (sh - sn)
        elif derivative == 1:
            val = beta * (sh + sn - s * (ch - c))
        elif derivative == 2:
            val = beta**2 * (ch + c - s * (sh + sn))
        else:
            raise ParameterError("derivative", f"must be 0, 1 or 2, got {derivative}")
        out[i] = val
    return out


@dataclass(frozen=True)
class ModeIntegrals:
    """The shape-function integrals of ``n`` cantilever modes on a beam of ``length`` [m].

    Attributes (SI): ``beta`` [1/m], ``b1`` [m], ``b2`` [m^2], ``K1`` [m], ``K3`` [1/m^3],
    ``phi_tip`` [-] = phi(l), ``dphi_tip`` [1/m] = phi'(l).
    """

    n: int
    length: float
    beta: np.ndarray
    b1: np.ndarray
    b2: np.ndarray
    K1: np.ndarray
    K3: np.ndarray
    phi_tip: np.ndarray
    dphi_tip: np.ndarray


def mode_integrals(length: float, n: int) -> ModeIntegrals:
    """Compute (and cache) the integrals of ``n`` cantilever modes on a beam of ``length`` m."""
    n = _check_modes(n)
    if not (np.isfinite(length) and length > 0):
        raise ParameterError("length_m", f"must be a positive finite length, got {length!r}")
    return _mode_integrals(float(length), n)


@cache
def _gauss_legendre() -> tuple[np.ndarray, np.ndarray]:
    """The quadrature's nodes and weights on [-1, 1] (numpy's ``leggauss``: a dense 256 x 256
    symmetric eigenproblem), with BLAS one thread: 0.5-1.0 s with its default threads on a
    loaded 2-core machine, 18-50 ms with one, the same numbers bit for bit (l1hsv._blas)."""
    with one_blas_thread():
        return np.polynomial.legendre.leggauss(_QUAD_POINTS)


@lru_cache(maxsize=64)
def _mode_integrals(length: float, n: int) -> ModeIntegrals:
    nodes, weights = _gauss_legendre()
    x = 0.5 * length * (nodes + 1.0)
    w = 0.5 * length * weights
    p = phi(x, length, n)
    p2 = phi(x, length, n, derivative=2)
    tip = np.array([length])
    ints = ModeIntegrals(
        n=n,
        length=float(length),
        beta=np.array(eigenvalue_parameters(n)) / length,
        b1=p @ w,
        b2=p @ (w * x),
        K1=(p * w) @ p.T,
        K3=(p2 * w) @ p2.T,
        phi_tip=phi(tip, length, n)[:, 0],
        dphi_tip=phi(tip, length, n, derivative=1)[:, 0],
    )
    for arr in (ints.beta, ints.b1, ints.b2, ints.K1, ints.K3, ints.phi_tip, ints.dphi_tip):
        arr.setflags(write=False)
    return ints
