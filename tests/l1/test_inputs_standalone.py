"""The L1 library used alone on a plant of one's own, second round: arguments it took that it
should refuse (discrete-time systems, strings of digits, a plant smaller than the design,
mis-sized kernel arguments, a zero input gain), raised untyped, or answered wrongly (the delay
margin of a loop with a high-frequency gain of 1 or more)."""

import math

import control
import numpy as np
import pytest

from l1hsv.errors import DesignError
from l1hsv.l1 import (
    L1Design,
    PiecewiseConstantLaw,
    TransferFilter,
    delay_margin_tf,
    design_check,
    l1_clip,
    l1_control,
    l1_deriv,
    l1_norm,
    l1_step,
    loop_transfer,
    performance_bounds,
    r0_linf,
    simulate,
    simulate_reference_system,
    stability_condition,
    time_delay_margin,
)
from tests.l1.plants import textbook_design


def _msd(**changes) -> L1Design:
    """A mass-spring-damper reference model, one input, D(s) = 1/s."""
    kw = dict(Am=[[0.0, 1.0], [-4.0, -2.8]], b=[0.0, 1.0], c=[1.0, 0.0], Q=np.eye(2),
              gamma_theta=1e3, gamma_sigma=1e3, gamma_omega=1e3, D=([1.0], [1.0, 0.0]),
              k=20.0, theta_bound=1.0, sigma_bound=10.0, omega_bounds=(0.5, 1.5))
    kw.update(changes)
    return L1Design(**kw)


def _field(exc_info) -> str:
    return exc_info.value.field


# ---- discrete-time systems ----------------------------------------------------------------
def test_discrete_time_systems_are_refused_everywhere():
    with pytest.raises(DesignError) as e:
        l1_norm(control.tf([1.0], [1.0, 0.9], 0.1))  # read as 1/(s + 0.9): 1.11 for 10
    assert _field(e) == "sys" and "discrete-time" in str(e.value)
    with pytest.raises(DesignError) as e:
        _msd(D=control.tf([1.0], [1.0, 0.5], 0.1))
    assert _field(e) == "D"
    with pytest.raises(DesignError) as e:
        TransferFilter.from_any(control.tf([1.0], [1.0, 0.5], True))
    assert _field(e) == "D"
    plant = control.ss(0.5 * np.eye(2), [[0.0], [1.0]], np.eye(2), 0.0, 0.1)
    with pytest.raises(DesignError) as e:
        simulate(_msd(), plant, 1.0, 0.01, [1.0, 0.0])
    assert _field(e) == "plant"
    # continuous systems as before
    assert l1_norm(control.tf([1.0], [1.0, 2.0])).value == pytest.approx(0.5, rel=1e-6)


# ---- strings of digits, None, wrong kinds ---------------------------------------------------
@pytest.mark.parametrize("call, field", [
    (lambda: _msd(Am=[["0", 1.0], [-4.0, -2.8]]), "Am"),
    (lambda: _msd(b=["0", "1"]), "b"),
    (lambda: _msd(theta0=["0.1"]), "theta0"),
    (lambda: _msd(Am=None), "Am"),
    (lambda: _msd(regressor=np.array(["state", "x"])), "regressor"),
    (lambda: TransferFilter(("1",), (1.0, 0.0)), "D.num"),
    (lambda: l1_norm((np.array([[-1.0]]), ["1"], [1.0], 0.0)), "sys"),
    (lambda: l1_norm(None), "sys"),
    (lambda: l1_norm([[-1.0]]), "sys"),
    (lambda: l1_norm(control.tf([1.0, 0.0, 0.0], [1.0, 1.0])), "sys"),       # improper
    (lambda: time_delay_margin(_msd(), theta=["0.1", "0"]), "theta"),
    (lambda: performance_bounds(_msd(theta_bound=0.01), 0.1, 1.0, x0=["1", "0"]), "x0"),
    (lambda: simulate(_msd(), lambda t, x, u: -x, 1.0, 0.01, ["1", "0"]), "x0"),
    (lambda: _msd().replace(bogus=1.0), "bogus"),
    (lambda: _msd().pack([]), "law"),
])
def test_wrong_kinds_are_refused_by_name(call, field):
    with pytest.raises(DesignError) as e:
        call()
    assert _field(e) == field


@pytest.mark.parametrize("func", [stability_condition, time_delay_margin, loop_transfer,
                                  design_check])
def test_analysis_functions_name_a_missing_design(func):
    with pytest.raises(DesignError) as e:
        func(None)
    assert _field(e) == "design" and "NoneType" in str(e.value)
    with pytest.raises(DesignError):
        r0_linf(None, [1.0, 0.0])
    with pytest.raises(DesignError):
        performance_bounds(None, 0.1, 1.0)


@pytest.mark.parametrize("kw, field", [
    ({"rtol": 0.0}, "rtol"), ({"rtol": -1.0}, "rtol"), ({"rtol": "1e-6"}, "rtol"),
    ({"rtol": math.nan}, "rtol"), ({"atol": -1.0}, "atol"),
    ({"max_refinements": 2.5}, "max_refinements"), ({"max_refinements": 0}, "max_refinements"),
])
def test_l1_norm_tolerances_are_checked(kw, field):
    with pytest.raises(DesignError) as e:
        l1_norm(control.tf([1.0], [1.0, 1.0]), **kw)
    assert _field(e) == field


# ---- the input gain omega -------------------------------------------------------------------
@pytest.mark.parametrize("omega", ["a", None, True, "1", 0, 0.0, math.nan])
def test_input_gain_is_a_nonzero_number(omega):
    d = _msd()
    for call in (lambda: d.C0(omega), lambda: d.C_ss(omega), lambda: d.G_ss(omega),
                 lambda: time_delay_margin(d, omega=omega),
                 lambda: simulate_reference_system(d, lambda t, x: 0.0, omega, 1.0, 0.01,
                                                   [0.0, 0.0])):
        with pytest.raises(DesignError) as e:
            call()
        assert _field(e) == "omega"
    assert d.C0(-1.0) == pytest.approx(1.0)      # C(0) of the realisation, any sign


# ---- the library's simulator ----------------------------------------------------------------
def test_a_plant_smaller_than_the_design_needs_its_measurement():
    d = _msd()
    with pytest.raises(DesignError) as e:          # it measured a made-up 0 for state 2
        simulate(d, lambda t, x, u: -x + u, 1.0, 0.01, [0.5])
    assert _field(e) == "x0" and "measure" in str(e.value)


def test_an_lti_plant_refuses_a_measure_it_would_ignore():
    plant = control.ss([[0.0, 1.0], [-4.0, -2.8]], [[0.0], [1.0]], np.eye(2), 0.0)
    with pytest.raises(DesignError) as e:
        simulate(_msd(), plant, 0.01, 0.01, [1.0, 2.0], measure=[[0.0, 1.0], [1.0, 0.0]])
    assert _field(e) == "measure"


@pytest.mark.parametrize("rhs", [
    lambda t, x, u: 0.0,                  # broadcast over the state: a frozen plant, "ok"
    lambda t, x, u: np.zeros(3),          # one entry too many
    lambda t, x, u: None,
    lambda t, x, u: np.array([math.nan, 0.0]),
    lambda t, x, u: 1 / 0,                # the user's own error, named
    lambda t, x, u: [0.0, 0.0],           # a list: it failed inside the compiled RK4 stages
])
def test_the_plant_rhs_output_is_checked(rhs):
    with pytest.raises(DesignError) as e:
        simulate(_msd(), rhs, 0.1, 0.01, [0.5, 0.0])
    assert _field(e) == "plant"


@pytest.mark.parametrize("f", [lambda t, x: None, lambda t, x: np.zeros(2),
                               lambda t, x: math.nan, lambda t, x: "1",
                               lambda t, x: np.complex128(0.1)])   # its imaginary part dropped
def test_the_reference_systems_uncertainty_is_checked(f):
    with pytest.raises(DesignError) as e:
        simulate_reference_system(_msd(), f, 1.0, 0.1, 0.01, [0.0, 0.0])
    assert _field(e) == "f"


def test_a_run_too_short_for_one_step_suggests_one_length():
    with pytest.raises(DesignError) as e:
        simulate(_msd(), lambda t, x, u: -x, 0.1, 1.0, [0.0, 0.0])
    assert "1 s or 1 s" not in str(e.value) and "give e.g. 1 s" in str(e.value)


# ---- the exported compiled kernels ----------------------------------------------------------
def test_the_exported_kernels_check_their_sizes():
    d = _msd()
    p, z = d.pack(), d.initial_state()
    u0 = l1_deriv(z, np.zeros(2), 1.0, p)[1]
    assert math.isfinite(u0)
    for call, field in [
        (lambda: l1_deriv(np.zeros(z.size + 1), np.zeros(2), 1.0, p), "x_l1"),  # read past
        (lambda: l1_step(z, np.zeros(3), 1.0, p, 0.01), "x"),
        (lambda: l1_step(z, np.zeros(1), 1.0, p, 0.01), "x"),
        (lambda: l1_control(z, p[:-1]), "p"),
        (lambda: l1_clip(z[:-1], p), "x_l1"),
        (lambda: l1_control(z, p[:5]), "p"),
    ]:
        with pytest.raises(DesignError) as e:
            call()
        assert _field(e) == field
    law = PiecewiseConstantLaw(d, 0.01)
    from l1hsv.l1 import pc_sample
    with pytest.raises(DesignError):
        pc_sample(law.initial_state()[:-1], np.zeros(2), law.pack())
    assert pc_sample(law.initial_state(), np.zeros(2), law.pack()).shape == (law.state_size(),)


# ---- the delay margin of a loop given as num/den ----------------------------------------------
def test_delay_margin_tf_checks_its_polynomials():
    for num, den, field in [(None, [1.0, 1.0], "num"), ([math.nan], [1.0, 1.0], "num"),
                            ("a", [1.0, 1.0], "num"), ([1.0], [0.0], "den"),
                            ([[1.0]], [1.0, 1.0], "num"), ([1.0, 0.0, 0.0], [1.0, 1.0], "num")]:
        with pytest.raises(DesignError) as e:
            delay_margin_tf(num, den)
        assert _field(e) == field


def test_a_high_frequency_gain_of_one_or_more_tolerates_no_delay():
    # 1 + 2 e^{-s tau} = 0 has roots of real part ln(2)/tau > 0 for every tau > 0
    assert delay_margin_tf([2.0], [1.0]).time_delay_margin_s == 0.0
    assert delay_margin_tf([1.0, 3.0], [1.0, 1.0]).time_delay_margin_s == 0.0
    # |L(inf)| < 1 and no crossover: any delay (a gain 0.5 never reaches 0 dB)
    assert delay_margin_tf([0.5], [1.0]).time_delay_margin_s == math.inf
    # an integrator k/s: pi / (2 k)
    assert delay_margin_tf([4.0], [1.0, 0.0]).time_delay_margin_s == pytest.approx(math.pi / 8)
    # no loop at all: stable or not by its own poles (a pole at +1 read stable, margin inf)
    unstable = delay_margin_tf([0.0], [1.0, -1.0])
    assert not unstable.closed_loop_stable and unstable.time_delay_margin_s == 0.0
    assert delay_margin_tf([0.0], [1.0, 1.0]).time_delay_margin_s == math.inf


# ---- design_check's optional arguments, performance_bounds' F -------------------------------
def test_design_check_wants_the_bounds_arguments_together():
    d = _msd(theta_bound=0.01)
    with pytest.raises(DesignError) as e:
        design_check(d, L2=0.1)
    assert _field(e) == "r_max"
    with pytest.raises(DesignError) as e:
        design_check(d, r_max=1.0)
    assert _field(e) == "L2"
    with pytest.raises(DesignError) as e:
        design_check(d, x0=[1.0, 0.0])
    assert _field(e) == "x0"
    with pytest.raises(DesignError) as e:
        design_check(d, gamma_margin=-1.0)
    assert _field(e) == "gamma_margin"
    assert design_check(d, 0.1, 1.0).bounds is not None
    failing = design_check(_msd(theta_bound=50.0), 0.1, 1.0)
    assert failing.bounds is None and any("bounds of (7)" in w for w in failing.warnings)


def test_performance_bounds_names_F():
    d = _msd(theta_bound=0.01)
    for F in (control.tf([1.0], [1.0, -1.0]),                           # unstable
              control.ss(np.zeros((0, 0)), np.zeros((0, 2)), np.zeros((1, 0)), [[1.0, 1.0]]),
              control.tf([1.0], [1.0, 1.0], 0.1)):
        with pytest.raises(DesignError) as e:
            performance_bounds(d, 0.1, 1.0, F=F)
        assert _field(e) == "F"


# ---- the piecewise-constant law ---------------------------------------------------------------
def test_piecewise_law_checks_its_nominal_gain_state_and_period():
    d = textbook_design(regressor="state", predictor_gain=0.0)
    with pytest.raises(DesignError) as e:       # 100 for a set [0.5, 1.5] tracked 0.27 of r
        PiecewiseConstantLaw(d, 1e-3, omega0=100.0)
    assert _field(e) == "omega0"
    law = PiecewiseConstantLaw(d, 1e-3)
    with pytest.raises(DesignError) as e:
        law.initial_state([1.0, 2.0, 3.0])
    assert _field(e) == "x0"
    with pytest.raises(DesignError) as e:
        law.initial_state("a")
    assert _field(e) == "x0"
    for ts in (1e-310, 5e-324, 1e6):       # a gain beyond any double; none; zero
        with pytest.raises(DesignError) as e:
            PiecewiseConstantLaw(d, ts)
        assert _field(e) == "Ts"


def test_the_reference_systems_uncertainty_may_be_any_real_scalar():
    for f in (lambda t, x: 0.1, lambda t, x: np.float32(0.1), lambda t, x: np.array(0.1),
              lambda t, x: 1):
        t, x, u = simulate_reference_system(_msd(), f, 1.0, 0.1, 0.01, [0.0, 0.0])
        assert np.all(np.isfinite(x))
