"""Numerics of the closed loop: the integrator's observed order through a command step, and the
step check that knows the adaptive laws (docs/simulation.md).

Each tolerance is written beside the value measured when the test was written."""

import math
from types import MappingProxyType

import numpy as np
import pytest

from l1hsv.autopilot.config import paper_autopilot
from l1hsv.errors import ParameterError
from l1hsv.scenarios import BUILTIN, Scenario, Series
from l1hsv.sim.simulate import Status, simulate


def _run(dt, autopilot="paper-l1", t_final=60.0):
    return simulate(autopilot=autopilot, scenario=BUILTIN["gamma-step"], dt=dt,
                    t_final=t_final, log_dt=0.02)


def _errors(r, ref):
    assert r.ok
    return {k: float(np.max(np.abs(r.dataset[k].values - ref.dataset[k].values)))
            for k in ("h", "gamma", "theta", "V")}


def test_rk4_is_fourth_order_through_the_command_step_without_adaptation():
    """The gamma step over 0-60 s (the 3 deg step at 50 s inside) with the adaptation off
    (``baseline``: a smooth closed loop), 4 ms and 2 ms against 0.5 ms (dt/8). Measured orders:
    gamma 4.06, theta 4.13, V 4.10. Before the fix the last stage of the step ending at the
    command step read the command's later value and the run was first order; wrong stage
    weights make it first order too. (h is at its round-off floor here, 4-5e-10 m: the ulp of
    26 km times the square root of the number of steps.)"""
    ref = _run(5e-4, "baseline")
    e4, e2 = _errors(_run(4e-3, "baseline"), ref), _errors(_run(2e-3, "baseline"), ref)
    order = {k: math.log2(e4[k] / e2[k]) for k in e4}
    for k in ("gamma", "theta", "V"):
        assert order[k] >= 3.8, order


def test_rk4_order_with_the_paper_law():
    """The same with the paper's L1 law, 2 ms and 1 ms against 0.25 ms (dt/8). Measured orders:
    theta 4.02, gamma 3.27, V 3.33, h 2.79 (errors at 2 ms: 3.0e-9 m, 5.5e-12 rad, 5.8e-12 rad;
    with the old first-order stepping the h error was 1.3e-2 m at 2 ms). What holds gamma and V
    near 3: from t = 52.74 s the speed loop's omega estimate sits on its projection bound,
    whose boundary layer (entered with a kink: the projection is C1, not C2) runs at
    rate x dt = 2.86 at 2 ms, the edge of RK4's stability; the |x| kinks of the regressor do
    not (with the smooth theta^T x regressor the orders are the same, 3.21 and 3.26). h: its
    1 ms error (4.4e-10 m) is at the reference's own round-off floor (the difference of the
    0.25 ms and 0.125 ms references), so its order reads low."""
    ref, fine = _run(2.5e-4), _run(1.25e-4)
    floor_h = float(np.max(np.abs(ref.dataset.h.values - fine.dataset.h.values)))
    e2, e1 = _errors(_run(2e-3), ref), _errors(_run(1e-3), ref)
    order = {k: math.log2(e2[k] / e1[k]) for k in e2}
    assert order["theta"] >= 3.5, order
    assert order["gamma"] >= 3.0 and order["V"] >= 3.0, order
    assert order["h"] >= 3.5 or e1["h"] <= 2.0 * floor_h, (order, e1["h"], floor_h)
    assert e2["h"] < 1e-7 and e2["gamma"] < 1e-10      # measured 3.0e-9 m, 5.5e-12 rad


def test_step_too_long_for_the_closed_loop_is_refused_with_the_safe_step():
    # a pitch loop adapting 100 times faster: the adaptive laws' rate at the start is
    # sqrt(Gamma_sigma b^T P b), far above what 2 ms resolves
    ap = paper_autopilot()
    d = dict(ap.designs)
    d["pitch"] = d["pitch"].replace(gamma_sigma=3e6, gamma_theta=3e6, gamma_omega=3e6)
    with pytest.raises(ParameterError, match=r"dt.*use dt <= "):
        simulate(autopilot=ap.replace(designs=MappingProxyType(d)),
                 scenario=BUILTIN["gamma-step"], t_final=10.0)


def test_the_step_the_start_check_advises_is_accepted():
    """The advice is rounded down: 2.5 / 216.3 rad/s = 0.011558 s was shown as 0.0116 s, which
    the same check then refused."""
    import re

    with pytest.raises(ParameterError) as info:
        simulate(scenario=BUILTIN["gamma-step"], dt=0.015, t_final=1.0)
    advised = float(re.search(r"use dt <= ([0-9.e-]+) s", str(info.value)).group(1))
    assert 0.011 < advised < 0.015, advised             # measured: 216.3 rad/s, 0.0115 s
    assert simulate(scenario=BUILTIN["gamma-step"], dt=advised, t_final=1.0).ok


@pytest.mark.parametrize("limit,shown", [(0.011558, 0.0115), (0.0116, 0.0116), (0.3, 0.3),
                                         (0.00999999, 0.00999), (4.95e-6, 4.95e-6)])
def test_an_advised_step_is_rounded_down_to_three_digits(limit, shown):
    from l1hsv.sim.simulate import step_below

    assert step_below(limit) == shown and step_below(limit) <= limit


def _integrating_gamma_loop():
    ap = paper_autopilot()
    d = dict(ap.designs)
    d["gamma"] = d["gamma"].replace(D=([0.12], [1.0, 0.0]))
    return ap.replace(designs=MappingProxyType(d))


@pytest.mark.parametrize("dt", [4e-3, 2e-3])
def test_the_step_check_catches_a_run_that_dies_at_dt_but_not_at_dt_over_2(dt):
    """The gamma step with D(s) = 0.12/s in the frozen atmosphere diverged at 4 and 2 ms with no
    warning and settled identically at 1 ms and below: now the run is marked before it
    diverges (or refused at the start)."""
    try:
        r = simulate(autopilot=_integrating_gamma_loop(), scenario=BUILTIN["gamma-step"], dt=dt,
                     atmosphere="frozen")
    except ParameterError as exc:
        assert "use dt <=" in str(exc)
        return
    assert r.t_stiff_s is not None, r.message
    if r.status is Status.DIVERGED:
        assert r.t_stiff_s < r.t_fail_s
    else:
        assert r.status is Status.STIFF


def test_a_hold_channel_with_an_early_last_breakpoint_is_caught_at_4_ms():
    """The shipped configuration, the speed hold's last breakpoint at 100 s instead of 400 s
    (values unchanged): dt = 4 ms diverged at 55.7 s with no warning. The step check marks it
    from the first step at which the speed loop's omega projection is too stiff for 4 ms."""
    base = BUILTIN["gamma-step"]
    v0 = base.start.speed_m_s
    sc = Scenario("gamma-step-hold100", base.start,
                  {"gamma": base.commands["gamma"], "speed": Series((0.0, 100.0), (v0, v0))},
                  outer="gamma", primary="gamma", t_final_s=base.t_final_s)
    r = simulate(scenario=sc, dt=4e-3)
    assert r.t_stiff_s is not None and r.status in (Status.STIFF, Status.DIVERGED), r.message
    if r.status is Status.DIVERGED:
        assert r.t_stiff_s < r.t_fail_s
    assert "run again with dt <=" in r.message


def test_t_stiff_is_where_the_logged_rate_first_goes_beyond_the_limit():
    """The faithful gamma step at 2 ms, logged every step: t_stiff_s is the first sample whose
    adaptation_rate x dt is beyond 2.5 (it was that step's end, one step later)."""
    from l1hsv.sim.engine import STIFF_LIMIT

    dt = 2e-3
    r = simulate(scenario=BUILTIN["gamma-step"], dt=dt, t_final=60.0, log_dt=dt)
    assert r.status is Status.STIFF
    t, rate = r.log.time, r.log["adaptation_rate"]
    first = t[np.flatnonzero(rate * dt > STIFF_LIMIT)[0]]
    assert r.t_stiff_s == first and 52.0 < first < 53.0
    # the advised step resolves a rate that is the trajectory's: ok there
    assert r.safe_dt_s == 0.00175
    assert simulate(scenario=BUILTIN["gamma-step"], dt=r.safe_dt_s, t_final=60.0).ok


def test_a_loop_going_unstable_is_stiff_again_at_the_advised_step_and_says_how_to_read_it():
    """An elevator delay beyond the loop's margin: stiff at 1 ms, and at the step the message
    advised stiff again with a faster rate (the rate is the loop's, not the step's): the
    message says what such a second run means."""
    runs = []
    dt = 1e-3
    for _ in range(2):
        r = simulate(autopilot="paper-corrected", scenario=BUILTIN["gamma-step"], dt=dt,
                     t_final=60.0, input_delay_s={"elevator": 0.0031})
        runs.append(r)
        assert r.status is Status.STIFF and r.safe_dt_s < dt, r.message
        assert f"run again with dt <= {r.safe_dt_s:g} s (if it is stiff there too, the rate " \
               f"is the loop's own" in r.message
        dt = r.safe_dt_s
    assert runs[1].log.attrs["max_rate_dt"] > runs[0].log.attrs["max_rate_dt"]


def test_a_state_decaying_into_subnormal_numbers_is_set_to_zero():
    """The baseline's speed-loop filter state decays towards zero in the gamma step; in the
    subnormal range rounding holds it at a few units of the smallest one (measured before
    the engine set such states to zero: -6e-323 from t = 89 s to the end, every operation on
    it about a hundred times slower, the 400 s run twice as long). Now it reaches 0 exactly,
    and no logged state or signal is subnormal."""
    from l1hsv.sim import engine as E
    from l1hsv.sim.simulate import prepare

    p = prepare(None, "baseline", BUILTIN["gamma-step"], t_final=150.0)
    TL, Z, AUX, n, status = E.runner(p.pk.code)(p.pk.z0, p.dt, p.n_steps, p.log_every,
                                                p.pk.data, p.pk.env)[:5]
    assert status == E.STATUS_OK and n == p.n_steps // p.log_every + 1
    tiny = np.finfo(float).tiny
    for X in (Z[:n], AUX[:n]):
        assert not np.any((X != 0) & (np.abs(X) < tiny))
    a, b = p.pk.cascade.slices["velocity"]
    xf = Z[:n, p.pk.nx + a:p.pk.nx + b][:, -1]            # the loop's filter state (its last)
    assert np.max(np.abs(xf)) > 1e-3 * np.max(np.abs(Z[:n, p.pk.nx + a])) and xf[-1] == 0.0
