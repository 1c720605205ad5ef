"""The L1 library used alone, third round: a piecewise sampling update handed a projection
law's design (read past its end), unchecked grid sizes and steps, a user's function failing
inside the run (untyped), an L1 norm cut by an absolute floor, and a design judged at omega = 1
when its set excludes it."""

import math

import control
import numpy as np
import pytest

from l1hsv.errors import DesignError
from l1hsv.l1 import (
    PiecewiseConstantLaw,
    design_check,
    l1_norm,
    l1_step,
    omega_conditions,
    pc_sample,
    simulate,
    simulate_reference_system,
    zoh_matrices,
)
from l1hsv.l1.analysis import reference_response
from tests.l1.test_inputs_standalone import _msd


def _field(exc_info) -> str:
    return exc_info.value.field


def test_pc_sample_refuses_a_design_without_a_sampling_gain():
    d = _msd()
    with pytest.raises(DesignError) as e:          # it had read past p's end: nan in the state
        pc_sample(d.initial_state(), np.zeros(2), d.pack())
    assert _field(e) == "p"
    law = PiecewiseConstantLaw(d, 0.01)
    out = pc_sample(law.initial_state([0.1, 0.0]), np.zeros(2), law.pack())
    assert np.all(np.isfinite(out)) and np.any(out != law.initial_state([0.1, 0.0]))


@pytest.mark.parametrize("dt", [math.nan, -1e-3, 0.0, math.inf])
def test_l1_step_refuses_a_step_that_is_not_a_positive_time(dt):
    d = _msd()
    with pytest.raises(DesignError) as e:          # nan had given a state of nan
        l1_step(d.initial_state(), np.zeros(2), 1.0, d.pack(), dt)
    assert _field(e) == "dt"


@pytest.mark.parametrize("points", [0, 1, 2.5, "17", True])
def test_omega_conditions_needs_a_whole_grid(points):
    with pytest.raises(DesignError) as e:          # 0 had given omega = 1 alone
        omega_conditions(_msd(), points)
    assert _field(e) == "points"


def test_omega_conditions_spans_the_set_and_its_nominal_point():
    got = [c.omega for c in omega_conditions(_msd(omega_bounds=(0.5, 1.5)), 3)]
    assert got == [0.5, 1.0, 1.5]
    got = [c.omega for c in omega_conditions(_msd(omega_bounds=(1.5, 3.0)), 2)]
    assert got == [1.5, 3.0]


def test_a_set_that_excludes_one_is_judged_on_the_set_alone():
    """theta_bound chosen so that lambda(1) >= 1 while lambda <= 0.8 over [2, 4]: the check
    had failed the design for a point outside its set."""
    base = _msd(omega_bounds=(2.0, 4.0))
    at_one = design_check(base).lambda_condition["value"]
    worst = design_check(base).lambda_condition["value_worst"]
    assert worst < at_one                            # a larger gain: a smaller lambda here
    theta = 1.1 / at_one                             # lambda(1) = 1.1, the set's worst below 1
    assert theta * worst < 1.0
    chk = design_check(_msd(omega_bounds=(2.0, 4.0), theta_bound=theta), 0.01, 1.0)
    assert chk.lambda_condition["value"] == pytest.approx(1.1, rel=1e-6)
    assert chk.lambda_condition["satisfied"]
    # the bounds of (7) are taken at F = 1: not given for a set without it, and said so
    assert chk.bounds is None and any("outside omega_bounds" in w for w in chk.warnings)
    assert chk.theta_bound_admissible == pytest.approx(1.0 / worst, rel=1e-6)
    assert not any(w.startswith("L1 condition fails") for w in chk.warnings), chk.warnings
    inside = design_check(_msd(omega_bounds=(0.5, 4.0), theta_bound=theta), 0.01, 1.0)
    assert not inside.lambda_condition["satisfied"] and inside.bounds is None


def test_l1_norm_is_relative_at_any_scale():
    for gain in (1e-13, 1e-9, 1.0, 1e9):          # 1e-13 had come out 9.82e-14 (atol 1e-14)
        v = l1_norm(control.ss([[-1.0]], [[1.0]], [[gain]], [[0.0]])).value
        assert v == pytest.approx(gain, rel=1e-6)
    assert l1_norm(control.ss([[-1.0]], [[1.0]], [[0.0]], [[0.0]])).value == 0.0


def test_zoh_matrices_checks_its_arguments():
    for am, ts, field in (("x", 0.1, "am"), (np.ones((2, 3)), 0.1, "am"),
                          ([[0.0, math.nan], [0.0, 0.0]], 0.1, "am"),
                          (np.eye(2), math.nan, "ts"), (np.eye(2), 0.0, "ts"),
                          (np.eye(2), "0.1", "ts")):
        with pytest.raises(DesignError) as e:
            zoh_matrices(am, ts)
        assert _field(e) == field
    ead, phi = zoh_matrices([[-2.0]], 0.5)           # a list is a matrix
    assert ead[0, 0] == pytest.approx(math.exp(-1.0)) and phi[0, 0] == pytest.approx(
        (1.0 - math.exp(-1.0)) / 2.0)


def test_a_huge_sampling_period_is_not_called_too_short():
    with pytest.raises(DesignError) as e:
        PiecewiseConstantLaw(_msd(), 1e300)
    assert _field(e) == "Ts" and "too short" not in e.value.message


def test_reference_response_checks_its_arguments():
    d = _msd()
    for kw, field in (({"omega": -1.0}, "omega"), ({"dt": "0.01"}, "dt"),
                      ({"r": "abc"}, "r"), ({"r": np.ones((2, 2))}, "r")):
        args = {"r": np.ones(10), "dt": 0.01} | kw
        with pytest.raises(DesignError) as e:        # omega = -1 had given garbage, silently
            reference_response(d, **args)
        assert _field(e) == field
    with pytest.raises(DesignError) as e:
        reference_response(None, np.ones(10), 0.01)
    assert _field(e) == "design"
    y = reference_response(d, np.ones(4000), 0.01)
    assert y[-1] == pytest.approx(1.0, rel=1e-3)       # k_g makes the DC gain one


def _fails_late(t, x, u):
    if t > 0.5:
        raise RuntimeError("the plant's own error")
    return np.zeros(2)


def _r_fails_late(t):
    if t > 0.5:
        raise RuntimeError("the reference's own error")
    return 1.0


def test_a_users_function_failing_inside_the_run_is_named():
    d = _msd()
    with pytest.raises(DesignError) as e:          # had escaped untyped from the loop
        simulate(d, _fails_late, 1.0, 0.01, [0.0, 0.0])
    assert _field(e) == "plant" and "the plant's own error" in e.value.message
    with pytest.raises(DesignError) as e:
        simulate(d, lambda t, x, u: np.zeros(2), 1.0, 0.01, [0.0, 0.0], r=_r_fails_late)
    assert _field(e) == "r" and "r(0.505)" in e.value.message

    def f(t, x):
        if t > 0.5:
            raise RuntimeError("the uncertainty's own error")
        return 0.1

    with pytest.raises(DesignError) as e:
        simulate_reference_system(d, f, 1.0, 1.0, 0.01, [0.0, 0.0])
    assert _field(e) == "f" and "the uncertainty's own error" in e.value.message
