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


def _errors(dt, ref, t_final):
    r = simulate(scenario=BUILTIN["gamma-step"], dt=dt, t_final=t_final, log_dt=0.02)
    assert r.ok
    return {k: float(np.max(np.abs(r.dataset[k].values - ref.dataset[k].values)))
            for k in ("h", "gamma", "theta", "V")}


def test_rk4_keeps_its_order_through_the_command_step():
    """The gamma step over 0-60 s (the 3 deg step at 50 s inside), 2 ms and 1 ms against a
    reference at 0.25 ms (dt/8). Measured orders: h 2.79, gamma 3.27, theta 4.02, V 3.33
    (errors at 2 ms: 3.0e-9 m, 5.5e-12 rad, 5.8e-12 rad). Before the fix the step's last stage
    read the command's later value and the run was first order (the h error halved with dt).
    Below 1 ms the errors reach the loop's round-off floor (1e-13 rad in gamma), and the kinks
    of the paper's law (|x| at x = 0, the projection's boundary layer, clip switches) allow
    order 3, not 4, wherever the trajectory crosses them."""
    ref = simulate(scenario=BUILTIN["gamma-step"], dt=2.5e-4, t_final=60.0, log_dt=0.02)
    e2, e1 = _errors(2e-3, ref, 60.0), _errors(1e-3, ref, 60.0)
    order = {k: math.log2(e2[k] / e1[k]) for k in e2}
    assert order["theta"] >= 3.5, order
    assert order["gamma"] >= 3.0, order
    assert order["V"] >= 3.0, order
    assert order["h"] >= 2.5, order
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
