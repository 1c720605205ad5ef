"""paper-corrected (docs/autopilot.md): the paper's autopilot with three documented changes flies
its three manoeuvres with one mode; the numbers are measured, the tolerances beside them."""

import numpy as np
import pytest

from l1hsv.metrics import scenario_metrics
from l1hsv.scenarios import BUILTIN
from l1hsv.sim.analysis import analyze
from l1hsv.sim.simulate import Status, simulate
from l1hsv.vehicle.model import Vehicle

#: manoeuvre -> (atmosphere, measured settling time to the command [s])
CASES = {"gamma-step": ("frozen", 53.18), "speed-step": ("us76", 149.82),
         "altitude-step": ("us76", 196.07)}


@pytest.fixture(scope="module")
def runs():
    return {(name, dt): simulate(autopilot="paper-corrected", scenario=BUILTIN[name], dt=dt,
                                 atmosphere=CASES[name][0])
            for name in CASES for dt in (2e-3, 1e-3)}


@pytest.mark.parametrize("name", list(CASES))
def test_each_manoeuvre_reaches_its_command_and_stays(runs, name):
    r = runs[(name, 2e-3)]
    assert r.status is Status.OK, r.message          # not stiff either: a factor 2 in hand
    assert r.max_rate_dt < 1.25                      # measured 1.01, 0.86, 0.45
    assert r.dataset.attrs["projection_clips"] == 0
    m = scenario_metrics(r.dataset, BUILTIN[name])
    assert m["reaches_command"]
    assert m["settling_time_to_command_s"] == pytest.approx(CASES[name][1], abs=0.5)
    if name != "gamma-step":
        assert 120.0 <= m["settling_time_to_command_s"] <= 280.0
    assert abs(m["steady_state_error_pct"]) < 0.5    # measured 1e-6, 0.11, 0.031 %
    assert np.all(np.isfinite(r.dataset.to_array().values))


@pytest.mark.parametrize("name", list(CASES))
def test_settling_at_dt_and_dt_over_2_agree_within_1_percent(runs, name):
    a, b = (scenario_metrics(runs[(name, dt)].dataset, BUILTIN[name]) for dt in (2e-3, 1e-3))
    # measured: 1.6e-7 relative (the flight-path step), 1e-13 and 2e-12 (the other two)
    assert a["settling_time_to_command_s"] == pytest.approx(b["settling_time_to_command_s"],
                                                            rel=1e-3)


def test_the_standard_atmosphere_climb_is_shown_to_fail():
    """The 3 deg climb in the standard atmosphere rises 125 m/s and leaves the atmosphere the
    loops were designed in: it diverges near 174 s at h of about 34 km (measured at 2 and 1 ms:
    174.4 and 174.7 s)."""
    r = simulate(autopilot="paper-corrected", scenario=BUILTIN["gamma-step"])
    assert r.status is Status.DIVERGED and 150.0 < r.t_fail_s < 200.0


@pytest.mark.parametrize("modes", [1, 2])
def test_no_closed_loop_pole_is_unstable(modes):
    a = analyze(Vehicle.paper(modes), "paper-corrected")
    assert a.unstable == ()
    slow = [p for p in a.poles if 1e-9 < abs(p.eigenvalue) < 1.0]
    assert min(p.damping for p in slow) >= 0.2       # the altitude filter's criterion


def test_three_modes_still_need_structural_filters():
    """Not fixed yet: the printed pitch loop destabilises the third bending mode (35.6 Hz)."""
    a = analyze(Vehicle.paper(3), "paper-corrected")
    assert [p.dominant_state for p in a.unstable] == ["xi3_dot"]


def test_the_l1_promise_is_measured_beside_each_response(runs):
    """reference_error_pct: the largest deviation of the response from its loop's L1 reference
    system (A_m, C(s), k_g: the ideal closed loop) answering the same command, in % of the step.
    Measured: speed 0.0034 % (the speed loop keeps the promise), flight path 7.2 %, altitude
    16.4 % (the inner loops' lag that the outer designs do not model)."""
    want = {"gamma-step": (5.0, 9.0), "speed-step": (0.0, 0.01), "altitude-step": (14.0, 19.0)}
    for name, (lo, hi) in want.items():
        ds = runs[(name, 2e-3)].dataset
        m = scenario_metrics(ds, BUILTIN[name])
        assert lo <= m["reference_error_pct"] <= hi, (name, m["reference_error_pct"])
        y = {"gamma-step": "gamma", "speed-step": "V", "altitude-step": "h"}[name]
        assert ds[f"{y}_reference"].attrs["units"] == ds[y].attrs["units"]
