"""The smooth convex projection operator of the L1 literature (Pomet & Praly 1992;
Hovakimyan & Cao 2010, Definition B.3), compiled.

For a bound ``theta_max`` and ``eps > 0`` the convex function

    f(theta) = ((eps + 1) ||theta||^2 - theta_max^2) / (eps theta_max^2)

is <= 0 on the inner ball ||theta|| <= theta_max/sqrt(1+eps) and equals 1 on ||theta|| = theta_max.
The operator

    Proj(theta, y) = y - grad f grad f^T y f(theta) / ||grad f||^2   if f > 0 and y^T grad f > 0
                   = y                                              otherwise

leaves y unchanged inside the inner ball, removes the outward component of y progressively in the
boundary layer and removes it completely on ||theta|| = theta_max, so theta' = Gamma Proj(theta, y)
keeps theta in ||theta|| <= theta_max for every signal y. For a scalar on an interval [lo, hi] the
same construction is centred on the interval: theta - (lo+hi)/2 with theta_max = (hi-lo)/2.

A fixed-step integrator can step over the boundary when Gamma |y| dt is large; the discrete-time
safeguard :func:`clip_ball` / :func:`clip_interval` puts such a step back onto the set (radially).
:mod:`l1hsv.l1.core` applies it after every step and counts how often it acted.
"""

from __future__ import annotations

import numpy as np

from l1hsv._numba import njit


@njit
def proj_scalar(theta, y, centre, half_width, eps):
    """Proj for a scalar estimate on [centre - half_width, centre + half_width]."""
    d = theta - centre
    # grad f = 2 (eps + 1) d / (eps w^2) has the sign of d, and f > 0 iff (eps + 1) d^2 > w^2:
    # both tests without a division, which the common case (inside the set) never needs
    if d * y <= 0.0:
        return y
    w2 = half_width * half_width
    num = (eps + 1.0) * d * d - w2
    if num <= 0.0:
        return y
    return y * (1.0 - num / (eps * w2))


@njit(inline="always")
def proj_ball_at(theta, o, m, s, x, theta_max, eps, gain, out, o_out):
    """``out[o_out:o_out+m] = gain Proj(theta[o:o+m], s x[:m])`` on the ball
    ||theta||_2 <= theta_max, by offsets: no views, no allocation (a compiled caller that
    inlines this keeps no reference-counted temporaries)."""
    nrm2 = 0.0
    for i in range(m):
        nrm2 += theta[o + i] * theta[o + i]
    tm2 = theta_max * theta_max
    f = ((eps + 1.0) * nrm2 - tm2) / (eps * tm2)
    c = 2.0 * (eps + 1.0) / (eps * tm2)
    ytg = 0.0
    for i in range(m):
        ytg += s * x[i] * c * theta[o + i]
    scale = 0.0
    if f > 0.0 and ytg > 0.0:
        scale = ytg * f / (c * c * nrm2)
    for i in range(m):
        out[o_out + i] = gain * (s * x[i] - c * theta[o + i] * scale)


@njit
def proj_ball_into(theta, y, theta_max, eps, out):
    """Proj for a vector estimate on the ball ||theta||_2 <= theta_max; writes into ``out``."""
    proj_ball_at(theta, 0, theta.shape[0], 1.0, y, theta_max, eps, 1.0, out, 0)
    return out


@njit
def proj_ball(theta, y, theta_max, eps):
    """Proj for a vector estimate (allocating version of :func:`proj_ball_into`)."""
    return proj_ball_into(theta, y, theta_max, eps, np.empty_like(y))


@njit
def convex_f(theta, theta_max, eps):
    """f(theta) of the projection (vector form); f <= 1 is the projection set."""
    nrm2 = 0.0
    for i in range(theta.shape[0]):
        nrm2 += theta[i] * theta[i]
    tm2 = theta_max * theta_max
    return ((eps + 1.0) * nrm2 - tm2) / (eps * tm2)


@njit
def clip_interval(theta, lo, hi):
    """Discrete-time safeguard: the nearest point of [lo, hi]. Returns (value, clipped?)."""
    if theta > hi:
        return hi, True
    if theta < lo:
        return lo, True
    return theta, False


@njit(inline="always")
def clip_ball_at(theta, o, m, theta_max):
    """Discrete-time safeguard: scale ``theta[o:o+m]`` (in place) onto the ball if it left it."""
    nrm2 = 0.0
    for i in range(m):
        nrm2 += theta[o + i] * theta[o + i]
    if nrm2 > theta_max * theta_max:
        s = theta_max / np.sqrt(nrm2)
        for i in range(m):
            theta[o + i] *= s
        return True
    return False


@njit
def clip_ball(theta, theta_max):
    """Discrete-time safeguard: scale theta (in place) onto the ball if it left it."""
    return clip_ball_at(theta, 0, theta.shape[0], theta_max)


@njit
def proj_euler_step_scalar(theta, y, gamma, dt, lo, hi, eps):
    """One explicit Euler step of theta' = gamma Proj(theta, y) on [lo, hi], with the safeguard."""
    centre = 0.5 * (lo + hi)
    half = 0.5 * (hi - lo)
    new = theta + dt * gamma * proj_scalar(theta, y, centre, half, eps)
    return clip_interval(new, lo, hi)[0]


@njit
def proj_euler_step_ball(theta, y, gamma, dt, theta_max, eps):
    """One explicit Euler step of theta' = gamma Proj(theta, y) on the ball, with the safeguard."""
    new = theta + dt * gamma * proj_ball(theta, y, theta_max, eps)
    clip_ball(new, theta_max)
    return new
