"""Input time delays and sensor noise in the compiled loop, and the delay-margin search."""

import math

import numpy as np
import pytest

from l1hsv.errors import ParameterError
from l1hsv.l1.analysis import delay_margin_tf
from l1hsv.scenarios import load_scenario
from l1hsv.sim import engine as E
from l1hsv.sim.simulate import sensors_block, simulate
from l1hsv.studies.delay_margin import bisect_delay, tracks, with_adaptation_gain


def test_the_delay_line_holds_the_elevator_command_back():
    """The servo's moment at t is made of the elevator command at t - tau (logged, before the
    delay) and the elevator's own state at t: M_a = M_a* + J (w^2 (de_cmd(t - tau) - de) -
    2 zeta w de'), every logged sample; before t = tau, the command at 0."""
    dt, lag = 1e-3, 7
    r = simulate(None, "paper-l1", load_scenario("speed-step"), dt=dt, log_dt=dt, t_final=12.0,
                 input_delay_s={"elevator": lag * dt})
    assert r.ok
    ds = r.dataset
    cmd, de, dde, ma = (ds[v].values for v in ("delta_e_cmd", "delta_e", "delta_e_dot", "M_a"))
    from l1hsv.autopilot.config import load_autopilot

    ap = load_autopilot("paper-l1")
    J, w, z = r.gains.servo_J, ap.servo_omega_rad_s, ap.servo_zeta
    ma0 = ma[0] - J * w * w * (cmd[0] - de[0]) + J * 2 * z * w * dde[0]
    held = np.concatenate([np.full(lag, cmd[0]), cmd[:-lag]])
    want = ma0 + J * (w * w * (held - de) - 2 * z * w * dde)
    np.testing.assert_allclose(ma, want, rtol=1e-9, atol=1e-9 * np.max(np.abs(ma)))
    # and it is not the undelayed moment: the check can fail
    now = ma0 + J * (w * w * (cmd - de) - 2 * z * w * dde)
    assert np.max(np.abs(ma - now)) > 1e3 * np.max(np.abs(ma - want))


def test_zero_delays_and_noise_are_the_exact_loop():
    sc = load_scenario("speed-step")
    a = simulate(None, "paper-l1", sc, t_final=20.0)
    b = simulate(None, "paper-l1", sc, t_final=20.0, input_delay_s={"thrust": 0.0},
                 sensor_noise={"q": 0.0})
    for v in ("V", "h", "theta", "delta_e_cmd", "T"):
        np.testing.assert_array_equal(a.dataset[v].values, b.dataset[v].values)


@pytest.mark.parametrize("kwargs,field", [
    ({"input_delay_s": {"elevator": 1e-4}}, "input_delay_s.elevator"),     # below dt
    ({"input_delay_s": {"elevator": -0.01}}, "input_delay_s.elevator"),
    ({"input_delay_s": {"thrust": 2.0}}, "input_delay_s.thrust"),
    ({"input_delay_s": {"rudder": 0.01}}, "input_delay_s"),
    ({"sensor_noise": {"alpha": 0.1}}, "sensor_noise"),
    ({"sensor_noise": {"q": -1.0}}, "sensor_noise.q"),
    ({"sensor_noise": {"q": 1e-3}, "noise_seed": -1}, "noise_seed"),
    ({"sensor_noise": {"q": 1e-3}, "noise_period_s": 0.0}, "noise_period_s"),
    # not a whole number of steps of dt = 2 ms (or shorter than one): the run depended on dt
    ({"sensor_noise": {"q": 1e-3}, "noise_period_s": 0.005}, "noise_period_s"),
    ({"sensor_noise": {"q": 1e-3}, "noise_period_s": 0.001}, "noise_period_s"),
])
def test_bad_delays_and_noise_are_refused_with_the_key_named(kwargs, field):
    with pytest.raises(ParameterError) as exc:
        simulate(None, "paper-l1", load_scenario("speed-step"), t_final=1.0, **kwargs)
    assert exc.value.field == field


def test_noise_held_over_whole_steps_does_not_depend_on_the_step():
    """The noise changes at its sample times: with dt dividing the period every step sees one
    sample, and the run converges as RK4 does, fourth order (a period of 5 ms at dt 4, 2 and
    1 ms had moved q by 4.5e-5, 2.2e-5 and then 7.6e-11 rad/s: first order while a step
    crossed sample times; refused now at 4 ms); a noiseless run takes any step."""
    import numpy as np

    kw = {"t_final": 60.0, "sensor_noise": {"q": 1e-4}, "noise_seed": 3, "noise_period_s": 0.01}
    with pytest.raises(ParameterError, match=r"noise_period_s.*2\.5 steps"):
        simulate(None, "baseline", "speed-step", dt=4e-3, **kw)
    q = [simulate(None, "baseline", "speed-step", dt=dt, **kw).log["q"]
         for dt in (2e-3, 1e-3, 5e-4)]
    d = [float(np.max(np.abs(q[i] - q[i + 1]))) for i in range(2)]
    assert d[0] / d[1] > 12       # fourth order: 16 (measured 16.6); first order would be 2
    assert simulate(None, "baseline", "speed-step", dt=4e-3, t_final=1.0).ok


def test_an_ode_solver_is_refused_a_delay_equation():
    from l1hsv.autopilot.config import load_autopilot
    from l1hsv.autopilot.synthesis import synthesize
    from l1hsv.sim.simulate import pack
    from l1hsv.vehicle.linearize import linearize
    from l1hsv.vehicle.model import Vehicle
    from l1hsv.vehicle.trim import trim

    sc = load_scenario("speed-step")
    v = Vehicle.paper(1)
    ap = load_autopilot("paper-l1")
    op = trim(v, speed_m_s=sc.start.speed_m_s, altitude_m=sc.start.altitude_m)
    pk = pack(v, ap, synthesize(ap, op, linearize(op)), op, sc,
              sensors=E.pack_sensors((0.0, 0.01)))
    with pytest.raises(ParameterError, match="delay equation"):
        E.closed_loop_rhs(pk.data, pk.code)
    # the undelayed loop's derivative, on request (the start check's Jacobian)
    assert np.all(np.isfinite(E.closed_loop_rhs(pk.data, pk.code, ignore_delays=True)(
        0.0, pk.z0)))


def test_sensor_noise_is_seeded_white_and_reaches_the_loop():
    noise = {"q": 2e-4, "theta": 1e-4}
    blk = sensors_block((0.0, 0.0), noise, 7, 0.01, 400.0)
    n = int(blk[E.SN_N])
    s = blk[E.SN_HEADER:].reshape(n, E.N_MEASURED)
    assert n >= 40_000
    for k, name in enumerate(E.MEASURED):
        want = noise.get(name, 0.0)
        if want == 0.0:
            assert np.all(s[:, k] == 0.0)
        else:                     # 40 000 samples: the sample std within 2 % (about 6 sigma)
            assert abs(np.std(s[:, k]) / want - 1) < 0.02
            assert abs(np.corrcoef(s[:-1, k], s[1:, k])[0, 1]) < 0.03    # white
    sc = load_scenario("speed-step")
    a = simulate(None, "paper-l1", sc, t_final=20.0, sensor_noise=noise, noise_seed=7)
    b = simulate(None, "paper-l1", sc, t_final=20.0, sensor_noise=noise, noise_seed=7)
    c = simulate(None, "paper-l1", sc, t_final=20.0, sensor_noise=noise, noise_seed=8)
    clean = simulate(None, "paper-l1", sc, t_final=20.0)
    de = {k: r.dataset["delta_e_cmd"].values for k, r in zip("abc", (a, b, c), strict=True)}
    np.testing.assert_array_equal(de["a"], de["b"])
    assert np.max(np.abs(de["a"] - de["c"])) > 0
    assert np.max(np.abs(de["a"] - clean.dataset["delta_e_cmd"].values)) > 1e-6
    assert a.dataset.attrs["sensor_noise_json"] and a.ok


def _textbook_passes(k, dt=5e-3, t_final=40.0):
    """x' = -k x(t - tau), x = 1 before 0, by RK4 with the engine's delay line (linear between
    the steps' samples): passes when the oscillation decays."""
    def run(tau):
        n = int(t_final / dt)
        hist = np.ones(n + 1)

        def delayed(t):
            tq = t - tau
            if tq <= 0:
                return 1.0
            j = math.floor(tq / dt)
            f = tq / dt - j
            return hist[j] + f * (hist[j + 1] - hist[j]) if f > 0 else hist[j]

        x = 1.0
        xs = np.empty(n)
        for i in range(n):
            t0 = i * dt
            hist[i] = x
            if tau == 0:                         # no delay: the plain ODE, x(t) = exp(-k t)
                x *= 1 - k * dt + (k * dt) ** 2 / 2 - (k * dt) ** 3 / 6 + (k * dt) ** 4 / 24
            else:                                # the two middle stages read the same input
                k1 = -k * delayed(t0)
                k2 = -k * delayed(t0 + dt / 2)
                k4 = -k * delayed(t0 + dt)
                x += dt / 6 * (k1 + 4 * k2 + k4)
            xs[i] = x
        q = n // 4
        return np.max(np.abs(xs[3 * q:])) < np.max(np.abs(xs[q:2 * q]))

    return run


def test_the_search_finds_the_textbook_delay_margin():
    """x' = -k x(t - tau): stable for tau < pi / (2 k), the loop k/s's phase margin (90 deg)
    over its crossover (k), which :func:`delay_margin_tf` gives too."""
    k = 2.0
    exact = math.pi / (2 * k)
    assert delay_margin_tf([k], [1.0, 0.0]).time_delay_margin_s == pytest.approx(exact, rel=1e-9)
    b = bisect_delay(_textbook_passes(k), max_delay_s=2.0, resolution_s=1e-3, min_delay_s=5e-3)
    assert b.bracket_s[1] - b.bracket_s[0] <= 1e-3
    assert b.bracket_s[0] <= exact + 2e-3 and exact - 2e-3 <= b.bracket_s[1]
    assert b.evaluations[0] == (0.0, True) and not b.fails_undelayed


def test_the_search_reports_its_ends():
    b = bisect_delay(lambda tau: tau < 0.3, max_delay_s=0.2, resolution_s=1e-3)
    assert b.margin_s == 0.2 and math.isinf(b.bracket_s[1])
    b = bisect_delay(lambda tau: False, max_delay_s=0.2, resolution_s=1e-3)
    assert b.fails_undelayed and b.margin_s == 0.0
    b = bisect_delay(lambda tau: tau < 1e-3, max_delay_s=0.2, resolution_s=1e-4, min_delay_s=2e-3)
    assert b.bracket_s == (0.0, 2e-3)
    with pytest.raises(ParameterError, match="resolution_s"):
        bisect_delay(lambda tau: True, max_delay_s=0.2, resolution_s=0.5)


def test_the_adaptation_gain_scales_every_loop_alike():
    from l1hsv.autopilot.config import load_autopilot

    ap = load_autopilot("paper-corrected")
    hi = with_adaptation_gain(ap, 3e5)                  # ten times the pitch loop's 3e4
    for loop, d in ap.designs.items():
        h = hi.designs[loop]
        for g in ("gamma_theta", "gamma_sigma", "gamma_omega"):
            assert getattr(h, g) == pytest.approx(10 * getattr(d, g), rel=1e-12)
        # the corrected rule K_sp = sqrt(Gamma_sigma b^T P b) still holds
        assert h.predictor_gain == pytest.approx(math.sqrt(10) * d.predictor_gain, rel=1e-12)
    with pytest.raises(ParameterError, match="gamma"):
        with_adaptation_gain(ap, 0.0)


def test_tracks_fails_a_limit_cycle():
    import xarray as xr

    t = np.linspace(0, 100, 1001)
    r = np.where(t > 10, 1.0, 0.0)
    sc = load_scenario("speed-step")
    for y, want in ((r.copy(), True), (r + 0.5 * np.sin(3 * t) * (t > 10), False),
                    (0.7 * r, False)):
        ds = xr.Dataset({"V": ("time", y), "V_cmd": ("time", r)}, coords={"time": t})
        assert tracks(ds, sc, 10.0) is want
    # a loop that misses by 30 % undelayed is measured against that
    ds = xr.Dataset({"V": ("time", 0.65 * r), "V_cmd": ("time", r)}, coords={"time": t})
    assert tracks(ds, sc, 10.0, undelayed_error=-0.3)
    assert not tracks(ds, sc, 2.0, undelayed_error=-0.3)


_TINY_STEP = """
name = "tiny-gamma-step"
t_final_s = 70
outer = "gamma"
primary = "gamma"
[start]
speed_m_s = 2380
altitude_ft = 85000
gamma_deg = 0
[commands.gamma]
type = "step"
t_s = 10
to_deg = 0.01
[commands.speed]
type = "hold"
"""


def test_the_vehicle_s_margin_is_the_linear_loop_s_and_a_hand_bisection_s(tmp_path):
    """The non-adaptive baseline is a linear controller (its estimates fixed at theta = sigma =
    0, omega = 1): with the elevator command delayed and a command step small enough for the
    loop to stay at its trim point (0.01 deg), the margin found by simulation is the
    loop-at-a-time delay margin of the linearised closed loop at the elevator command
    (``l1hsv analyze``: phase margin over crossover, exact for a linear loop). Measured:
    bracket [17.640, 17.652] ms at dt 1 ms ([17.636, 17.649] at 0.5 ms), against 17.624 ms; the
    tolerance, 0.3 %, covers the linearisation's central differences and the search's
    resolution (0.02 ms).
    The bracket's ends, flown again by hand, pass and fail."""
    from l1hsv.scenarios import load_scenario
    from l1hsv.sim.analysis import analyze
    from l1hsv.studies.delay_margin import DelayMarginSpec, passes_at, search_point

    f = tmp_path / "tiny.toml"
    f.write_text(_TINY_STEP)
    spec = DelayMarginSpec(("baseline",), str(f), (3e4,), channels=("elevator",),
                           max_delay_s=0.05, resolution_s=2e-5, dt_s=1e-3, atmosphere="frozen")
    r = search_point(spec, "baseline", None)
    exact = analyze(autopilot="baseline", outer="gamma", atmosphere="frozen").loops[
        "pitch"].delay_margin_s
    assert exact == pytest.approx(0.017624, rel=1e-3)
    lo, hi = r["bracket_lo_s"], r["bracket_hi_s"]
    assert hi - lo <= 2e-5 and not r["fails_undelayed"]
    assert lo <= exact * 1.003 and hi >= exact * 0.997
    sc = load_scenario(f)
    base = simulate(None, "baseline", sc, dt=1e-3, atmosphere="frozen")
    for tau, want in ((lo, True), (hi, False)):
        run = simulate(None, "baseline", sc, dt=1e-3, atmosphere="frozen",
                       input_delay_s={"elevator": tau})
        from l1hsv.studies.delay_margin import settled_error

        err0 = settled_error(base.dataset, sc)[1]
        assert passes_at(run.dataset, sc, 10.0, 0.1, err0) is want, tau


def test_a_delay_margin_campaign_runs_from_its_file(tmp_path, capsys):
    """[delay_margin] alone: `l1hsv campaign --json` gives the points, the report its table
    and figure; --resume finds nothing left to do; bad keys are named."""
    import json

    from l1hsv.cli import main
    from l1hsv.studies import campaign_from_dict

    (tmp_path / "tiny.toml").write_text(_TINY_STEP)
    f = tmp_path / "dm.toml"
    f.write_text('[campaign]\nname = "dm"\n\n[delay_margin]\ncontrollers = ["baseline"]\n'
                 'scenario = "tiny.toml"\natmosphere = "frozen"\ngammas = [1e3, 1e4]\n'
                 'channels = ["elevator"]\nresolution_s = 1e-3\ndt_s = 1e-3\n')
    out = tmp_path / "out"
    assert main(["campaign", str(f), "--out", str(out), "--workers", "1", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["runs"] == 0 and res["delay_margin"]["points"] == 1      # no adaptation: once
    assert res["table"] is None and not (out / "runs").exists()   # had named a folder not made
    m = res["delay_margin"]["margins_s"][0]
    assert m["controller"] == "baseline" and m["gamma"] is None
    assert 0.0165 < m["margin_s"] < 0.0177                     # 17.62 ms to 1 ms, from below
    assert m["message"] == ""
    text = (out / "report.md").read_text()
    assert "Time-delay margin by simulation" in text and (out / "delay_margin.png").exists()
    assert main(["campaign", str(f), "--out", str(out), "--workers", "1", "--json",
                 "--resume"]) == 0
    assert json.loads(capsys.readouterr().out)["delay_margin"]["points"] == 1
    with pytest.raises(ParameterError) as exc:
        campaign_from_dict({"campaign": {"name": "x"}, "delay_margin": {
            "controllers": ["baseline"], "scenario": "gamma-step", "gammas": [1e3],
            "cadence": 3}})
    assert exc.value.field == "delay_margin.cadence"
    with pytest.raises(ParameterError, match="same autopilot") as exc:      # two names, one
        campaign_from_dict({"campaign": {"name": "x"}, "delay_margin": {
            "controllers": ["paper-l1", "paper-printed"], "scenario": "gamma-step",
            "gammas": [1e3]}})
    assert exc.value.field == "delay_margin.controllers"
    with pytest.raises(ParameterError, match="no Monte Carlo part") as exc:
        campaign_from_dict({"campaign": {"name": "x"}, "delay_margin": {
            "controllers": ["baseline"], "scenario": "gamma-step",
            "gammas": [1e3]}}).with_runs(5)
    assert exc.value.field == "runs"            # the keyword (the CLI names --runs)


def test_only_with_a_delay_margin_study_reports_it_not_yet_flown(tmp_path, capsys):
    """--only flies Monte Carlo draws alone; with a [delay_margin] table into a new folder the
    report sorted the study's empty table by its gamma column: KeyError, a traceback, and
    figures left without their report. Now the report says the study is not flown yet, and
    --json gives no points."""
    import json

    from l1hsv.cli import main

    (tmp_path / "tiny.toml").write_text(_TINY_STEP)
    f = tmp_path / "dm.toml"
    f.write_text('[campaign]\nname = "dm"\ncontrollers = ["baseline"]\nscenarios = '
                 '["tiny.toml"]\nruns = 2\nseed = 3\n[dispersions.EI]\ndistribution = '
                 '"normal"\nsigma = 0.05\n\n[delay_margin]\ncontrollers = ["baseline"]\n'
                 'scenario = "tiny.toml"\natmosphere = "frozen"\ngammas = [1e3]\n'
                 'channels = ["elevator"]\nresolution_s = 1e-3\ndt_s = 1e-3\n')
    out = tmp_path / "out"
    assert main(["campaign", str(f), "--out", str(out), "--workers", "1", "--json",
                 "--only", "1"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["runs"] == 1 and res["delay_margin"]["points"] == 0
    assert res["delay_margin"]["margins_s"] == []
    text = (out / "report.md").read_text()
    assert "No point of the study is in this folder yet" in text


def test_a_point_whose_runs_cannot_be_flown_says_why(tmp_path, capsys):
    """A step too long for the loop at one gain of the study (paper-l1's pitch loop at its
    own 3e4 at dt = 15 ms; at 1e3 it flies): every run of that point's search is refused
    before it starts; the point read margin 0, bracket [0, 0], with no word anywhere. The row,
    --json and the report now give the refusal. (A step no gain can fly is refused when the
    file is read.)"""
    import json

    from l1hsv.cli import main

    (tmp_path / "tiny.toml").write_text(_TINY_STEP)
    f = tmp_path / "dm.toml"
    f.write_text('[campaign]\nname = "dm"\n\n[delay_margin]\n'
                 'controllers = ["paper-l1"]\nscenario = "tiny.toml"\n'
                 'atmosphere = "frozen"\ngammas = [1e3, 3e4]\nchannels = ["elevator"]\n'
                 'resolution_s = 1e-2\nmax_delay_s = 0.06\ndt_s = 0.015\n')
    out = tmp_path / "out"
    assert main(["campaign", str(f), "--out", str(out), "--workers", "1", "--json",
                 "--no-figures"]) == 0
    got = {m["gamma"]: m for m in json.loads(capsys.readouterr().out)["delay_margin"][
        "margins_s"]}
    m = got[3e4]
    assert m["margin_s"] == 0.0 and "could not be flown" in m["message"]
    assert "dt: 0.015 s is too long" in m["message"]
    assert "could not be flown" not in got[1e3]["message"]
    text = (out / "report.md").read_text()
    assert "Runs that could not be flown" in text and "dt: 0.015 s is too long" in text


def test_a_delay_margin_step_no_run_can_fly_is_refused_at_load():
    from l1hsv.studies import campaign_from_dict

    with pytest.raises(ParameterError, match="no run of 'paper-corrected'") as exc:
        campaign_from_dict({"campaign": {"name": "x"}, "delay_margin": {
            "controllers": ["paper-corrected"], "scenario": "gamma-step", "gammas": [1e3],
            "dt_s": 0.02}})                  # had been flown to margins of 0 s, bracket [0, 0]
    assert exc.value.field == "delay_margin.dt_s"
    with pytest.raises(ParameterError, match="twice") as exc:
        campaign_from_dict({"campaign": {"name": "x"}, "delay_margin": {
            "controllers": ["baseline"], "scenario": "gamma-step", "gammas": [1e3],
            "channels": ["thrust", "thrust"]}})
    assert exc.value.field == "delay_margin.channels"



def test_a_delay_margin_study_is_checked_at_the_gains_it_flies():
    """At dt 0.015 s the pitch loop's own gain (3e4) is too fast for the step, its gains 1e2
    and 1e3 are not: the study flies those, and had been refused at the default gain."""
    from l1hsv.studies import campaign_from_dict

    spec = {"controllers": ["paper-l1"], "scenario": "altitude-step", "dt_s": 0.015,
            "max_delay_s": 0.1, "resolution_s": 0.01}
    c = campaign_from_dict({"campaign": {"name": "x"},
                            "delay_margin": spec | {"gammas": [1e2, 1e3]}})
    assert c.delay_margin.gammas == (1e2, 1e3)
    with pytest.raises(ParameterError, match="no run of 'paper-l1'") as exc:
        campaign_from_dict({"campaign": {"name": "x"}, "delay_margin": spec | {"gammas": [3e4]}})
    assert exc.value.field == "delay_margin.dt_s"
