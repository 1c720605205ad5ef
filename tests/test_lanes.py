"""The vector-lane loop (:mod:`l1hsv.sim.lanes`): runs that advance together in lanes give,
each, what the single-run loop gives, bit for bit, for every controller law, with a structural
filter, input delays and sensor noise, with lanes that diverge and with a part-filled batch."""

from __future__ import annotations

import numpy as np
import pytest

from l1hsv import Vehicle, load_scenario
from l1hsv.sim import ensemble as EN
from l1hsv.sim import lanes as VL
from l1hsv.sim.simulate import prepare
from l1hsv.vehicle.params import paper_params

SC = load_scenario("gamma-step")
DISPERSED = ("CL_alpha", "CD0", "CM_alpha", "CM_delta", "m0", "I0", "EI")


def _prepared(n, modes=1, autopilot="paper-l1", t_final=20.0, seed=3, **kw):
    """``n`` runs of the gamma step with the vehicle's coefficients dispersed by +-3 % and the
    start pitched by a few mrad, the autopilot designed on the nominal vehicle; any other
    keyword of ``prepare`` as a value or as a function of the run's index."""
    nominal = paper_params(modes)
    rng = np.random.default_rng(seed)
    kw.setdefault("initial_offset", lambda i: {"theta": 1e-3 * (i - n / 2)})
    out = []
    for i in range(n):
        f = rng.uniform(0.97, 1.03, len(DISPERSED))
        params = nominal.replace(**{q: getattr(nominal, q) * fi
                                    for q, fi in zip(DISPERSED, f, strict=True)})
        extra = {k: (v(i) if callable(v) else v) for k, v in kw.items()}
        out.append(prepare(Vehicle(params), autopilot, SC, t_final=t_final,
                           design_vehicle=Vehicle(nominal), **extra))
    return out


def _both(preps):
    p0 = preps[0]
    lanes = [(p.pk.z0, p.pk.data, p.pk.env) for p in preps]
    args = (p0.pk.code, lanes, p0.dt, p0.n_steps, p0.log_every)
    return EN.run_lanes(*args)[0], EN.run_lanes(*args, vector=False)[0]


def _assert_equal(vec, one):
    for a, b in zip(vec, one, strict=True):
        n = b[3]
        assert a[3] == n
        for x, y in zip(a[:3], b[:3], strict=True):
            assert np.array_equal(x[:n], y[:n], equal_nan=True)
        assert a[4:] == b[4:]


def _one_batch(preps) -> bool:
    keys = {VL.lane_key(p.pk.code, p.pk.data) for p in preps}
    return len(keys) == 1 and None not in keys


@pytest.mark.parametrize("autopilot, modes", [("paper-l1", 1), ("mrac", 1), ("baseline", 1),
                                              ("paper-corrected", 3)])
def test_each_lane_equals_its_single_run(autopilot, modes):
    """Eight dispersed runs in one batch: every logged time, state and signal, the status,
    the failure step and state, the projection's clips, the step check: equal bit for bit.
    The corrected autopilot with 3 modes runs its structural filter (notches on q)."""
    preps = _prepared(VL.B, modes, autopilot)
    assert _one_batch(preps)
    if autopilot == "paper-corrected":
        assert preps[0].autopilot.structural_filter.n_states > 0
    vec, one = _both(preps)
    _assert_equal(vec, one)
    assert all(r[4] == 0 for r in one) or autopilot == "mrac"


def test_delays_noise_and_diverging_lanes():
    """Lanes with their own input delays (some none) and sensor noise (their own seeds), two
    of them pushed off at the start (q + 0.5 rad/s: non-finite within a second), one that
    starts above its envelope's ceiling (out after its first step) and one whose 8 ms
    elevator delay destabilises its pitch loop (non-finite after about a second): the failing
    lanes report what their single runs report, the others are unchanged, in a batch of 7 (one
    lane unused)."""
    def delay(i):
        return {"elevator": 0.004 * (i % 3), "thrust": 0.01 if i % 2 else 0.0}

    def offset(i):
        return {1: {"q": 0.5}, 4: {"q": 0.5}}.get(i, {"theta": 1e-3 * i})

    preps = _prepared(VL.B - 1, t_final=12.0, input_delay_s=delay, initial_offset=offset,
                      sensor_noise={"q": 1e-4, "h": 0.5}, noise_seed=lambda i: 10 + i)
    # run 5's envelope ends 1 m below its start (a start outside it is refused by simulate)
    preps[5].pk.env[3] = preps[5].pk.z0[0] - 1.0
    assert _one_batch(preps)
    vec, one = _both(preps)
    _assert_equal(vec, one)
    status, step = [r[4] for r in one], [r[5] for r in one]
    assert [status[i] for i in (0, 1, 2, 3, 4, 5)] == [0, 1, 1, 0, 1, 2]   # 1: non-finite
    assert step[1] < 500 and step[4] < 500 and step[2] > 500 and step[5] == 1


def test_lanes_with_other_commands_share_and_other_layouts_run_alone():
    """Three runs of the gamma step, one of the speed step (the same breakpoints, other
    command tables: it shares their batch) and one with sensor noise (another data layout:
    alone, through the single loop), in one call; the piecewise law has no lane form (no
    key)."""
    preps = _prepared(3, t_final=8.0)
    p0 = preps[0]
    preps.append(prepare(p0.vehicle, "paper-l1", load_scenario("speed-step"), t_final=8.0,
                         design_vehicle=p0.design_vehicle))
    preps.append(prepare(p0.vehicle, "paper-l1", SC, t_final=8.0, sensor_noise={"q": 1e-4},
                         design_vehicle=p0.design_vehicle))
    keys = [VL.lane_key(p.pk.code, p.pk.data) for p in preps]
    assert keys[0] == keys[1] == keys[2] == keys[3] != keys[4]
    vec, one = _both(preps)
    _assert_equal(vec, one)
    assert not np.array_equal(vec[3][2][:, 3], vec[0][2][:, 3])    # its own speed command
    piecewise = _prepared(1, autopilot="paper-l1-piecewise", t_final=2.0)[0]
    assert VL.lane_key(piecewise.pk.code, piecewise.pk.data) is None


def test_a_last_step_off_the_log_grid_is_logged_alone_and_in_lanes():
    """A run whose step count the log's spacing does not divide (1007 steps, a sample every
    10) logs its last step too, off the grid: the state there is the one a log of every step
    ends with, in lanes as alone; the regular samples are those of the log of every step."""
    preps = _prepared(3, t_final=2.014)
    p0 = preps[0]
    assert p0.n_steps == 1007 and p0.log_every == 10
    vec, one = _both(preps)
    _assert_equal(vec, one)
    lanes = [(p.pk.z0, p.pk.data, p.pk.env) for p in preps]
    every = EN.run_lanes(p0.pk.code, lanes, p0.dt, p0.n_steps, 1, vector=False)[0]
    for r, e in zip(one, every, strict=True):
        n, m = r[3], e[3]
        assert r[4] == 0 and n == 1007 // 10 + 2 and m == 1008
        assert r[0][n - 1] == e[0][m - 1] == 1007 * p0.dt
        assert np.array_equal(r[1][n - 1], e[1][m - 1])
        assert np.array_equal(r[1][:n - 1], e[1][:m - 1:10])
        assert r[1][:, 0].flags.c_contiguous and r[2][:, 0].flags.c_contiguous   # per series
