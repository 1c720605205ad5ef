"""The L1 library alone, on designs and arguments of a user's own (found by trying the library
as a new user would): what it refused that it should take, took that it should refuse, and
raised untyped."""

import copy
import math
import pickle

import numpy as np
import pytest
import scipy.linalg

from l1hsv.errors import DesignError
from l1hsv.l1 import L1Design, PiecewiseConstantLaw
from l1hsv.l1.analysis import (
    design_check,
    l1_norm,
    performance_bounds,
    stability_condition,
    time_delay_margin,
)
from l1hsv.l1.sim import simulate, simulate_reference_system


def _scalar(**changes):
    base = dict(Am=[[-1.0]], b=[1.0], c=[1.0], Q=[[1.0]], gamma_theta=1.0, gamma_sigma=1.0,
                gamma_omega=1.0, D=([1.0], [1.0, 0.0]), k=1.0, theta_bound=0.01,
                sigma_bound=1.0, omega_bounds=(0.5, 1.5))
    base.update(changes)
    return L1Design(**base)


def _brute_l1(sys, t_end, n):
    """int_0^t_end |c e^{At} b| dt by the trapezoid rule on n intervals (exact propagation)."""
    a, b, c, _ = sys
    h = t_end / n
    e = scipy.linalg.expm(np.asarray(a) * h)
    x = np.asarray(b, dtype=float)[:, 0].copy()
    c = np.asarray(c, dtype=float)[0]
    g = np.empty(n + 1)
    for i in range(n + 1):
        g[i] = c @ x
        x = e @ x
    return float(np.sum(np.abs(g[:-1]) + np.abs(g[1:])) * h / 2)


def test_the_l1_norm_of_a_third_order_filter_design_is_computed_not_refused():
    """An integrator times a third-order low-pass: the filter's canonical form has
    lambda_max(P) = 4e8, and the step budget refused it as too stiff (3.8e12 steps); the norm
    does not depend on the basis. Against a brute-force impulse integral."""
    wc = 30.0
    d = _scalar(Am=[[-1.0]], D=([wc**3], np.poly([0, -wc, -wc, -wc])), k=10.0,
                theta_bound=0.5)
    value = l1_norm(d.G_ss()).value
    assert value == pytest.approx(_brute_l1(d.G_ss(), 40.0, 400_000), rel=1e-5)
    check = design_check(d)
    assert check.G_l1_norm == value and check.lambda_condition["satisfied"]


def test_a_filter_unstable_inside_the_input_gain_set_is_refused():
    """C(s) stable at omega = 0.5, 1 and 1.5 (the three gains checked) but unstable at
    0.6-0.9: a pole crosses the imaginary axis at omega = 0.572."""
    d_bad = ([44.51, 9.229, 1417.06], [1.0, 1.4238, 31.781, 37.62, 6.2625])
    with pytest.raises(DesignError, match=r"imaginary axis .* w = 0\.57") as exc:
        _scalar(D=d_bad)
    assert exc.value.field == "D"
    for w in (0.5, 1.0, 1.5):        # the ends and the nominal are stable: the old checks' view
        from l1hsv.l1.filters import TransferFilter, closed_filter

        a = closed_filter(TransferFilter(*d_bad), 1.0, w)[0]
        assert np.all(np.linalg.eigvals(a).real < 0)
    assert _scalar(D=d_bad, omega_bounds=(1.2, 1.5)).omega_bounds == (1.2, 1.5)  # none inside


@pytest.mark.parametrize("changes, field", [
    ({"Am": "abc"}, "Am"), ({"Am": [[1, 2], [3]]}, "Am"), ({"Am": [[-1 + 1j]]}, "Am"),
    ({"b": "x"}, "b"), ({"theta0": "a"}, "theta0"), ({"sigma0": None}, "sigma0"),
    ({"sigma0": [1, 2]}, "sigma0"), ({"omega0": "a"}, "omega0"), ({"provenance": 5},
                                                                  "provenance"),
    ({"gamma_theta": "100"}, "gamma_theta"), ({"gamma_theta": True}, "gamma_theta"),
    ({"D": ([1 + 1j], [1, 0])}, "D.num"), ({"D": (("a",), (1, 0))}, "D.num")])
def test_bad_fields_are_design_errors_naming_them(changes, field):
    with pytest.raises(DesignError) as exc:
        _scalar(**changes)
    assert exc.value.field == field


def test_a_filter_of_several_inputs_or_outputs_is_refused():
    import control

    with pytest.raises(DesignError, match="1 input, 1 output") as exc:
        _scalar(D=control.tf([[[1.0], [1.0]], [[1.0], [1.0]]],
                             [[[1.0, 0.0], [1.0, 0.0]], [[1.0, 0.0], [1.0, 0.0]]]))
    assert exc.value.field == "D"


def test_a_design_pickles_and_deep_copies():
    """Its read-only provenance mapping could not be pickled: no design for a worker process."""
    d = _scalar(provenance={"k": "chosen: a test"})
    for again in (pickle.loads(pickle.dumps(d)), copy.deepcopy(d)):
        assert again == d and dict(again.provenance) == {"k": "chosen: a test"}


@pytest.mark.parametrize("call, field", [
    (lambda d: performance_bounds(d, -1.0, 1.0), "L2"),
    (lambda d: performance_bounds(d, 1.0, -1.0), "r_max"),
    (lambda d: performance_bounds(d, float("nan"), 1.0), "L2"),
    (lambda d: performance_bounds(d, 1.0, 1.0, gamma_margin=float("nan")), "gamma_margin"),
    (lambda d: performance_bounds(d, 1.0, 1.0, x0=[1, 2, 3]), "x0"),
    (lambda d: performance_bounds(d, 1.0, 1.0, F="a"), "F"),
    (lambda d: design_check(d, L2=-5.0, r_max=1.0), "L2"),
    (lambda d: stability_condition(d, float("nan")), "omega"),
    (lambda d: stability_condition(d, -1.0), "omega"),
    (lambda d: time_delay_margin(d, [1.0, 2.0]), "theta"),
    (lambda d: time_delay_margin(d, [float("nan")]), "theta"),
    (lambda d: l1_norm(([[float("nan")]], [1.0], [1.0], 0.0)), "sys"),
    (lambda d: l1_norm(([[-1.0 + 1j]], [1.0], [1.0], 0.0)), "sys")])
def test_bad_check_arguments_are_design_errors_naming_them(call, field):
    """Negative L2 gave sigma_bound_required = -1 (and "ok"); nan gave nan bounds; the others
    raised numpy's or python-control's errors, or blamed an argument never given."""
    with pytest.raises(DesignError) as exc:
        call(_scalar())
    assert exc.value.field == field


def test_a_design_checks_unbounded_margin_is_a_float_as_everywhere_else():
    d = _scalar()
    check = design_check(d)
    assert isinstance(check.to_dict()["time_delay_margin_s"], float)
    assert check.to_dict()["time_delay_margin_s"] == check.time_delay_margin_s


def _lti(a, b, c, d=0.0):
    import control

    return control.ss(a, b, c, d)


@pytest.mark.parametrize("kwargs, field, match", [
    ({"t_final": 1.0, "dt": 0.3}, "t_final", r"not a whole number of steps .* 0\.9 s or 1\.2 s"),
    ({"t_final": 0.1, "dt": 0.3}, "t_final", "not a whole number"),
    ({"t_final": 1e6, "dt": 1e-6}, "t_final", "GiB"),
    ({"x0": "ab"}, "x0", "finite real"),
    ({"x0": [0.0, 0.0]}, "x0", "1 entries"),
    ({"r": "a"}, "r", "a number or a function")])
def test_simulate_refuses_what_it_cannot_run_as_asked(kwargs, field, match):
    """1 s at dt = 0.3 s ended at 0.9 s, 0.1 s gave one sample, both with status ok; 1e6 s at
    1e-6 s asked for 14.6 TiB."""
    args = {"t_final": 1.0, "dt": 0.01, "x0": [0.0], "r": 0.0}
    args.update(kwargs)
    with pytest.raises(DesignError, match=match) as exc:
        simulate(_scalar(), _lti([[-1.0]], [[1.0]], [[1.0]]), args["t_final"], args["dt"],
                 args["x0"], args["r"])
    assert exc.value.field == field


def test_an_lti_plant_with_feedthrough_or_as_a_transfer_function_is_refused():
    import control

    d = _scalar()
    with pytest.raises(DesignError, match="D must be zero") as exc:
        simulate(d, _lti([[-1.0]], [[1.0]], [[1.0]], [[0.5]]), 1.0, 0.01, [0.0])
    assert exc.value.field == "plant"
    with pytest.raises(DesignError, match="StateSpace") as exc:
        simulate(d, control.tf([1.0], [1.0, 1.0]), 1.0, 0.01, [0.0])
    assert exc.value.field == "plant"


@pytest.mark.parametrize("kwargs, field", [
    ({"dt": float("nan")}, "dt"), ({"dt": -0.1}, "dt"), ({"x0": [0.0, 0.0, 0.0]}, "x0"),
    ({"t_final": 1.0, "dt": 0.3}, "t_final"), ({"omega": "w"}, "omega")])
def test_the_reference_system_checks_its_arguments(kwargs, field):
    args = {"omega": 1.0, "t_final": 1.0, "dt": 0.01, "x0": [0.0]}
    args.update(kwargs)
    with pytest.raises(DesignError) as exc:
        simulate_reference_system(_scalar(), lambda t, x: 0.0, args["omega"], args["t_final"],
                                  args["dt"], args["x0"])
    assert exc.value.field == field


def test_the_piecewise_law_names_its_bad_arguments():
    with pytest.raises(DesignError) as exc:
        PiecewiseConstantLaw("x", 1e-3)
    assert exc.value.field == "design"
    with pytest.raises(DesignError) as exc:
        PiecewiseConstantLaw(_scalar(), "a")
    assert exc.value.field == "Ts"


def test_the_reference_system_runs_its_whole_horizon():
    t, x, u = simulate_reference_system(_scalar(), lambda t, x: 0.0, 1.0, 1.0, 0.01, [0.0],
                                        r=1.0)
    assert t[-1] == pytest.approx(1.0) and x.shape == (101, 1)
    assert math.isfinite(u[-1])
