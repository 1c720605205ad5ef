"""The closed loop: the paper's three manoeuvres with the faithful parameters.

Every number asserted here was measured with the shipped parameters; the tolerances beside them
say how far a change may move it before the test fails. Where the faithful paper design does not
give the paper's response (the flight-path step), the test pins the faithful behaviour and its
documented explanation (docs/autopilot.md) instead of the paper's number.
"""

import json
import math

import numpy as np
import pytest

from l1hsv.autopilot.config import paper_autopilot
from l1hsv.errors import ParameterError
from l1hsv.metrics import moving_average_residual, scenario_metrics
from l1hsv.scenarios import BUILTIN
from l1hsv.sim.simulate import Cause, Status, simulate
from l1hsv.vehicle.integrate import simulate_open_loop
from l1hsv.vehicle.model import Vehicle
from l1hsv.vehicle.trim import trim


@pytest.fixture(scope="module")
def runs():
    return {name: simulate(scenario=BUILTIN[name]) for name in BUILTIN}


def _bounded(ds):
    assert np.all(np.isfinite(ds.to_array().values))
    assert float(np.abs(ds.theta).max()) < math.radians(10)
    assert float(np.abs(ds.q).max()) < math.radians(5)
    assert float(np.abs(ds.delta_e).max()) < math.radians(30)
    assert float(np.abs(ds.xi1 - ds.xi1[0]).max()) < 0.05


#: How each faithful run at the default 2 ms ends: the flight-path and altitude steps run to the
#: end, but the step check marks them (measured: rate x dt up to 2.86 from t = 52.74 s and 2.67
#: from t = 73.82 s, above the 2.5 margin: the speed loop's omega projection at its bound).
EXPECTED_STATUS = {"gamma-step": Status.STIFF, "speed-step": Status.OK,
                   "altitude-step": Status.STIFF}


@pytest.mark.parametrize("name", list(BUILTIN))
def test_manoeuvres_stay_stable_and_bounded(runs, name):
    r = runs[name]
    assert r.ok and r.status is EXPECTED_STATUS[name], r.message
    assert r.dataset.attrs["projection_clips"] == 0
    assert float(r.dataset.time[-1]) == pytest.approx(400.0)
    _bounded(r.dataset)


def test_short_period_is_held_from_t0():
    # open loop, a 0.2 deg pitch disturbance grows with the +6.7 1/s root ...
    op = trim()
    x0 = op.x.copy()
    x0[3] += math.radians(0.2)
    _, X = simulate_open_loop(op.vehicle, x0, op.u, 1e-3, 1.0, record_every=100)
    assert abs(X[-1, 3] - op.x[3]) > 100 * math.radians(0.2)
    # ... closed loop it is rejected within seconds, with the elevator inside its travel
    r = simulate(scenario=BUILTIN["gamma-step"], t_final=10.0,
                 initial_offset={"theta": math.radians(0.2)})
    ds = r.dataset
    assert r.ok
    late = ds.time.values >= 2.0
    # the pitch loop follows its command within 2 s (the slow flight-path loop then brings the
    # command back to trim over tens of seconds) and theta never leaves the disturbance's size
    track = np.abs(ds.theta.values - ds.theta_cmd.values)
    assert track[late].max() < 0.05 * math.radians(0.2)
    # after the first second the pitch rate stays below a tenth of its peak (measured: peak
    # 0.043 rad/s, then at most 3 % of it while the flight-path loop moves the command back)
    t = ds.time.values
    q = np.abs(ds.q.values)
    assert q[t >= 1.0].max() < 0.1 * q.max()
    assert np.abs(ds.theta.values - op.x[3]).max() < 1.5 * math.radians(0.2)
    assert float(np.abs(ds.delta_e).max()) < math.radians(30)


def test_speed_step(runs):
    ds = runs["speed-step"].dataset
    m = scenario_metrics(ds, BUILTIN["speed-step"])
    # paper: about 200 s (read off its figure); accepted 120-280 s (+-40 %); measured 149.8 s
    assert m["reaches_command"]
    assert 120.0 <= m["settling_time_to_command_s"] <= 280.0
    assert abs(m["steady_state_error_pct"]) < 1.0             # measured 0.11 %
    # the speed change disturbs gamma (measured peak 0.10 deg) and the loop recovers level flight
    g = np.degrees(ds.gamma.values)
    assert 0.02 < np.abs(g).max() < 0.5
    assert abs(g[-1]) < 0.01


def test_gamma_step_faithful_behaviour(runs):
    ds = runs["gamma-step"].dataset
    t = ds.time.values
    after = t > 50.0
    # the speed dips and the thrust rises (paper, Section V)
    assert float(ds.V[after].min()) < float(ds.V[0]) - 0.01
    assert float(ds["T"][after].max()) > float(ds["T"][0]) + 1000.0
    # faithful paper design: C(0) = 0.5 and no integral action in the flight-path loop, and the
    # climb changes the trim; gamma peaks near 0.94 deg and the vehicle levels off again
    g = np.degrees(ds.gamma.values)
    assert 0.85 < g.max() < 1.05
    assert abs(g[-1]) < 0.05
    m = scenario_metrics(ds, BUILTIN["gamma-step"])
    assert m["steady_state_error_pct"] > 95.0


def test_altitude_step_faithful_behaviour(runs):
    ds = runs["altitude-step"].dataset
    m = scenario_metrics(ds, BUILTIN["altitude-step"])
    # measured: settles on its own final value in 120.5 s, 21 % short of the 3000 ft command:
    # C(0) = 0.909 in the altitude loop and the flight-path loop's own steady-state error
    assert not m["reaches_command"] and math.isnan(m["settling_time_to_command_s"])
    assert 100.0 <= m["settling_time_s"] <= 280.0
    assert 15.0 < m["steady_state_error_pct"] < 30.0
    assert float(ds.h.max()) - float(ds.h[0]) > 600.0


@pytest.mark.parametrize("name", list(BUILTIN))
def test_elevator_works_against_the_flexible_mode(runs, name):
    ds = runs[name].dataset
    t = ds.time.values
    sel = t >= 50.0
    period = 1.0 / ds.attrs["flex_frequency_hz"]
    _, de = moving_average_residual(t[sel], ds.delta_e.values[sel], period)
    _, g = moving_average_residual(t[sel], ds.gamma.values[sel], period)
    # delta_e oscillates at the flexible frequency while gamma's oscillation stays small
    assert np.sqrt(np.mean(de**2)) > 4 * np.sqrt(np.mean(g**2))
    assert np.sqrt(np.mean(g**2)) < 1e-5


def test_step_halving():
    # measured, with RK4 fourth order through the command step: settling times at 2 ms and
    # 1 ms agree to 8e-14 relative, final states to 4e-14 (round-off); 1e-11 allowed
    sc = BUILTIN["speed-step"]
    a = simulate(scenario=sc, dt=2e-3)
    b = simulate(scenario=sc, dt=1e-3)
    ma, mb = scenario_metrics(a.dataset, sc), scenario_metrics(b.dataset, sc)
    assert ma["settling_time_s"] == pytest.approx(mb["settling_time_s"], rel=1e-11)
    fa = np.array([float(a.dataset[v][-1]) for v in ("h", "V", "theta", "delta_e", "xi1")])
    fb = np.array([float(b.dataset[v][-1]) for v in ("h", "V", "theta", "delta_e", "xi1")])
    np.testing.assert_allclose(fa, fb, rtol=1e-11)


@pytest.mark.parametrize("autopilot, modes", [("paper-l1", 1), ("paper-corrected", 3),
                                             ("mrac", 1), ("baseline", 2)])
def test_every_controller_state_has_one_name_and_the_logged_ones_are_the_logs(autopilot, modes):
    """A failing controller state is named as the log names it (it read "velocity controller
    state 1" beside a log of ``velocity_theta_hat``): each state one distinct name, and the
    estimates and filter states under exactly their names in the log."""
    from l1hsv import Vehicle
    from l1hsv.sim.simulate import _controller_state_names, _l1_state_name, prepare

    p = prepare(Vehicle.paper(modes), autopilot, BUILTIN["gamma-step"], t_final=1.0)
    names = _controller_state_names(p.pk)
    assert len(names) == p.pk.z0.size - p.pk.nx
    assert len({n for n, _, _ in names}) == len(names)
    # the cascade's own names of its states ("<loop>.<part>", "filter.<state>"), in order
    assert [n for n, _, _ in names] == [n.replace(".", "_", 1)
                                        for n in p.pk.cascade.state_names()]
    assert all(not n.startswith("controller state") for n, _, _ in names)
    r = simulate(Vehicle.paper(modes), autopilot, BUILTIN["gamma-step"], t_final=1.0)
    logged = {n for n, long_name, _ in names if long_name is not None}
    plant = set(Vehicle.paper(modes).state_names)
    assert logged <= set(r.log.variables) and logged, sorted(logged - set(r.log.variables))
    for j, (n, _, _) in enumerate(names):
        assert _l1_state_name(p.pk, p.pk.nx + j) == n
        assert n not in plant
    assert any(n.endswith("x_hat1") for n, long_name, _ in names if long_name is None)


def test_divergence_is_reported_with_time_and_state():
    # a servo far slower than the short period cannot hold it
    ap = paper_autopilot().replace(servo_omega_rad_s=0.5)
    r = simulate(autopilot=ap, scenario=BUILTIN["gamma-step"], t_final=60.0)
    assert r.status is Status.DIVERGED and not r.ok
    assert r.cause in (Cause.LEFT_ENVELOPE, Cause.NON_FINITE)
    # measured: the pitch loop's predictor turns non-finite first, at 6.7 s
    # (named as the log names the controller's states; a predictor's are not logged)
    assert r.cause is Cause.NON_FINITE and r.failed_state == "pitch_x_hat1"
    assert f"diverged at t = {r.t_fail_s:.4g} s" in r.message
    assert r.dataset.attrs["t_fail_s"] == r.t_fail_s
    assert r.dataset.attrs["failed_state"] == r.failed_state
    assert set(r.last_state) >= {"h", "V", "theta"}
    assert float(r.dataset.time[-1]) == pytest.approx(r.t_fail_s, abs=0.021)
    assert np.all(np.isfinite(r.dataset.theta.values))     # what was logged is kept


def test_leaving_the_envelope_stops_the_run_there():
    """The non-adaptive baseline with a servo far slower than the short period: theta runs
    away smoothly and the run stops when it leaves the envelope (|theta| > 1.2 rad), before
    anything is non-finite (measured: at 1.736 s, theta 1.205 rad, q 8.50 rad/s). The runaway
    grows about 7-fold a second from a pitch offset of 1e-5 rad; each tenfold smaller offset
    adds 0.32 s. Without the offset it grows from the trim's rounding residual, and its time
    depends on the last bits of the machine's arithmetic (8.754 s on one host, 18.12 s on
    another, for the same code)."""
    from l1hsv.autopilot.config import load_autopilot

    ap = load_autopilot("baseline").replace(servo_omega_rad_s=0.5)
    r = simulate(autopilot=ap, scenario=BUILTIN["gamma-step"], t_final=60.0,
                 initial_offset={"theta": 1e-5})
    assert r.status is Status.DIVERGED and r.cause is Cause.LEFT_ENVELOPE
    assert r.failed_state == "theta" and abs(r.last_state["theta"]) > 1.2
    assert r.t_fail_s == pytest.approx(1.736, abs=0.05)
    assert float(r.dataset.time[-1]) == pytest.approx(r.t_fail_s)   # the failing step logged
    # every logged state finite (the reference response is NaN at that off-grid last sample)
    assert np.all(np.isfinite(r.dataset.drop_vars("gamma_reference").to_array().values))


@pytest.mark.parametrize("kw,field", [({"dt": 0.0}, "dt"), ({"dt": 0.5}, "dt"),
                                      ({"t_final": -1.0}, "t_final"),
                                      ({"initial_offset": {"wing": 1.0}}, "initial_offset"),
                                      # outside the envelope at the start: named, not "dt"
                                      ({"initial_offset": {"theta": 2.0}},
                                       r"initial_offset\.theta.*\[-1\.2, 1\.2\] rad"),
                                      ({"log_dt": 1e-4}, "log_dt")])
def test_bad_arguments(kw, field):
    with pytest.raises(ParameterError, match=field):
        simulate(scenario=BUILTIN["speed-step"], **kw)


def test_result_is_labelled(runs):
    ds = runs["speed-step"].dataset
    for v in ("h", "V", "gamma", "theta", "q", "delta_e", "xi1", "T", "M_a", "gamma_cmd",
              "V_cmd", "h_cmd", "theta_cmd", "delta_e_cmd", "pitch_sigma_hat"):
        assert "units" in ds[v].attrs, v
    assert ds["V"].attrs["units"] == "m/s" and ds["T"].attrs["units"] == "N"
    assert ds.attrs["status"] == "ok" and ds.attrs["dt_s"] == 2e-3


def test_result_exports(runs, tmp_path):
    import xarray as xr

    r = runs["speed-step"]
    nc = r.to_netcdf(tmp_path / "speed.nc")
    csv = r.to_csv(tmp_path / "speed.csv")
    back = xr.open_dataset(nc)
    np.testing.assert_array_equal(back["V"].values, r.dataset["V"].values)
    assert back.attrs["status"] == "ok"
    back.close()
    header = csv.read_text().splitlines()[0].split(",")
    assert header[:3] == ["time_s", "h_m", "V_m_s"]
    data = np.loadtxt(csv, delimiter=",", skiprows=1)
    assert data.shape == (r.dataset.sizes["time"], len(header))


def test_the_log_gives_the_metrics_of_the_dataset_without_building_it(tmp_path):
    """The metrics read from a result's log (plain arrays, as a campaign reads them) equal those
    of its dataset and of the dataset read back from netCDF; reading the log builds no dataset."""
    import xarray as xr

    sc = BUILTIN["speed-step"]
    r = simulate(scenario=sc, t_final=60.0)
    from_log = scenario_metrics(r, sc)
    assert "dataset" not in vars(r)            # nothing built yet
    nc = r.to_netcdf(tmp_path / "run.nc")
    with xr.open_dataset(nc) as back:
        from_file = scenario_metrics(back, sc)
    from_ds = scenario_metrics(r.dataset, sc)
    assert from_log.keys() == from_ds.keys() == from_file.keys()
    for k, v in from_log.items():
        if isinstance(v, float) and math.isnan(v):
            assert math.isnan(from_ds[k]) and math.isnan(from_file[k]), k
        else:
            assert v == from_ds[k] == from_file[k], k
    assert set(r.log.variables) == set(r.dataset.data_vars)
    assert r.dataset.attrs == {**r.log.attrs, **r.provenance()}
    assert r.dataset is r.dataset              # built once


def test_a_result_written_from_its_log_is_the_file_of_its_dataset(tmp_path):
    """netCDF and CSV written straight from a result's log (netCDF4, numpy: no dataset built)
    open to what xarray writes of its dataset: the same variables, values, attributes and
    encoding; the CSV files are equal byte for byte."""
    import xarray as xr

    from l1hsv._io import write_csv, write_netcdf

    r = simulate(scenario=BUILTIN["gamma-step"], t_final=30.0)
    a_nc, a_csv = write_netcdf(r, tmp_path / "a.nc"), write_csv(r, tmp_path / "a.csv")
    assert "dataset" not in vars(r)
    b_nc, b_csv = (write_netcdf(r.dataset, tmp_path / "b.nc"),
                   write_csv(r.dataset, tmp_path / "b.csv"))
    with xr.open_dataset(a_nc) as a, xr.open_dataset(b_nc) as b:
        xr.testing.assert_identical(a, b)
        assert list(a.data_vars) == list(b.data_vars) == list(r.dataset.data_vars)
        for name in ("time", "V", "gamma_reference"):
            assert a[name].encoding["dtype"] == b[name].encoding["dtype"]
            assert np.isnan(a[name].encoding["_FillValue"]) and np.isnan(
                b[name].encoding["_FillValue"])
        for name in r.dataset.data_vars:
            np.testing.assert_array_equal(a[name].values, r.dataset[name].values)
    assert a_csv.read_bytes() == b_csv.read_bytes()


def test_a_saturated_command_does_not_wind_up():
    # with thrust limited to 14 kN the 100 m/s speed step holds the limit for about 120 s;
    # without anti-windup this run diverged at t = 61.6 s (measured before the fix)
    ap = paper_autopilot().replace(thrust_max_N=14000.0)
    r = simulate(autopilot=ap, scenario=BUILTIN["speed-step"], t_final=600.0)
    assert r.ok, r.message
    ds = r.dataset
    assert float(ds["T"].max()) <= 14000.0 + 1e-6
    assert float((ds["T"] >= 14000.0 - 1e-3).mean()) > 0.1     # it really was saturated
    m = scenario_metrics(ds, BUILTIN["speed-step"])
    assert m["reaches_command"]
    assert m["overshoot_pct"] < 1.0                             # measured 0.002 %
    assert float(np.abs(ds.u_velocity).max()) < 200.0           # measured 94


def test_structure_code_round_trips_and_validates():
    from l1hsv.autopilot import cascade as C
    from l1hsv.sim import engine as E

    ccode = C.structure_code([(2, 1, 1), (1, 1, 1), (1, 2, 1), (1, 1, 1)])
    code = E.structure_code(2, ccode)
    n_modes, nx, nz, back = E._layout(code)
    end, offs, sp, sg, sv, sa = C.layout(back, nx)
    assert (n_modes, back, sp, sg, sv, sa) == (2, ccode, (2, 1, 1), (1, 1, 1), (1, 2, 1),
                                                (1, 1, 1))
    assert offs == (11, 17, 22, 28, 33) and nz == end == 33   # 7 + 2*2 plant states, loops
    # with a sensor filter of 3 states, after the loops
    code = E.structure_code(2, C.structure_code([(2, 1, 1), (1, 1, 1), (1, 2, 1), (1, 1, 1)], 3))
    end, offs, *_ = C.layout(E._layout(code)[3], 11)
    assert offs[4] == 33 and end == E._layout(code)[2] == 36
    with pytest.raises(ParameterError, match="filter_states"):
        C.structure_code([(2, 1, 1), (1, 1, 1), (1, 2, 1), (1, 1, 1)], 16)
    with pytest.raises(ParameterError, match="pitch_n"):
        C.structure_code([(16, 1, 1), (1, 1, 1), (1, 1, 1), (1, 1, 1)])
    with pytest.raises(ParameterError, match="structure"):
        C.structure_code([(1, 1, 1)])
    with pytest.raises(ParameterError, match="n_modes"):
        E.structure_code(0, ccode)


_PURE_DERIVS = """
import sys
import numpy as np
from tests.test_sim import _packed
from l1hsv.sim import engine as E
for n_modes, name in ((1, "gamma-step"), (2, "altitude-step")):
    pk = _packed(n_modes, name)
    Z = np.load(f"{sys.argv[1]}/z_{n_modes}.npy")
    f = E.closed_loop_rhs(pk.data, pk.code)
    np.save(f"{sys.argv[1]}/dz_{n_modes}.npy", np.array([f(60.0, z) for z in Z]))
"""


def _packed(n_modes, name):
    from l1hsv.autopilot.synthesis import synthesize
    from l1hsv.sim.simulate import pack
    from l1hsv.vehicle.linearize import linearize
    from l1hsv.vehicle.model import Vehicle

    sc = BUILTIN[name]
    v = Vehicle.paper(n_modes)
    ap = paper_autopilot()
    op = trim(v, speed_m_s=sc.start.speed_m_s, altitude_m=sc.start.altitude_m)
    return pack(v, ap, synthesize(ap, op, linearize(op)), op, sc)


def test_specialised_derivative_equals_the_plain_python_source(tmp_path):
    """The compiled derivative, specialised on its structure code (constant sizes and offsets),
    equals the same source run as plain Python (NUMBA_DISABLE_JIT=1, where every size is read at
    run time), at states around trim and far enough from it that commands hit their limits (the
    anti-windup branch), for 1 mode with the flight-path outer loop and 2 modes with the
    altitude loop."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    from l1hsv.sim import engine as E

    rng = np.random.default_rng(4)
    want = {}
    for n_modes, name in ((1, "gamma-step"), (2, "altitude-step")):
        pk = _packed(n_modes, name)
        scale = np.maximum(np.abs(pk.z0), 1e-3)
        Z = pk.z0 + scale * rng.normal(0.0, 1e-3, (12, pk.z0.size))
        Z[6:] = pk.z0 + scale * rng.normal(0.0, 0.5, (6, pk.z0.size))   # limits reached
        np.save(tmp_path / f"z_{n_modes}.npy", Z)
        f = E.closed_loop_rhs(pk.data, pk.code)
        want[n_modes] = np.array([f(60.0, z) for z in Z])
    root = Path(__file__).resolve().parents[1]
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1",
           "PYTHONPATH": os.pathsep.join([str(root), os.environ.get("PYTHONPATH", "")])}
    subprocess.run([sys.executable, "-c", _PURE_DERIVS, str(tmp_path)], env=env, check=True,
                   cwd=root, timeout=600)
    for n_modes, d in want.items():
        got = np.load(tmp_path / f"dz_{n_modes}.npy")
        assert np.all(np.isfinite(d))
        np.testing.assert_allclose(d, got, rtol=1e-12, atol=1e-12 * np.abs(d).max())


def test_a_scenario_given_by_name_is_the_built_in_and_an_unknown_name_is_refused():
    """simulate takes a scenario's name as a Case does: the built-in's run, bit for bit; a
    name that is neither a built-in nor a file is a ParameterError naming it."""
    by_name = simulate(None, "paper-l1", "gamma-step", t_final=2.0)
    by_object = simulate(None, "paper-l1", BUILTIN["gamma-step"], t_final=2.0)
    assert np.array_equal(by_name.dataset["h"].values, by_object.dataset["h"].values)
    with pytest.raises(ParameterError, match="no-such-manoeuvre"):
        simulate(None, "paper-l1", "no-such-manoeuvre", t_final=2.0)


def test_a_step_at_the_first_sample_is_measured_from_the_command_before_it():
    """A gamma step at t = 0: the log holds only the value after it, so the step is measured
    from the scenario's trim value (it was measured from the stepped value: a step of 0)."""
    from l1hsv.scenarios import Scenario, Step

    base = BUILTIN["gamma-step"]
    sc = Scenario("step-at-0", base.start, {"gamma": Step(0.0, math.radians(1.0))},
                  t_final_s=60.0)
    m = scenario_metrics(simulate(None, "paper-l1", sc).dataset, sc)
    assert m["step_size_rad"] == math.radians(1.0)
    assert m["initial_value_rad"] == 0.0 and "does not change" not in (m["reason"] or "")
    assert m["steady_state_error_pct"] == pytest.approx(
        100 * (math.radians(1.0) - m["final_value_rad"]) / math.radians(1.0))


def test_a_doublet_is_said_to_have_no_net_step():
    from l1hsv.scenarios import Doublet, Scenario

    base = BUILTIN["gamma-step"]
    sc = Scenario("doublet", base.start, {"gamma": Doublet(10.0, math.radians(0.5), 3.0)},
                  t_final_s=40.0)
    m = scenario_metrics(simulate(None, "paper-l1", sc).dataset, sc)
    assert m["step_size_rad"] == 0.0 and "doublet" in m["reason"]
    assert math.isnan(m["settling_time_s"])


@pytest.mark.parametrize("channel, value", [
    ("altitude", 91_440.0),                   # above the atmosphere table: 300,000 ft
    ("speed", -100.0),
])
def test_a_command_outside_the_envelope_is_refused_before_the_run(channel, value):
    """A run must leave the envelope to follow such a command: refused with the channel's
    key, the value in SI and in feet and the range, instead of a run that ends 'diverged'
    after a chase of dt; a command that leaves it only after the run's end is flown."""
    from l1hsv.scenarios import Scenario, Step

    base = BUILTIN["gamma-step"]
    outer = "altitude" if channel == "altitude" else "gamma"
    sc = Scenario("far", base.start, {channel: Step(10.0, value)}, outer=outer,
                  primary=channel, t_final_s=20.0)
    with pytest.raises(ParameterError, match=rf"commands\.{channel}: asks for {value:g} .* ft"):
        simulate(None, "paper-l1", sc)
    assert simulate(None, "paper-l1", sc, t_final=5.0).ok


def test_a_flight_path_command_beyond_the_envelope_is_flown_saturated():
    """The cascade holds the flight-path command within the autopilot's gamma_cmd_max of trim:
    a command of -89 deg is not refused, it flies as -10 deg and stays in the envelope."""
    from l1hsv.scenarios import Scenario, Step

    base = BUILTIN["gamma-step"]
    sc = Scenario("dive", base.start, {"gamma": Step(1.0, math.radians(-89.0))}, t_final_s=8.0)
    r = simulate(None, "paper-l1", sc)
    assert r.ok
    assert r.dataset["gamma_cmd"].values.min() == pytest.approx(math.radians(-10.0))


def test_the_logged_spacing_is_the_one_reported_and_the_last_step_is_logged():
    """log_dt is rounded to whole steps: the dataset says the spacing it has (0.02 s at
    dt = 3 ms is 7 steps, 0.021 s), not the one asked for. The run's 333 steps are not a
    multiple of 7: its last step is logged as well, off the grid, at t_final_s (the reference
    system, computed on the grid, is NaN there)."""
    r = simulate(Vehicle.paper(), "baseline", "gamma-step", dt=3e-3, t_final=1.0)
    t = r.dataset["time"].values
    assert r.dataset.attrs["log_dt_s"] == pytest.approx(0.021, rel=1e-12)
    assert np.allclose(np.diff(t[:-1]), r.dataset.attrs["log_dt_s"], rtol=1e-9)
    assert t.size == 333 // 7 + 2 and t[-1] == r.dataset.attrs["t_final_s"] == 333 * 3e-3
    ref = r.dataset["gamma_reference"].values
    assert np.all(np.isfinite(ref[:-1])) and np.isnan(ref[-1])


@pytest.mark.parametrize("kwargs, field", [
    ({"scenario": 5}, "scenario"),
    ({"scenario": {}}, "scenario"),
    ({"autopilot": 3}, "autopilot"),
    ({"vehicle": "paper"}, "vehicle"),
    ({"design_vehicle": "x"}, "design_vehicle"),
    ({"initial_offset": [1, 2]}, "initial_offset"),
    ({"initial_offset": {"q": "a"}}, "initial_offset.q"),
    ({"max_steps": "x"}, "max_steps"),
    ({"t_final": [10]}, "t_final"),
    ({"dt": True}, "dt"),
])
def test_arguments_of_the_wrong_kind_are_named(kwargs, field):
    """Not an AttributeError or a TypeError from deep inside."""
    args = {"scenario": "gamma-step", **kwargs}
    with pytest.raises(ParameterError) as exc:
        simulate(**args)
    assert exc.value.field == field


def test_cases_trim_and_linearize_name_arguments_of_the_wrong_kind():
    from l1hsv import Case
    from l1hsv.sim.simulate import _number
    from l1hsv.vehicle.linearize import linearize

    for make, field in ((lambda: Case(5), "scenario"),
                        (lambda: Case("gamma-step", autopilot=7), "autopilot"),
                        (lambda: trim(3), "vehicle"),
                        (lambda: trim(speed_m_s="2380"), "speed_m_s"),
                        (lambda: trim(altitude_ft="85000"), "altitude_ft"),
                        (lambda: linearize("x"), "op")):
        with pytest.raises(ParameterError) as exc:
            make()
        assert exc.value.field == field
    assert _number(np.float32(0.002), "dt") == pytest.approx(0.002)   # numpy numbers are numbers


@pytest.mark.parametrize("start, field", [
    ({"speed_m_s": 2380.0, "altitude_ft": 85000.0, "gamma_deg": 45.0}, "start.gamma_deg"),
    ({"speed_m_s": 2380.0, "altitude_ft": 85000.0, "gamma_rad": -0.6}, "start.gamma_rad"),
])
def test_a_start_angle_out_of_range_is_named_as_the_file_gives_it(start, field):
    from l1hsv.scenarios.files import scenario_from_dict

    with pytest.raises(ParameterError) as exc:
        scenario_from_dict({"name": "s", "t_final_s": 10.0, "outer": "gamma", "start": start})
    assert exc.value.field == field


def test_a_compile_is_announced_and_a_load_is_not(monkeypatch, tmp_path):
    """The notice of a compile (minutes, once per structure) is given when the cache does not
    hold the loop, never when it does or when the loop is loaded in the process; numba's
    cache index is found for a real loop (if numba moved it, ``cached`` says None and this
    fails)."""
    from types import SimpleNamespace

    from l1hsv.sim import engine as E
    from l1hsv.sim import simulate as S

    said = []
    monkeypatch.setattr(S, "compile_notice", said.append)
    monkeypatch.setattr(S, "_ANNOUNCED", set())

    def stub(signatures, index):
        return SimpleNamespace(signatures=signatures, _cache=SimpleNamespace(
            _cache_file=SimpleNamespace(_index_path=str(index))))

    present = tmp_path / "run.nbi"
    present.write_text("")
    absent = tmp_path / "absent.nbi"
    S.notice_compile(1, [stub([], present), stub([], absent)], "5 modes, the l1 controller")
    assert len(said) == 1 and "compiling the closed loop for 5 modes" in said[0]
    S.notice_compile(1, [stub([], absent)], "x")               # said once per structure
    S.notice_compile(2, [stub([], present)], "x")              # in the cache: loaded
    S.notice_compile(3, [stub(["sig"], absent)], "x")          # already in the process
    assert len(said) == 1
    simulate(scenario=BUILTIN["speed-step"], t_final=1.0)      # loaded (or compiled) here
    run = E.runner(S.prepare(scenario=BUILTIN["speed-step"], t_final=1.0).pk.code)
    assert S.cached(run) is True


def test_a_flight_beyond_the_aerodynamic_models_mach_range_is_told():
    """A speed step from near Mach 10 takes the flight past the aerodynamic model's range
    [6, 10]: the run goes on (the model extrapolated), and the result says from when, with the
    Mach numbers flown; a run inside the range says nothing."""
    from l1hsv.scenarios import scenario_from_dict

    sc = scenario_from_dict({"name": "mach10", "t_final_s": 40.0, "primary": "speed",
                             "start": {"speed_m_s": 2960.0, "altitude_ft": 85000.0},
                             "commands": {"speed": {"type": "step", "t_s": 5.0,
                                                    "to_m_s": 3060.0}}})
    r = simulate(scenario=sc, dt=1e-3)
    mach = r.log["V"] / r.log["speed_of_sound"]
    first = float(r.log.time[np.flatnonzero(mach > 10.0)[0]])
    assert r.t_mach_out_s == first and 5.0 < first < 40.0
    assert r.log.attrs["t_mach_out_s"] == first
    assert r.log.attrs["mach_max_flown"] == float(mach.max()) > 10.0
    assert "outside the aerodynamic model's Mach range [6, 10]" in r.message
    inside = simulate(scenario=BUILTIN["speed-step"], t_final=20.0)
    assert inside.t_mach_out_s is None and math.isnan(inside.log.attrs["t_mach_out_s"])
    assert "Mach range" not in inside.message


def test_a_run_longer_than_its_scenario_flies_the_commands_on(tmp_path):
    """A scenario of 40 s (a ramp over 10-70 s, a speed step at 55 s) run for 80 s: the commands
    follow the file's definition past 40 s (they were held at their 40 s values: the ramp frozen
    at 1.5 deg, the speed step lost), and the run records the scenario it flew."""
    from l1hsv.scenarios import load_scenario

    f = tmp_path / "ramp.toml"
    f.write_text('name = "ramp-long"\nt_final_s = 40\n[start]\nspeed_m_s = 2380\n'
                 'altitude_ft = 85000\n[commands.gamma]\ntype = "ramp"\nt_start_s = 10\n'
                 't_end_s = 70\nto_deg = 3\n[commands.speed]\ntype = "step"\nt_s = 55\n'
                 'to_m_s = 2400\n')
    sc = load_scenario(f)
    r = simulate(scenario=sc, t_final=80.0, log_dt=0.1)
    t = r.log.time
    at = {x: int(np.searchsorted(t, x)) for x in (30.0, 50.0, 60.0, 75.0)}
    assert np.degrees(r.log["gamma_cmd"][at[30.0]]) == pytest.approx(1.0)
    assert np.degrees(r.log["gamma_cmd"][at[50.0]]) == pytest.approx(2.0)
    assert np.degrees(r.log["gamma_cmd"][at[75.0]]) == pytest.approx(3.0)
    assert r.log["V_cmd"][at[50.0]] == 2380.0 and r.log["V_cmd"][at[60.0]] == 2400.0
    assert json.loads(r.dataset.attrs["scenario_json"])["t_final_s"] == 80.0


@pytest.mark.parametrize("kwargs, field", [
    ({"input_delay_s": [1, 2]}, "input_delay_s"),
    ({"sensor_noise": "q"}, "sensor_noise")])
def test_delays_and_noise_that_are_not_mappings_are_named(kwargs, field):
    """dict() of them raised TypeError / ValueError."""
    from l1hsv.errors import ParameterError
    from l1hsv.sim.simulate import simulate

    with pytest.raises(ParameterError, match="must be a mapping") as exc:
        simulate(scenario="speed-step", t_final=5.0, **kwargs)
    assert exc.value.field == field


def test_a_file_that_is_not_a_runs_netcdf_is_named(tmp_path):
    """xarray's ValueError (no engine for a text file), a folder, a missing attribute
    (KeyError 'dt_s') or scenario key (KeyError 'outer') escaped untyped."""
    import json

    from l1hsv.errors import ParameterError
    from l1hsv.sim.simulate import SimResult, rerun, simulate

    text = tmp_path / "notes.nc"
    text.write_text("not netCDF")
    for path in (text, tmp_path, tmp_path / "missing.nc"):
        with pytest.raises(ParameterError) as exc:
            SimResult.from_netcdf(path)
        assert exc.value.field == "path" and "\n" not in str(exc.value)
    attrs = dict(simulate(scenario="speed-step", t_final=5.0).dataset.attrs)
    no_dt = {k: v for k, v in attrs.items() if k != "dt_s"}
    spec = json.loads(attrs["scenario_json"])
    del spec["outer"]
    for broken in (no_dt, {**attrs, "scenario_json": json.dumps(spec)}):
        with pytest.raises(ParameterError, match="does not record a run") as exc:
            rerun(broken)
        assert exc.value.field == "netcdf"


@pytest.mark.parametrize("to_deg, said", [(12.0, True), (3.0, False), (-10.0, False)])
def test_a_gamma_command_beyond_the_autopilots_limit_is_said(to_deg, said):
    """The cascade limits the flight-path command to trim +- gamma_cmd_max (10 deg): a 12 deg
    step was flown at 10 deg and its metrics read against 10 deg with nothing said."""
    from l1hsv.scenarios import Scenario, Start, Step

    sc = Scenario("g", Start(2380.0, 25908.0), {"gamma": Step(5.0, math.radians(to_deg))},
                  t_final_s=10.0)
    r = simulate(autopilot="paper-corrected", scenario=sc, atmosphere="frozen", dt=1e-3)
    assert ("beyond the autopilot's gamma_cmd_max 10 deg" in r.message) is said
    if said:
        assert "moves 12 deg from trim" in r.message and r.log.attrs["message"] == r.message
        assert np.max(r.log["gamma_cmd"]) == pytest.approx(math.radians(10.0), rel=1e-12)


@pytest.mark.parametrize("key, value", [("max_steps", math.nan), ("max_steps", 0),
                                        ("max_steps", -1), ("max_steps", 1.5),
                                        ("max_log_bytes", -1.0), ("max_log_bytes", math.nan)])
def test_the_run_limits_are_checked_by_name(key, value):
    """NaN had removed the step limit; 0, -1 and a negative byte budget were blamed on
    t_final ("more than max_steps = -1")."""
    with pytest.raises(ParameterError, match=key):
        simulate(scenario=BUILTIN["speed-step"], t_final=1.0, **{key: value})


def test_a_log_spacing_longer_than_the_run_is_recorded_as_flown():
    r = simulate(scenario=BUILTIN["speed-step"], t_final=55.0, dt=0.004, log_dt=1000.0)
    assert r.log.time.tolist() == [0.0, pytest.approx(55.0)]
    assert r.log.attrs["log_dt_s"] == pytest.approx(55.0)


def test_a_run_written_by_another_version_is_run_again_with_a_warning():
    import warnings

    import l1hsv
    from l1hsv.sim.simulate import rerun

    r = simulate(scenario="speed-step", t_final=5.0)
    attrs = dict(r.dataset.attrs)
    with warnings.catch_warnings():
        warnings.simplefilter("error")                      # this version's own: no warning
        same = rerun(attrs)
    attrs["l1hsv_version"] = "9.9.9"
    with pytest.warns(UserWarning, match=f"l1hsv 9.9.9.*again with {l1hsv.__version__}"):
        other = rerun(attrs)
    np.testing.assert_array_equal(other.log["V"], same.log["V"])


def test_a_recorded_run_a_newer_rule_refuses_says_so():
    """A file with noise sampled every 0.015 s at dt 2 ms (flown before the noise's period had
    to be a whole number of steps): the refusal names the file, not noise_period_s."""
    import json

    from l1hsv.errors import ParameterError
    from l1hsv.sim.simulate import rerun, simulate

    attrs = dict(simulate(scenario="speed-step", t_final=5.0, sensor_noise={"q": 1e-4})
                 .dataset.attrs)
    noise = json.loads(attrs["sensor_noise_json"]) | {"period_s": 0.015}
    with pytest.raises(ParameterError, match="cannot be flown by l1hsv") as exc:
        rerun({**attrs, "sensor_noise_json": json.dumps(noise)})
    assert exc.value.field == "netcdf" and "noise_period_s" in exc.value.message
    with pytest.raises(ParameterError, match="max_steps"):         # the caller's own limit
        rerun(attrs, max_steps=10)
