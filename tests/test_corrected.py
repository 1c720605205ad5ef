"""paper-corrected (docs/autopilot.md): the paper's autopilot with five documented changes flies
its three manoeuvres with one to five modes; the numbers are measured, the tolerances beside
them."""

import numpy as np
import pytest

from l1hsv.metrics import scenario_metrics
from l1hsv.scenarios import BUILTIN
from l1hsv.sim.analysis import analyze
from l1hsv.sim.simulate import Status, simulate
from l1hsv.vehicle.model import Vehicle

#: manoeuvre -> (atmosphere, measured settling time to the command [s] with 1 and 5 modes)
CASES = {"gamma-step": ("frozen", {1: 53.14, 5: 52.13}),
         "speed-step": ("us76", {1: 149.82, 5: 149.82}),
         "altitude-step": ("us76", {1: 196.18, 5: 194.97})}
MODES = (1, 5)


@pytest.fixture(scope="module")
def runs():
    return {(name, dt, m): simulate(Vehicle.paper(m), "paper-corrected", BUILTIN[name], dt=dt,
                                    atmosphere=CASES[name][0])
            for name in CASES for dt in (2e-3, 1e-3) for m in MODES}


@pytest.mark.parametrize("modes", MODES)
@pytest.mark.parametrize("name", list(CASES))
def test_each_manoeuvre_reaches_its_command_and_stays(runs, name, modes):
    r = runs[(name, 2e-3, modes)]
    assert r.status is Status.OK, r.message          # not stiff either: a factor 2 in hand
    assert r.max_rate_dt < 1.25                      # measured 1.01-1.02, 0.86, 0.45
    assert r.dataset.attrs["projection_clips"] == 0
    m = scenario_metrics(r.dataset, BUILTIN[name])
    assert m["reaches_command"]
    assert m["settling_time_to_command_s"] == pytest.approx(CASES[name][1][modes], abs=0.5)
    assert abs(m["steady_state_error_pct"]) < 0.5    # measured at most 0.24 % (5 modes)
    assert np.all(np.isfinite(r.dataset.to_array().values))


@pytest.mark.parametrize("modes", MODES)
@pytest.mark.parametrize("name", list(CASES))
def test_settling_at_dt_and_dt_over_2_agree_to_fourth_order(runs, name, modes):
    a, b = (scenario_metrics(runs[(name, dt, modes)].dataset, BUILTIN[name])
            for dt in (2e-3, 1e-3))
    # measured: at most 1.8e-9 relative (the flight-path step, 5 modes; 5e-14 to 3e-10 for
    # the others); 1e-7 leaves a factor 50 and fails at a loss of RK4's order (first order
    # through the command step, the altitude error at 2 ms was 1.3e-2 m, against 3.0e-9 m at
    # fourth order: docs/simulation.md)
    assert a["settling_time_to_command_s"] == pytest.approx(b["settling_time_to_command_s"],
                                                            rel=1e-7)


def test_the_standard_atmosphere_climb_is_shown_to_fail():
    """The 3 deg climb in the standard atmosphere rises 125 m/s and leaves the atmosphere the
    loops were designed in: it diverges near 175 s at h of about 34 km (measured at 2 and 1 ms:
    174.696 and 174.957 s)."""
    r = simulate(autopilot="paper-corrected", scenario=BUILTIN["gamma-step"])
    assert r.status is Status.DIVERGED and 150.0 < r.t_fail_s < 200.0
    # and its message says why (it had read as a step or loop failure alone): the air was
    # 0.26 times as dense at 34.5 km (measured)
    rho = r.log["air_density"]
    assert f"the air was {rho[-1] / rho[0]:.2g} times as dense as at the trim point" in \
        r.message and 0.2 < rho[-1] / rho[0] < 0.3
    assert "(h 34.5 km against 25.9 km in the design's air)" in r.message
    # a divergence near the trim point does not say it (an elevator delay beyond the margin)
    r = simulate(scenario="speed-step", input_delay_s={"elevator": 0.05}, t_final=60.0)
    assert r.status is Status.DIVERGED and "times as dense" not in r.message
    # the design's air is the reference: flown in air 3 times denser than the one it was
    # designed in (a campaign's density_scale), it says so (it had compared with the flown air)
    from l1hsv.vehicle.atmosphere import Atmosphere
    from l1hsv.vehicle.model import Vehicle

    nominal = Vehicle.paper()
    dense = Vehicle(nominal.params, Atmosphere("us76", density_scale=3.0))
    r = simulate(dense, None, "speed-step", design_vehicle=nominal,
                 input_delay_s={"elevator": 0.05}, t_final=60.0)
    assert r.status is Status.DIVERGED and "the air was 3 times as dense" in r.message
    assert "the air flown was 3 times the design's from the start" in r.message


#: The stated damping margins of paper-corrected (docs/autopilot.md, "Structural filters"):
#: every bending pole decays at 0.048 1/s or faster (40 % of the beam's own 0.12 1/s), every
#: other pole away from the origin is damped 0.07 or more, the slow ones (|lambda| < 1 rad/s)
#: 0.2 or more (the altitude filter's criterion).
BENDING_DECAY_MIN, DAMPING_MIN, SLOW_DAMPING_MIN = 0.048, 0.07, 0.2


def _margins(a):
    bend = [p for p in a.poles if p.loop == "structure"]
    other = [p for p in a.poles if p.loop != "structure" and abs(p.eigenvalue) > 1e-6]
    slow = [p for p in other if abs(p.eigenvalue) < 1.0]
    return (-max(p.eigenvalue.real for p in bend), min(p.damping for p in other),
            min(p.damping for p in slow))


@pytest.mark.parametrize("modes", [1, 3, 5])
def test_no_closed_loop_pole_is_unstable_and_each_keeps_its_margin(modes):
    """Measured: bending decay at least 0.108 (3 modes) and 0.111 1/s (5), other poles damped
    at least 0.076 (the pitch loop's q pole near 62 rad/s), slow poles 0.241."""
    a = analyze(Vehicle.paper(modes), "paper-corrected")
    assert a.unstable == ()
    decay, damping, slow = _margins(a)
    assert decay >= BENDING_DECAY_MIN and damping >= DAMPING_MIN and slow >= SLOW_DAMPING_MIN


@pytest.mark.parametrize("modes", [3, 5])
@pytest.mark.parametrize("ei", [0.8, 0.9, 1.1, 1.2])
def test_the_structural_filters_hold_for_a_stiffness_20_percent_off(modes, ei):
    """EI from 0.8 to 1.2 moves every bending frequency by -11 to +10 %: the notches are wide
    enough to hold the margins (docs/autopilot.md, table of the least-damped poles)."""
    from l1hsv.vehicle.params import paper_params

    p = paper_params(modes)
    a = analyze(Vehicle(p.replace(EI=p.EI * ei)), "paper-corrected")
    assert a.unstable == ()
    decay, damping, slow = _margins(a)
    assert decay >= BENDING_DECAY_MIN and damping >= DAMPING_MIN and slow >= SLOW_DAMPING_MIN


def test_without_its_structural_filters_the_third_mode_is_unstable():
    """The printed pitch loop feeds the third bending mode back through the servo (35.6 Hz)."""
    from l1hsv.autopilot.config import load_autopilot
    from l1hsv.autopilot.structural import StructuralFilter

    ap = load_autopilot("paper-corrected").replace(structural_filter=StructuralFilter())
    a = analyze(Vehicle.paper(3), ap)
    assert [p.dominant_state for p in a.unstable] == ["xi3_dot"]
    assert a.unstable[0].frequency_hz == pytest.approx(35.6, abs=0.3)


def test_the_printed_altitude_bandwidth_with_an_integrator_is_reported_unstable():
    from types import MappingProxyType

    from l1hsv.autopilot.config import load_autopilot

    ap = load_autopilot("paper-corrected")
    d = dict(ap.designs)
    d["altitude"] = d["altitude"].replace(D=([0.1], [1.0, 0.0]))
    a = analyze(autopilot=ap.replace(designs=MappingProxyType(d)))
    assert [p.loop for p in a.unstable] == ["altitude"]


def test_the_l1_promise_is_measured_beside_each_response(runs):
    """reference_error_pct: the largest deviation of the response from its loop's L1 reference
    system (A_m, C(s), k_g: the ideal closed loop) answering the same command, in % of the step.
    Measured: speed 0.0032 % (the speed loop keeps the promise), flight path 7.2 %, altitude
    16.5 % (the inner loops' lag that the outer designs do not model)."""
    want = {"gamma-step": (5.0, 9.0), "speed-step": (0.0, 0.01), "altitude-step": (14.0, 19.0)}
    for name, (lo, hi) in want.items():
        ds = runs[(name, 2e-3, 1)].dataset
        m = scenario_metrics(ds, BUILTIN[name])
        assert lo <= m["reference_error_pct"] <= hi, (name, m["reference_error_pct"])
        y = {"gamma-step": "gamma", "speed-step": "V", "altitude-step": "h"}[name]
        assert ds[f"{y}_reference"].attrs["units"] == ds[y].attrs["units"]


def test_every_corrected_loop_meets_its_l1_condition_over_its_omega_set():
    """The altitude loop's slower filter (0.003/s) raised ||G||_L1 to 0.67: with the printed
    theta bound 3 the condition failed (lambda 2.01 at omega = 1, 2.79 at 0.5); with 1 it
    holds at omega_l, 1 and omega_h."""
    from l1hsv.autopilot.config import load_autopilot
    from l1hsv.l1.analysis import stability_condition

    for loop, d in load_autopilot("paper-corrected").designs.items():
        for w in (d.omega_bounds[0], 1.0, d.omega_bounds[1]):
            cond = stability_condition(d, w)
            assert cond.satisfied, (loop, w, cond.value)
    alt = load_autopilot("paper-corrected").designs["altitude"]
    assert stability_condition(alt, 0.5).value == pytest.approx(0.93, abs=0.01)
