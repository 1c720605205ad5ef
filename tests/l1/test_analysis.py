"""L1 norm against closed forms, Lyapunov equation, k_g, C(0), delay margin."""

import time

import control
import numpy as np
import pytest

from l1hsv.l1 import (
    delay_margin_tf,
    l1_norm,
    loop_transfer,
    performance_bounds,
    stability_condition,
    time_delay_margin,
)
from l1hsv.l1.design import L1Design

from .plants import textbook_design

RTOL = 1e-4  # chosen: 100 times l1_norm's default rtol (1e-6, the tail of its grid)


def _first_order(a):
    return (np.array([[-a]]), np.array([[1.0]]), np.array([[1.0]]), np.zeros((1, 1)))


def _second_order(zeta, wn):
    a = np.array([[0.0, 1.0], [-wn**2, -2 * zeta * wn]])
    return a, np.array([[0.0], [wn**2]]), np.array([[1.0, 0.0]]), np.zeros((1, 1))


def _second_order_exact(zeta):
    # int_0^inf |wn/sqrt(1-z^2) e^{-z wn t} sin(wd t)| dt = coth(pi z / (2 sqrt(1 - z^2)))
    return 1.0 / np.tanh(np.pi * zeta / (2.0 * np.sqrt(1.0 - zeta**2)))


@pytest.mark.parametrize("a", [1e-2, 0.5, 1.0, 7.0, 300.0])
def test_l1_norm_first_order(a):
    l1_norm(_first_order(a))  # warm (compilation)
    t0 = time.perf_counter()
    res = l1_norm(_first_order(a))
    elapsed = time.perf_counter() - t0
    assert abs(res.value - 1.0 / a) <= RTOL / a
    assert elapsed < 1.0


@pytest.mark.parametrize(("zeta", "wn"), [(0.05, 10.0), (0.1, 1.0), (0.3, 50.0), (0.7, 2.0)])
def test_l1_norm_underdamped_second_order(zeta, wn):
    l1_norm(_second_order(zeta, wn))
    t0 = time.perf_counter()
    res = l1_norm(_second_order(zeta, wn))
    elapsed = time.perf_counter() - t0
    exact = _second_order_exact(zeta)
    assert abs(res.value - exact) <= RTOL * exact
    assert elapsed < 1.0


def test_l1_norm_accepts_control_objects_and_feedthrough():
    sys = control.tf([1.0], [1.0, 2.0]) + 0.25  # 1/(s+2) + 0.25: norm 0.5 + 0.25
    assert l1_norm(sys).value == pytest.approx(0.75, rel=RTOL)


def test_l1_norm_mimo_is_max_row_sum():
    a = np.diag([-1.0, -4.0])
    b = np.eye(2)
    c = np.array([[1.0, 1.0], [0.0, 2.0]])
    res = l1_norm((a, b, c, np.zeros((2, 2))))
    assert res.per_row == pytest.approx((1.0 + 0.25, 0.5), rel=RTOL)
    assert res.value == pytest.approx(1.25, rel=RTOL)


def test_l1_norm_takes_1d_b_and_c_as_column_and_row():
    """exp(-t) - exp(-2t) + 2 exp(-5t) >= 0: its L1 norm is its integral, 1 - 1/2 + 2/5 = 0.9.
    With 1-D b and c (as L1Design takes them) the norm was 4.0: b taken as a row, the kernel
    reading past the arrays. Shapes that do not fit are a typed error, naming sys."""
    a = np.diag([-1.0, -2.0, -5.0])
    b, c = np.array([1.0, -1.0, 2.0]), np.ones(3)
    for sys in ((a, b, c, 0.0), (a, b[:, None], c[None, :], np.zeros((1, 1))),
                (a, b, c[None, :], 0.0)):
        assert l1_norm(sys).value == pytest.approx(0.9, rel=RTOL)
    from l1hsv.errors import DesignError

    for bad in ((a, np.ones(2), c, 0.0), (a, b, np.ones(4), 0.0), (a, b, c, np.zeros((2, 2))),
                (a, b, c)):
        with pytest.raises(DesignError, match="sys"):
            l1_norm(bad)


def test_l1_norm_unstable_is_typed_error():
    with pytest.raises(ValueError, match="sys"):
        l1_norm(_first_order(-1.0))


def test_G_with_integrator_filter_is_stable_and_matches_closed_form():
    # scalar A_m = -a, b = a, D = 1/s: G(s) = a s / ((s + a)(s + k)), g(t) has one sign change
    a, k = 2.0, 20.0
    d = L1Design(Am=[[-a]], b=[a], c=[1.0], Q=[[1.0]], gamma_theta=1, gamma_sigma=1,
                 gamma_omega=1, D=([1.0], [1.0, 0.0]), k=k, theta_bound=1, sigma_bound=1,
                 omega_bounds=(0.5, 1.5))
    assert np.all(np.linalg.eigvals(d.G_ss()[0]).real < 0)
    # g(t) = a/(k-a) (k e^{-kt} - a e^{-at}); zero at t* = ln(k/a)/(k-a)
    ts = np.log(k / a) / (k - a)
    pos = a / (k - a) * ((1 - np.exp(-k * ts)) - (1 - np.exp(-a * ts)))
    exact = 2 * pos  # int g = G(0) = 0, so negative part equals positive part
    assert stability_condition(d).G_l1_norm == pytest.approx(exact, rel=RTOL)


def test_lyapunov_and_kg_pitch():
    d = L1Design(Am=[[0, 1], [-400, -40]], b=[0, -11], c=[1, 0], Q=np.eye(2),
                 gamma_theta=3e4, gamma_sigma=3e4, gamma_omega=3e4, D=([1.0], [1.0, 0.0]),
                 k=20, theta_bound=1, sigma_bound=1, omega_bounds=(0.5, 1.5))
    assert d.lyapunov_residual <= 1e-10
    assert np.all(np.linalg.eigvalsh(d.P) > 0)
    assert d.k_g == pytest.approx(-400.0 / 11.0, rel=1e-14)
    assert d.C0() == pytest.approx(1.0, abs=1e-12)


def test_C0_first_order_filter():
    d = L1Design(Am=[[-0.06]], b=[0.06], c=[1], Q=[[1]], gamma_theta=1, gamma_sigma=1,
                 gamma_omega=1, D=([0.12], [1.0, 0.12]), k=1.0, theta_bound=1, sigma_bound=1,
                 omega_bounds=(0.5, 1.5))
    assert d.C0() == pytest.approx(0.5, rel=1e-12)  # k D(0)/(1 + k D(0)), D(0) = 1


def test_delay_margin_integrator_loop_closed_form():
    # L = k/s: crossover k, phase margin 90 deg, tau = pi/(2k)
    res = delay_margin_tf([20.0], [1.0, 0.0])
    assert res.crossover_rad_s == pytest.approx((20.0,))
    assert res.time_delay_margin_s == pytest.approx(np.pi / 40.0, rel=1e-10)


def test_delay_margin_no_crossover_is_inf():
    res = delay_margin_tf([0.12], [1.0, 0.12])
    assert res.time_delay_margin_s == float("inf")


def test_delay_margin_agrees_with_python_control():
    d = textbook_design()
    num, den = loop_transfer(d, theta=[3.0, -2.0])
    ours = delay_margin_tf(num, den)
    _gm, pm, _sm, _wpc, wgc, _wms = control.stability_margins(control.tf(num, den))
    assert ours.crossover_rad_s[0] == pytest.approx(wgc, rel=1e-6)
    assert ours.time_delay_margin_s == pytest.approx(np.radians(pm) / wgc, rel=1e-6)


def test_loop_transfer_nominal_is_kD_and_matches_delayed_closed_loop():
    d = textbook_design()
    num, den = loop_transfer(d)
    assert np.allclose(num, [60.0]) and np.allclose(den, [1.0, 0.0])
    # with theta: L(s) = k D / (1 - theta^T H); 1 + L(s) zeros = reference-system poles
    th = np.array([3.0, -2.0])
    num, den = loop_transfer(d, theta=th)
    cl = np.roots(np.polyadd(den, num))
    # direct: plant x' = (A_m + b th^T) x + b u_p, controller x_D' = omega u_p + th^T x (D=1/s),
    # u = -k x_D, loop closed u_p = u
    a = np.zeros((3, 3))
    a[:2, :2] = d.Am + np.outer(d.b, th)
    a[:2, 2] = -d.k * d.b
    a[2, :2] = th
    a[2, 2] = -d.k
    assert np.sort_complex(cl) == pytest.approx(np.sort_complex(np.linalg.eigvals(a)), rel=1e-8)


def test_time_delay_margin_object():
    d = textbook_design()
    res = time_delay_margin(d)
    assert res.time_delay_margin_s == pytest.approx(np.pi / 120.0, rel=1e-10)


def test_performance_bounds_formula():
    d = textbook_design()
    pb = performance_bounds(d, L2=0.5, r_max=1.0, x0=[0.2, 0.0], gamma_margin=0.1)
    lam = pb.G_l1_norm * d.theta_l1_bound
    expect = (pb.G_l1_norm * 0.5 + pb.HCkg_l1_norm * 1.0 + pb.r0_linf) / (1 - lam)
    assert pb.rho_r == pytest.approx(expect, rel=1e-12)
    assert pb.r0_linf >= 0.2  # sup of ||e^{A t} x0||_inf includes t = 0
    assert pb.rho_u == pytest.approx(pb.rho_ur + 0.1)
    assert pb.sigma_bound_required == pytest.approx(0.5)  # omega centre 1, F = 1
    # F as a static gain, as the docstring allows (it raised a TypeError), equals F as a tf
    static = performance_bounds(d, L2=0.5, r_max=1.0, x0=[0.2, 0.0], F=0.8)
    as_tf = performance_bounds(d, L2=0.5, r_max=1.0, x0=[0.2, 0.0], F=control.tf([0.8], [1.0]))
    assert static.filter_l1_norm == pytest.approx(as_tf.filter_l1_norm, rel=1e-12)
    assert static.sigma_bound_required == pytest.approx(as_tf.sigma_bound_required, rel=1e-12)
