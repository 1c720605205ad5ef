"""Closed loop on the textbook plant: Gamma trend, reference system, piecewise law, determinism."""

import math
from itertools import pairwise

import control
import numpy as np
import pytest

from l1hsv.l1 import (
    PiecewiseConstantLaw,
    simulate,
    simulate_reference_system,
    stability_condition,
    zoh_matrices,
)

from .plants import OMEGA, open_loop_plant, plant, step_reference, textbook_design, uncertainty

T_FINAL = 10.0
DT = 5e-4


@pytest.fixture(scope="module")
def reference():
    d = textbook_design()
    _t, x, u = simulate_reference_system(d, uncertainty, OMEGA, T_FINAL, DT, [0.0, 0.0],
                                         r=step_reference)
    return x, u


@pytest.fixture(scope="module")
def gamma_sweep(reference):
    x_ref, _ = reference
    rows = []
    for gamma in (1e1, 1e2, 1e3, 1e4):
        res = simulate(textbook_design(gamma), plant, T_FINAL, DT, [0.0, 0.0], r=step_reference)
        assert res.status == "ok"
        rows.append((gamma, np.abs(res.x_tilde).max(), np.abs(res.x - x_ref).max(),
                     res.clip_count))
    return rows


def test_design_satisfies_l1_condition():
    assert stability_condition(textbook_design()).satisfied


def test_predictor_error_shrinks_with_gamma(gamma_sweep):
    errs = [row[1] for row in gamma_sweep]
    # theory: ||x_tilde||_Linf <= const / sqrt(Gamma); demand at least a factor 2 per decade
    for a, b in pairwise(errs):
        assert b < a / 2.0
    assert errs[-1] < errs[0] / 30.0  # three decades: sqrt(1000) = 31.6
    # the continuous projection alone kept the estimates inside (safeguard never acted)
    assert all(row[3] == 0 for row in gamma_sweep)


def test_closed_loop_approaches_reference_system(gamma_sweep):
    devs = [row[2] for row in gamma_sweep]
    for a, b in pairwise(devs):
        assert b < a
    assert devs[-1] < 1e-3


def test_rk4_converges_at_fourth_order_with_smooth_reference():
    """Halving dt: differences fall ~16x (RK4); with Gamma = 1e4 the adaptive loop is resolved.
    (With the step reference the order drops to 1: a jump at a grid point enters the last stage.)
    """
    d = textbook_design(1e4)
    runs = [simulate(d, plant, 5.0, h, [0.1, 0.0], r=1.0).x for h in (1e-3, 5e-4, 2.5e-4)]
    d1 = np.abs(runs[0] - runs[1][::2]).max()
    d2 = np.abs(runs[1] - runs[2][::2]).max()
    assert d1 < 1e-6
    assert d1 / d2 > 8.0


def test_both_laws_stabilise_the_unstable_plant():
    d = textbook_design(1e4)
    from scipy.integrate import solve_ivp

    free = solve_ivp(lambda t, x: open_loop_plant.py_func(t, x, 0.0), (0.0, 2 * T_FINAL),
                     [0.01, 0.0], rtol=1e-8, atol=1e-12)
    assert np.abs(free.y).max() > 100 * 0.01  # unstable without control
    law = PiecewiseConstantLaw(d, Ts=1e-3)
    for ctrl in (d, law):
        res = simulate(ctrl, plant, T_FINAL * 2, DT, [0.01, 0.0], r=step_reference)
        assert res.status == "ok"
        assert np.abs(res.x).max() < 1.2
        tail = res.t > T_FINAL * 2 - 5.0
        assert np.abs(res.x[tail, 0] - 1.0).max() < 0.01  # tracks r = 1 (C(0) = 1)


def test_simulation_is_deterministic():
    d = textbook_design(1e3)
    a = simulate(d, plant, 2.0, DT, [0.1, 0.0], r=step_reference)
    b = simulate(d, plant, 2.0, DT, [0.1, 0.0], r=step_reference)
    assert np.array_equal(a.x, b.x) and np.array_equal(a.u, b.u)


def test_python_rhs_and_lti_plant_paths_agree():
    d = textbook_design(1e3)
    # LTI plant with a constant matched uncertainty theta^T x, theta = [2, -2], as StateSpace
    th = np.array([2.0, -2.0])
    a = d.Am + np.outer(d.b, th)
    sys = control.ss(a, (OMEGA * d.b)[:, None], np.eye(2), np.zeros((2, 1)))

    def rhs(t, x, u):
        return a @ x + OMEGA * d.b * u

    r1 = simulate(d, sys, 1.0, 1e-3, [0.1, 0.0], r=1.0)
    r2 = simulate(d, rhs, 1.0, 1e-3, [0.1, 0.0], r=1.0)
    assert np.abs(r1.x - r2.x).max() < 1e-12


def test_piecewise_zoh_gain_is_deadbeat():
    d = textbook_design()
    law = PiecewiseConstantLaw(d, Ts=0.01)
    x_tilde0 = np.array([0.3, -0.7])
    sigma = law.gain @ x_tilde0
    ead, phi = law.zoh
    # error dynamics x_tilde' = A_m x_tilde + Bbar sigma, sigma constant over one period
    x_end = ead @ x_tilde0 + phi @ (law.Bbar @ sigma)
    assert np.abs(x_end).max() < 1e-12
    # ZOH matrices against python-control's discretisation
    sysd = control.c2d(control.ss(d.Am, np.eye(2), np.eye(2), 0), 0.01, method="zoh")
    e2, p2 = zoh_matrices(d.Am, 0.01)
    assert np.allclose(sysd.A, e2, atol=1e-14) and np.allclose(sysd.B, p2, atol=1e-14)


def test_piecewise_needs_multiple_of_dt():
    from l1hsv.errors import DesignError

    with pytest.raises(DesignError, match="dt"):
        simulate(PiecewiseConstantLaw(textbook_design(), Ts=1.5e-3), plant, 1.0, 1e-3, [0, 0])


def test_the_piecewise_law_names_its_own_state():
    """x' = x + 0.6 u + 0.5 under the piecewise law: its matched estimate is ``sigma_hat`` (it
    came out as the unmatched slot, 0, with the estimate inside ``x_filter``), close to the
    true matched uncertainty 3 x + 0.5 - 0.4 u at the end (measured: 4.5065 against 4.5155)."""
    from numba import njit

    from l1hsv.l1 import L1Design

    @njit(cache=False)
    def scalar_plant(t, x, u):
        dx = np.empty(1)
        dx[0] = x[0] + 0.6 * u + 0.5
        return dx

    d = L1Design(Am=-2.0, b=1.0, c=1.0, Q=1.0, gamma_theta=1e3, gamma_sigma=1e3,
                 gamma_omega=1e3, D=([1.0], [1.0, 0.0]), k=20.0, theta_bound=5.0,
                 sigma_bound=20.0, omega_bounds=(0.3, 1.5), omega0=1.0)
    res = simulate(PiecewiseConstantLaw(d, Ts=1e-3), scalar_plant, 3.0, 1e-3, [0.0], r=1.0)
    parts = res.controller
    assert set(parts) == {"x_hat", "sigma_um_hat", "sigma_hat", "omega_hat", "x_filter"}
    assert parts["x_filter"].shape == (res.t.size, 1)           # D(s) = 1/s: one state
    true = 3 * res.x[-1, 0] + 0.5 - 0.4 * res.u[-1]
    assert parts["sigma_hat"][-1] == pytest.approx(true, rel=0.01)
    assert np.all(parts["sigma_um_hat"] == 0.0)                 # n = 1: no unmatched direction


@pytest.mark.parametrize("dt,t_final", [(0.0, 1.0), (1e-3, math.inf), ("x", 1.0)])
def test_a_bad_step_or_horizon_is_a_design_error(dt, t_final):
    from l1hsv.errors import DesignError

    for ctrl in (textbook_design(), PiecewiseConstantLaw(textbook_design(), Ts=1e-3)):
        with pytest.raises(DesignError, match="dt and t_final"):
            simulate(ctrl, plant, t_final, dt, [0.0, 0.0])
