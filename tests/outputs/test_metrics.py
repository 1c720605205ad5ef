"""Metrics against responses whose rise, settling and overshoot are known in closed form."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from l1hsv.errors import ParameterError
from l1hsv.metrics import moving_average_residual, scenario_metrics, step_metrics
from l1hsv.scenarios import BUILTIN
from tests.outputs.synth import first_order, make_result, second_order

DT = 0.01
T = np.arange(0.0, 400.0 + DT / 2, DT)
G3 = math.radians(3.0)


@settings(max_examples=20, deadline=None)
@given(st.floats(2.0, 40.0), st.sampled_from([-1.0, 1.0]))
@example(tau=9.1875, sign=-1.0)       # settled to round-off: had read a 2.2e-14 % overshoot
def test_first_order_rise_and_settling(tau, sign):
    """Rise 10-90 % = tau ln 9; 5 % settling = tau ln 20 (about 3 tau); no overshoot."""
    g = sign * first_order(T, 50.0, G3, tau)
    m = step_metrics(make_result(T, gamma=g, gamma_cmd=np.where(T >= 50, sign * G3, 0)),
                     "gamma", 50.0)
    # tolerance: interpolation between 10 ms samples of a smooth curve, and the final value
    # (mean of the last 20 s) differs from the asymptote by exp(-330/tau) <= 3e-4 for tau <= 40
    assert m["rise_time_s"] == pytest.approx(tau * math.log(9.0), rel=1e-3, abs=1e-3)
    assert m["settling_time_s"] == pytest.approx(tau * math.log(20.0), rel=2e-3, abs=1e-3)
    # a monotonic response: every sample before the final window is below the window's mean,
    # so no overshoot at all (its last samples above that mean are no peak it came back from)
    assert m["overshoot_pct"] == 0.0
    assert m["settled"] and m["reason"] is None
    assert abs(m["steady_state_error_pct"]) < 0.05
    assert m["step_size_rad"] == pytest.approx(sign * G3)


@settings(max_examples=20, deadline=None)
@given(st.floats(0.15, 0.85), st.floats(0.2, 2.0))
def test_second_order_overshoot(zeta, wn):
    """Overshoot = 100 exp(-zeta pi / sqrt(1 - zeta^2))."""
    h = 25908.0 + second_order(T, 50.0, 914.4, zeta, wn)
    m = step_metrics(make_result(T, h=h, h_cmd=np.where(T >= 50, 26822.4, 25908.0)),
                     "altitude", 50.0)
    expected = 100.0 * math.exp(-zeta * math.pi / math.sqrt(1.0 - zeta ** 2))
    # tolerance: the sampled peak misses the true one by at most (wd dt)^2 / 2 of the swing
    assert m["overshoot_pct"] == pytest.approx(expected, abs=0.01)
    assert m["settled"]
    # 5 % settling of an underdamped response is at most the envelope bound -ln(0.05 sqrt(1-z^2))
    bound = -math.log(0.05 * math.sqrt(1 - zeta ** 2)) / (zeta * wn)
    assert 0.0 < m["settling_time_s"] <= bound + DT


def test_step_size_band_and_steady_state_error():
    """A response that settles 2 % short of the command: settled, error -2 % reported."""
    g = first_order(T, 50.0, 0.98 * G3, 10.0)
    m = step_metrics(make_result(T, gamma=g, gamma_cmd=np.where(T >= 50, G3, 0)), "gamma", 50.0)
    assert m["steady_state_error_rad"] == pytest.approx(0.02 * G3, rel=1e-3)
    assert m["steady_state_error_pct"] == pytest.approx(2.0, rel=1e-3)
    # band is 5 % of the *command* step around the final value: exp(-t/tau) 0.98 = 0.05
    assert m["settling_time_s"] == pytest.approx(10.0 * math.log(0.98 / 0.05), rel=2e-3)


@pytest.mark.parametrize("moved, settles", [(0.04, False), (0.3, True)])
def test_a_response_with_no_transient_has_no_settling_time(moved, settles):
    """One that moves 4 % of the step and stays there never leaves the 5 % band: it read
    "settled in 0 s" beside "it does not follow the command". One that moves 30 % and comes
    back (the printed gamma loop's 0.94 of 3 deg) keeps the time its transient takes."""
    bump = moved * G3 * np.clip(T - 50.0, 0.0, None) / 10.0 * np.exp(1 - np.clip(T - 50.0, 0.0,
                                                                              None) / 10.0)
    g = np.where(T >= 50, bump if settles else moved * G3 * (1 - np.exp(-(T - 50))), 0.0)
    m = step_metrics(make_result(T, gamma=g, gamma_cmd=np.where(T >= 50, G3, 0)), "gamma", 50.0)
    assert not m["reaches_command"] and "does not follow the command" in m["reason"]
    if settles:
        assert m["settling_time_s"] > 10.0 and "no transient" not in m["reason"]
    else:
        assert math.isnan(m["settling_time_s"]) and "no transient, no settling time" in m["reason"]


def test_never_settles_returns_nan_and_reason():
    # a limit cycle of 20 % of the step: never inside the 5 % band
    g = np.where(T >= 50, G3 * (1 + 0.2 * np.sin(0.5 * (T - 50))), 0.0)
    m = step_metrics(make_result(T, gamma=g, gamma_cmd=np.where(T >= 50, G3, 0)), "gamma", 50.0)
    assert not m["settled"] and math.isnan(m["settling_time_s"])
    assert "does not settle" in m["reason"]
    assert math.isnan(m["gamma_flex_rms_rad"])


def test_diverged_run_returns_nan_and_reason():
    g = first_order(T, 50.0, G3, 10.0)
    ds = make_result(T, gamma=g, gamma_cmd=np.where(T >= 50, G3, 0), status="diverged",
                     message="h left the atmosphere table at t = 120 s")
    m = step_metrics(ds, "gamma", 50.0)
    assert m["status"] == "diverged" and "atmosphere" in m["reason"]
    assert math.isnan(m["rise_time_s"]) and math.isnan(m["settling_time_s"])


def test_nan_samples_and_flat_command():
    g = first_order(T, 50.0, G3, 10.0)
    g[-5:] = np.nan
    m = step_metrics(make_result(T, gamma=g, gamma_cmd=np.where(T >= 50, G3, 0)), "gamma", 50.0)
    assert math.isnan(m["settling_time_s"]) and "non-finite" in m["reason"]
    m = step_metrics(make_result(T), "gamma", 50.0)
    assert "does not change" in m["reason"]


def test_effort_xi_and_flex_residual():
    f, a = 2.5, 1e-4
    g = first_order(T, 50.0, G3, 5.0) + a * np.sin(2 * np.pi * f * T)
    de = 0.199 + 0.01 * np.sin(0.1 * T) * (T >= 50)
    thrust = 1.12e4 + 500.0 * (T >= 50)
    xi = 0.04 + 0.003 * np.sin(2 * np.pi * f * T) * (T >= 50)
    ds = make_result(T, gamma=g, gamma_cmd=np.where(T >= 50, G3, 0), delta_e=de, T=thrust,
                     xi1=xi)
    ds.attrs["flex_frequency_hz"] = f
    m = step_metrics(ds, "gamma", 50.0)
    assert m["T_peak_dev_N"] == pytest.approx(500.0)
    assert m["T_rms_dev_N"] == pytest.approx(500.0)
    assert m["M_a_peak_dev_N_m"] == 0.0
    assert m["delta_e_peak_dev_rad"] == pytest.approx(0.01, rel=1e-3)
    assert m["xi1_peak_to_peak_m"] == pytest.approx(0.006, rel=1e-3)
    # the residual of a sinusoid at f_flex is the sinusoid: RMS a / sqrt 2
    assert m["gamma_flex_rms_rad"] == pytest.approx(a / math.sqrt(2), rel=0.02)


def test_moving_average_residual_removes_slow_motion():
    t = np.arange(0, 100, 0.005)
    slow = 0.05 * (1 - np.exp(-t / 20))
    period = 1 / 1.9
    _, res = moving_average_residual(t, slow, period)
    # a boxcar of length P leaves P^2/24 y'' of a smooth signal: 0.05 P^2 / (24 * 400)
    assert np.max(np.abs(res)) < 1.05 * 0.05 * period ** 2 / (24 * 400)
    _, res = moving_average_residual(t[:10], slow[:10], 1 / 1.9)
    assert res.size == 0


def test_scenario_metrics_uses_the_event_time_and_held_channels():
    s = BUILTIN["gamma-step"]
    v = 2380.0 - 30.0 * np.sin(np.pi * np.clip(T - 50, 0, 100) / 100)
    ds = make_result(T, gamma=first_order(T, 50.0, G3, 30.0),
                     gamma_cmd=s.command("gamma", T), V=v)
    m = scenario_metrics(ds, s)
    assert m["scenario"] == "gamma-step" and m["t_step_s"] == 50.0 and m["primary"] == "gamma"
    assert m["speed_peak_deviation_m_s"] == pytest.approx(30.0, rel=1e-6)
    assert m["settling_time_s"] == pytest.approx(30.0 * math.log(20), rel=2e-3)


def test_a_channel_commanded_to_move_has_no_held_deviation():
    """An altitude step with a speed step beside it: the speed's "peak deviation" was its own
    command step (30.48 m/s)."""
    from l1hsv.scenarios import Scenario, Step

    base = BUILTIN["altitude-step"]
    both = Scenario("both", base.start, {"altitude": Step(50.0, 300.0), "speed": Step(60.0, 30.48)},
                    outer="altitude", primary="altitude", t_final_s=base.t_final_s)
    ds = make_result(T, h=first_order(T, 50.0, 300.0, 30.0) + base.start.altitude_m,
                     h_cmd=both.command("altitude", T), V=both.command("speed", T),
                     V_cmd=both.command("speed", T))
    assert "speed_peak_deviation_m_s" not in scenario_metrics(ds, both)
    ds2 = make_result(T, h=first_order(T, 50.0, 300.0, 30.0) + base.start.altitude_m,
                      h_cmd=base.command("altitude", T), V=np.full(T.size, 2381.0),
                      V_cmd=base.command("speed", T))
    assert scenario_metrics(ds2, base)["speed_peak_deviation_m_s"] == pytest.approx(1.0)


def test_bad_input_raises():
    ds = make_result(T)
    with pytest.raises(ParameterError, match="channel"):
        step_metrics(ds, "pitch", 50.0)
    with pytest.raises(ParameterError, match="t_step_s"):
        step_metrics(ds, "gamma", 500.0)
    with pytest.raises(ParameterError, match=r"ds\.h_cmd"):
        step_metrics(ds.drop_vars("h_cmd"), "altitude", 50.0)
    with pytest.raises(ParameterError, match="band"):
        step_metrics(ds, "gamma", 50.0, band=0.0)


def test_a_response_that_returns_does_not_get_an_overshoot():
    """A response that rises to 30 % of the step and comes back (the faithful gamma step) has
    its peak reported and no rise time or overshoot."""
    s = np.clip(T - 50.0, 0.0, None)
    g = 0.3 * G3 * (s / 40.0) * np.exp(1.0 - s / 40.0)       # peak 0.3 G3 at t = 90 s, back to 0
    m = step_metrics(make_result(T, gamma=g, gamma_cmd=np.where(T >= 50, G3, 0)), "gamma", 50.0)
    assert math.isnan(m["rise_time_s"]) and math.isnan(m["overshoot_pct"])
    assert m["peak_value_rad"] == pytest.approx(0.3 * G3, rel=1e-4)
    assert "does not follow the command" in m["reason"]
    assert m["steady_state_error_pct"] > 95.0


def test_a_response_that_moves_against_the_command_gets_no_rise_time_nor_overshoot():
    """The command steps up, the response settles 30 % of the step below where it started: no
    rise time, no overshoot, and the reason says it moves against the command."""
    g = -0.3 * first_order(T, 50.0, G3, 5.0)
    m = step_metrics(make_result(T, gamma=g, gamma_cmd=np.where(T >= 50, G3, 0)), "gamma", 50.0)
    assert math.isnan(m["rise_time_s"]) and math.isnan(m["overshoot_pct"])
    assert "moves against the command" in m["reason"]
    assert m["steady_state_error_pct"] == pytest.approx(130.0, rel=1e-3)
    assert not m["reaches_command"]


def test_reaching_the_command_means_settling_on_it():
    """A response whose final mean lies inside the band around the command but which still
    swings out of that band in the final window does not reach it: reaches_command is false,
    its settling time to the command NaN, and the reason says why; the settling time to its
    own final value stands."""
    s = np.clip(T - 50.0, 0.0, None)
    # settles 3 % of the step below the command, with a 2.5 % oscillation that stays
    g = G3 * (0.97 * (1.0 - np.exp(-s / 5.0)) + 0.025 * np.sin(0.5 * s) * (s > 0))
    m = step_metrics(make_result(T, gamma=g, gamma_cmd=np.where(T >= 50, G3, 0)), "gamma", 50.0)
    assert m["settled"] and math.isfinite(m["settling_time_s"])
    assert abs(m["final_value_rad"] - G3) < 0.05 * G3        # the mean: inside the band
    assert not m["reaches_command"] and math.isnan(m["settling_time_to_command_s"])
    assert "does not settle on the command" in m["reason"]


@pytest.mark.parametrize("t_end,steady", [(80.0, False), (95.0, False), (400.0, True)])
def test_a_response_still_moving_at_the_end_has_no_settling_time(t_end, steady):
    """A first-order response (tau 30 s) cut 30 or 45 s after the step is still inside the band
    around its final-window mean, and was reported settled (with an overshoot: the last sample
    is above that mean); its trend over the final window says it is still moving (its drift
    there, in closed form below, is above 2/3 of the band's half-width)."""
    from l1hsv.metrics import STEADY_DRIFT

    t = T[T <= t_end]
    tau = 30.0
    g = first_order(t, 50.0, G3, tau)
    m = step_metrics(make_result(t, gamma=g, gamma_cmd=np.where(t >= 50, G3, 0)), "gamma", 50.0)
    w = 0.05 * t_end                                   # the final window
    drift = G3 * math.exp(-(t_end - w - 50.0) / tau) * (1 - math.exp(-w / tau))
    assert (drift > STEADY_DRIFT * 0.05 * G3) is not steady      # the case is what it says
    assert m["settled"] is steady
    if steady:
        assert m["reason"] is None and m["settling_time_s"] == pytest.approx(
            tau * math.log(20.0), rel=2e-3)
    else:
        assert "still moving" in m["reason"]
        for k in ("settling_time_s", "rise_time_s", "overshoot_pct", "steady_state_error_pct",
                  "settling_time_to_command_s"):
            assert math.isnan(m[k]), k
        assert m["peak_value_rad"] == pytest.approx(g[-1])


@pytest.mark.parametrize("slow, t_end, closing", [(0.5, 120.0, True), (0.5, 400.0, False),
                                                   (0.0, 120.0, False)])
def test_a_response_still_closing_on_the_command_has_no_settling_time(slow, t_end, closing):
    """Half the step at tau 3 s, half at tau 60 s: cut 70 s after the step it is 16 % of the
    step short of the command and steady by the drift rule (its trend over the final window is
    0.33 of the band's half-width), but that trend would close the gap in 60 s, less than the
    70 s since the step: still approaching, not "settled away from the command" (the speed step
    cut to 120 s read so). Run to 400 s it reaches the command; a response that stops short
    (0.8 of the step at tau 3 s, no slow part) has settled away from it."""
    from l1hsv.metrics import STEADY_DRIFT

    t = np.arange(0.0, t_end + DT / 2, DT)
    size = 0.8 if slow == 0.0 else 1.0
    z = (size - slow) * first_order(t, 50.0, 1.0, 3.0) + slow * first_order(t, 50.0, 1.0, 60.0)
    v = 2380.0 + 100.0 * z
    m = step_metrics(make_result(t, V=v, V_cmd=np.where(t >= 50, 2480.0, 2380.0)), "speed", 50.0)
    final = t >= t_end - 0.05 * t_end
    drift = v[final][-1] - v[final][0]
    assert drift < STEADY_DRIFT * 0.05 * 100.0            # steady by the drift rule
    gap = 2480.0 - np.mean(v[final])
    assert bool(gap > 5.0 and gap * (0.05 * t_end) / drift < t_end - 50.0) is closing  # the case
    assert m["settled"] is not closing
    if closing:
        assert "still closing on the command" in m["reason"]
        for k in ("settling_time_s", "settling_time_to_command_s", "steady_state_error_pct"):
            assert math.isnan(m[k]), k
    elif slow:
        assert m["reaches_command"] and m["reason"] is None
    else:
        assert not m["reaches_command"] and "away from the command" in m["reason"]
        assert m["steady_state_error_pct"] == pytest.approx(20.0, rel=1e-6)


@pytest.mark.parametrize("tau, settles", [(60.0, False), (5.0, True)])
def test_a_response_not_slowing_down_away_from_the_command_has_not_settled(tau, settles):
    """A speed step at t = 0 answered with tau 60 s and cut at 30 s: its 1.5 s final window
    holds a trend well inside the drift rule, and the gap (61 % of the step) would take longer
    to close than the run had: it read "settled on its own final value" while rising at 0.77 of
    its mean rate since the step (the simulated run that showed it: 56 % short, 0.74). The same
    step with tau 5 s settles."""
    from l1hsv.metrics import STILL_GOING

    t = np.arange(0.0, 30.0 + DT / 2, DT)
    v = 2400.0 + 50.0 * first_order(t, 0.0, 1.0, tau)
    m = step_metrics(make_result(t, V=v, V_cmd=np.full(t.size, 2450.0)), "speed", 0.0,
                     command_before=2400.0)
    assert m["settled"] is settles
    if settles:
        assert m["reaches_command"] and m["reason"] is None
        return
    final = t >= 28.5
    rate = (v[final][-1] - v[final][0]) / 1.5
    assert rate / ((np.mean(v[final]) - 2400.0) / 29.25) > STILL_GOING       # the case
    assert "still moving at the run's end" in m["reason"] and "of its mean rate" in m["reason"]
    for k in ("settling_time_s", "settling_time_to_command_s", "steady_state_error_pct"):
        assert math.isnan(m[k]), k


def test_an_oscillation_across_the_final_window_is_steady():
    """The flexible mode's ripple (2.5 Hz, 80 % of the band) about a settled response: no trend,
    so settled, as before."""
    g = first_order(T, 50.0, G3, 5.0) + 0.8 * 0.05 * G3 * np.sin(2 * np.pi * 2.5 * T) * (T > 300)
    m = step_metrics(make_result(T, gamma=g, gamma_cmd=np.where(T >= 50, G3, 0)), "gamma", 50.0)
    assert m["settled"] and m["reason"] is None


def test_a_response_still_creeping_up_has_no_overshoot():
    """A speed step whose response rises at every sample to the run's end, slowly enough to be
    steady in the final window (drift 0.4 of the band's half-width): its last samples sit above
    the window's mean, and that had been read as a 0.9 % overshoot (1.33 % in a probe's run
    from 2600 m/s). An overshoot is a peak the response came back from: 0 here."""
    t = np.arange(0.0, 100.0 + DT / 2, DT)
    s, c = 100.0, 0.004                  # step [m/s]; creep [1/s] of the step
    v = 2380.0 + s * (first_order(t, 20.0, 1.0, 3.0) + c * np.clip(t - 20.0, 0.0, None))
    m = step_metrics(make_result(t, V=v, V_cmd=np.where(t >= 20, 2380.0 + s, 2380.0)),
                     "speed", 20.0)
    assert np.all(np.diff(v[t > 20]) > 0)                 # the case is what it says
    assert m["settled"] and m["overshoot_pct"] == 0.0
    assert m["peak_value_m_s"] == pytest.approx(v[-1])
    assert m["rise_time_s"] > 0


def test_a_response_that_peaks_and_returns_keeps_its_overshoot():
    """The rule above leaves a true overshoot alone, even one whose ripple reaches the final
    window: the second-order peak at 1.8 s after the step counts."""
    h = 25908.0 + second_order(T, 50.0, 914.4, 0.3, 1.0)
    m = step_metrics(make_result(T, h=h, h_cmd=np.where(T >= 50, 26822.4, 25908.0)),
                     "altitude", 50.0)
    assert m["overshoot_pct"] == pytest.approx(100 * math.exp(-0.3 * math.pi / math.sqrt(0.91)),
                                               abs=0.01)


def test_a_run_ending_inside_the_final_window_after_the_event_is_too_short():
    """gamma-step cut 0.01 s after its step: the final window (the last 5 %) starts before the
    step, so its mean is the value before it ("settled 3 deg away from the command", 100 %)."""
    t = T[T <= 50.01 + DT / 2]
    g = first_order(t, 50.0, G3, 10.0)
    m = step_metrics(make_result(t, gamma=g, gamma_cmd=np.where(t >= 50, G3, 0)), "gamma", 50.0)
    assert not m["settled"] and "too short" in m["reason"]
    for k in ("final_value_rad", "steady_state_error_pct", "settling_time_s", "overshoot_pct",
              "rise_time_s", "settling_time_to_command_s"):
        assert math.isnan(m[k]), k


def test_a_command_that_is_not_one_step_gets_no_rise_time_nor_overshoot():
    """A 2 deg plateau before a final 1 deg: the response follows it closely, and its 2 deg read
    as a 93 % overshoot of the 1 deg step. Rise time and overshoot are for a step or a ramp."""
    g2 = math.radians(2.0)
    cmd = np.where(T >= 50, g2, 0.0) - np.where(T >= 150, g2 / 2, 0.0)
    g = first_order(T, 50.0, g2, 3.0) - first_order(T, 150.0, g2 / 2, 3.0)
    m = step_metrics(make_result(T, gamma=g, gamma_cmd=cmd), "gamma", 50.0)
    assert math.isnan(m["overshoot_pct"]) and math.isnan(m["rise_time_s"])
    assert "does not move one way" in m["reason"]
    assert m["settled"] and m["steady_state_error_pct"] == pytest.approx(0.0, abs=0.1)
    # a ramp is one way: measured
    ramp = np.clip((T - 50.0) / 20.0, 0.0, 1.0) * G3
    m = step_metrics(make_result(T, gamma=first_order(T, 50.0, G3, 10.0), gamma_cmd=ramp),
                     "gamma", 50.0)
    assert math.isfinite(m["overshoot_pct"]) and math.isfinite(m["rise_time_s"])


def test_a_run_that_diverged_before_the_event_is_measured_as_nan():
    """docs/scenarios.md: a diverged run never raises. One that failed at 2.6 s, before its
    50 s event, had raised 't_step_s: must lie in the run'."""
    t = T[T <= 2.6]
    ds = make_result(t, status="diverged", message="diverged at t = 2.65 s: q non-finite")
    m = scenario_metrics(ds, BUILTIN["gamma-step"])
    assert "before the event at 50 s" in m["reason"] and "q non-finite" in m["reason"]
    assert math.isnan(m["settling_time_s"])
    # a run that did not fail and ends before (or at) its event: said as such (a valid file
    # with its step at its end had raised "t_step_s: must lie in the run [0, 100)")
    with pytest.raises(ParameterError, match="t_final: the 'gamma' command of 'gamma-step' "
                                             "changes at 50 s, at or after the run's end"):
        scenario_metrics(make_result(t), BUILTIN["gamma-step"])


@pytest.mark.parametrize("creep, settles", [(40.0, False), (1.0, True), (0.0, True)])
def test_a_response_only_starting_to_answer_has_not_settled(creep, settles):
    """A 1000 m altitude step at 50 s answered slowly, faster and faster ((t - 50)^3), cut at
    80 s: still within 5 % of the step of where it began, its final window's trend inside the
    drift rule, the gap far too long to close at that rate; it read "settled 960 m away from
    the command" while climbing at 4 m/s (the simulated run: corrected autopilot, cut at 80 s,
    5.4 m/s). A creep of 1 m in 30 s, or none, is a response that settled away from it."""
    t = np.arange(0.0, 80.0 + DT / 2, DT)
    s = np.clip(t - 50.0, 0.0, None)
    h = 25908.0 + creep * (s / 30.0) ** 3
    h_cmd = np.where(t >= 50.0, 26908.0, 25908.0)
    m = step_metrics(make_result(t, h=h, h_cmd=h_cmd), "altitude", 50.0)
    assert m["settled"] is settles
    if settles:
        assert "away from the command" in m["reason"] or "no transient" in m["reason"]
        return
    assert "only started to answer" in m["reason"]
    for k in ("settling_time_s", "settling_time_to_command_s", "steady_state_error_pct"):
        assert math.isnan(m[k]), k
