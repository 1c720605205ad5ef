"""The three shipped controllers through the one seam: each is what it claims to be, and each
flies the paper's three manoeuvres (docs/autopilot.md)."""

import numpy as np
import pytest

from l1hsv.autopilot.config import load_autopilot
from l1hsv.scenarios import BUILTIN
from l1hsv.sim.simulate import SimResult, Status, simulate


@pytest.fixture(scope="module")
def runs():
    return {(c, s): simulate(autopilot=c, scenario=BUILTIN[s])
            for c in ("mrac", "baseline") for s in BUILTIN}


@pytest.mark.parametrize("scenario", list(BUILTIN))
def test_the_baseline_flies_each_manoeuvre(runs, scenario):
    r = runs[("baseline", scenario)]
    assert r.dataset.attrs["controller"] == "baseline"
    assert r.status is Status.OK, r.message
    assert np.all(np.isfinite(r.dataset["gamma"].values))


@pytest.mark.parametrize("scenario", list(BUILTIN))
def test_mrac_loses_the_vehicle_within_seconds_in_each_manoeuvre(runs, scenario):
    """MRAC (the paper's adaptive laws and gains, the filter removed) diverges in every
    manoeuvre, 2.55-2.67 s after the start at dt = 2 ms (measured), before any command moves:
    the direct cancellation of estimates adapting at Gamma = 30000 through the servo. It is the
    loop, not the step: 2.67, 2.79 and 2.93 s at 2, 0.5 and 0.125 ms in the speed step
    (docs/autopilot.md). The run is a result with its cause, not a crash."""
    r = runs[("mrac", scenario)]
    assert r.dataset.attrs["controller"] == "mrac"
    assert r.status is Status.DIVERGED and r.cause is not None, r.message
    assert 1.0 < r.t_fail_s < 10.0
    assert r.t_stiff_s is not None and r.t_stiff_s < r.t_fail_s


def _loop_signals(ds, ap, loop):
    """(x [measured loop state, rows], r) of ``loop`` along a run, from the logged signals."""
    x0 = {k: float(ds[k][0]) for k in ("h", "V", "gamma", "theta")}
    su = ap.state_units
    if loop == "pitch":
        return (np.column_stack([ds.theta - x0["theta"], ds.q]),
                ds.theta_cmd.values - x0["theta"])
    if loop == "gamma":
        return (su["gamma"] * (ds.gamma.values[:, None] - x0["gamma"]),
                su["gamma"] * (ds.gamma_cmd.values - x0["gamma"]))
    return (su["velocity"] * (ds.V.values[:, None] - x0["V"]),
            su["velocity"] * (ds.V_cmd.values - x0["V"]))


@pytest.mark.parametrize("loop", ["pitch", "gamma", "velocity"])
def test_mrac_control_cancels_the_whole_estimate_at_every_sample(runs, loop):
    """u = (k_g r - theta_hat ||x||_inf - sigma_hat) / omega_hat: C(s) = 1, at every logged
    sample."""
    ds = runs[("mrac", "gamma-step")].dataset      # up to its divergence at 2.57 s
    ap = load_autopilot("mrac")
    x, r = _loop_signals(ds, ap, loop)
    d = ap.designs[loop]
    want = (d.k_g * r - ds[f"{loop}_theta_hat"].values * np.max(np.abs(x), axis=1)
            - ds[f"{loop}_sigma_hat"].values) / ds[f"{loop}_omega_hat"].values
    got = ds[f"u_{loop}"].values
    # measured: identical (the same operations in the same order); 1e-13 of the largest allowed
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-13 * np.abs(got).max())
    assert np.abs(ds[f"{loop}_sigma_hat"].values).max() > 0     # and it did adapt


@pytest.mark.parametrize("scenario", list(BUILTIN))
def test_the_baseline_holds_its_estimates_at_their_initial_values(runs, scenario):
    ds = runs[("baseline", scenario)].dataset
    ap = load_autopilot("baseline")
    for loop in ("pitch", "gamma", "velocity", "altitude"):
        d = ap.designs[loop]
        assert np.all(ds[f"{loop}_sigma_hat"].values == d.sigma0)
        assert np.all(ds[f"{loop}_omega_hat"].values == d.omega0)
        assert np.all(ds[f"{loop}_theta_hat"].values == d.theta0[0])


def test_the_three_controllers_differ(runs):
    l1 = simulate(scenario=BUILTIN["speed-step"]).dataset
    for c in ("mrac", "baseline"):
        other = runs[(c, "speed-step")].dataset
        n = other.sizes["time"]
        assert np.abs(other["T"].values - l1["T"].values[:n]).max() > 1.0


def test_a_run_recreated_from_its_file_gives_the_same_numbers(tmp_path):
    r = simulate(autopilot="baseline", scenario=BUILTIN["speed-step"], t_final=80.0,
                 initial_offset={"theta": 1e-3}, atmosphere="frozen")
    path = r.to_netcdf(tmp_path / "run.nc")
    again = SimResult.from_netcdf(path)
    assert again.status is r.status is Status.OK
    assert again.dataset.attrs["atmosphere"] == r.dataset.attrs["atmosphere"]
    for k in ("h", "V", "gamma", "theta", "T", "velocity_omega_hat"):
        np.testing.assert_array_equal(again.dataset[k].values, r.dataset[k].values)


def test_an_unknown_controller_is_rejected_with_the_key():
    from l1hsv.errors import ParameterError

    with pytest.raises(ParameterError, match=r"controller\.law"):
        load_autopilot("paper-l1").replace(controller="lqr")


@pytest.mark.parametrize("scenario", list(BUILTIN))
def test_the_piecewise_constant_law_flies_each_manoeuvre_in_the_autopilot(scenario):
    """The library's piecewise-constant law in every loop of the cascade, sampling every 2 ms.
    Measured: the metrics of the projection law within 1 % (gamma step settles on its own final
    value in 110.9 s against 110.2 s; speed 148.7 s; altitude 120.4 s, 21.1 % short), and no
    stiffness: it has no continuous adaptation for the step to resolve."""
    from l1hsv.metrics import scenario_metrics

    r = simulate(autopilot="paper-l1-piecewise", scenario=BUILTIN[scenario])
    assert r.status is Status.OK, r.message
    assert r.dataset.attrs["controller"] == "l1-piecewise"
    m = scenario_metrics(r.dataset, BUILTIN[scenario])
    ref = {"gamma-step": 110.2, "speed-step": 148.7, "altitude-step": 120.5}[scenario]
    assert m["settling_time_s"] == pytest.approx(ref, rel=0.01)
    assert np.abs(r.dataset["pitch_sigma_um_hat"].values).max() > 0    # it samples


def test_the_piecewise_law_needs_a_step_that_divides_its_period():
    from l1hsv.errors import ParameterError

    with pytest.raises(ParameterError, match="divide"):
        simulate(autopilot="paper-l1-piecewise", scenario=BUILTIN["speed-step"], dt=1.5e-3,
                 t_final=10.0)


@pytest.mark.parametrize("change, key", [({"thrust_max_N": 5000.0}, "limits.thrust_max_N"),
                                         ({"thrust_min_N": 2e4}, "limits.thrust_min_N"),
                                         ({"delta_e_max_rad": 0.1}, "limits.delta_e_max_deg")])
def test_a_trim_outside_the_autopilots_limits_is_refused(change, key):
    """A thrust limit of 5000 N against 11,200 N at trim was flown (the speed fell 170 m/s,
    'ok') and analysed (the pinned speed loop with infinite margins), nothing said."""
    from l1hsv.autopilot.config import load_autopilot
    from l1hsv.errors import ParameterError
    from l1hsv.sim.analysis import analyze
    from l1hsv.sim.simulate import simulate

    ap = load_autopilot("paper-corrected").replace(**change)
    with pytest.raises(ParameterError, match="would start saturated") as exc:
        simulate(autopilot=ap, scenario="speed-step", t_final=5.0)
    assert exc.value.field == key
    with pytest.raises(ParameterError, match="would start saturated"):
        analyze(autopilot=ap)
