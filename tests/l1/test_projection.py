"""Projection operator: invariance through the compiled steps, and the Lyapunov property."""

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from l1hsv.l1 import l1_step
from l1hsv.l1.projection import (
    convex_f,
    proj_ball,
    proj_euler_step_ball,
    proj_euler_step_scalar,
    proj_scalar,
)

from .plants import textbook_design

finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)
unit = st.floats(0.0, 1.0)
eps_s = st.floats(0.01, 2.0)


@settings(max_examples=300, deadline=None)
@given(frac=unit, lo=st.floats(-100, 100), width=st.floats(1e-3, 100),
       ys=st.lists(finite, min_size=1, max_size=50),
       gamma=st.floats(1e-3, 1e5), dt=st.floats(1e-6, 1e-1), eps=eps_s)
def test_scalar_estimate_stays_in_interval(frac, lo, width, ys, gamma, dt, eps):
    hi = lo + width
    th = lo + frac * width
    for y in ys:
        th = proj_euler_step_scalar(th, y, gamma, dt, lo, hi, eps)
        assert lo <= th <= hi


@settings(max_examples=300, deadline=None)
@given(direction=arrays(np.float64, 3, elements=st.floats(-1, 1)), radius=unit,
       theta_max=st.floats(1e-3, 1e3),
       ys=st.lists(arrays(np.float64, 3, elements=finite), min_size=1, max_size=30),
       gamma=st.floats(1e-3, 1e5), dt=st.floats(1e-6, 1e-1), eps=eps_s)
def test_vector_estimate_stays_in_ball(direction, radius, theta_max, ys, gamma, dt, eps):
    nrm = np.linalg.norm(direction)
    th = np.zeros(3) if nrm == 0 else direction / nrm * radius * theta_max
    for y in ys:
        th = proj_euler_step_ball(th, y, gamma, dt, theta_max, eps)
        assert np.linalg.norm(th) <= theta_max * (1 + 1e-12)


@settings(max_examples=300, deadline=None)
@given(direction=arrays(np.float64, 2, elements=st.floats(-1, 1)), radius=unit,
       star_dir=arrays(np.float64, 2, elements=st.floats(-1, 1)), star_r=unit,
       y=arrays(np.float64, 2, elements=finite), eps=eps_s)
def test_projection_lyapunov_property_and_boundary_tangency(direction, radius, star_dir, star_r,
                                                            y, eps):
    """(theta - theta*)^T (Proj(theta, y) - y) <= 0 for theta* in the inner set; on the
    boundary the projected signal has no outward component (the continuous-time invariance)."""
    tm = 2.0
    nd = np.linalg.norm(direction)
    ns = np.linalg.norm(star_dir)
    # a direction whose squared norm is subnormal cannot be normalised accurately (the test's
    # construction, not the projection, would lose the digits)
    assume(nd == 0 or nd > 1e-100)
    assume(ns == 0 or ns > 1e-100)
    th = np.zeros(2) if nd == 0 else direction / nd * radius * tm
    star = np.zeros(2) if ns == 0 else star_dir / ns * star_r * tm / np.sqrt(1 + eps)
    pr = proj_ball(th, y, tm, eps)
    assert (th - star) @ (pr - y) <= 1e-9 * (1 + np.abs(y).max() * tm)
    if nd > 0:
        edge = direction / nd * tm
        assert abs(convex_f(edge, tm, eps) - 1.0) < 1e-9
        assert edge @ proj_ball(edge, y, tm, eps) <= 1e-9 * (1 + np.abs(y).max() * tm)


@settings(max_examples=200, deadline=None)
@given(theta=st.floats(-1, 1), y=finite, eps=eps_s)
def test_scalar_projection_on_boundary_removes_outward_part(theta, y, eps):
    val = proj_scalar(np.sign(theta) * 1.0 if theta != 0 else 1.0, y, 0.0, 1.0, eps)
    side = np.sign(theta) if theta != 0 else 1.0
    assert side * val <= 1e-9 * (1 + abs(y))
    # inside the inner set the operator is the identity
    inner = theta / np.sqrt(1 + eps)
    assert proj_scalar(inner * 0.999, y, 0.0, 1.0, eps) == y


@settings(max_examples=60, deadline=None)
@given(xs=st.lists(arrays(np.float64, 2, elements=st.floats(-1e3, 1e3)), min_size=1, max_size=40),
       r=st.floats(-1e3, 1e3), dt=st.floats(1e-5, 1e-1), log_gamma=st.floats(0, 6))
def test_controller_step_keeps_estimates_in_sets_and_is_deterministic(xs, r, dt, log_gamma):
    d = textbook_design(gamma=10.0**log_gamma)
    p = d.pack()
    state = d.initial_state(xs[0])
    for x in xs:
        new, u, _clips = l1_step(state, x, r, p, dt)
        again, u2, _ = l1_step(state, x, r, p, dt)
        assert np.array_equal(new, again, equal_nan=True) and (u == u2 or np.isnan(u))
        state = new
        if not np.all(np.isfinite(state)):
            break
        parts = d.split_state(state)
        assert np.linalg.norm(parts["theta_hat"]) <= d.theta_bound * (1 + 1e-12)
        assert abs(parts["sigma_hat"]) <= d.sigma_bound
        assert d.omega_bounds[0] <= parts["omega_hat"] <= d.omega_bounds[1]
