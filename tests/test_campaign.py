"""Monte Carlo campaigns (``l1hsv campaign``, :mod:`l1hsv.studies`): the file checked key by
key, draws that depend on the run's index alone, failures as rows, the same table on any number
of workers, and a resume after SIGKILL that loses and repeats nothing."""

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from l1hsv.cli import main
from l1hsv.errors import ParameterError
from l1hsv.studies import RunTable, campaign_from_dict, run_campaign, wilson_interval
from l1hsv.studies.campaign import HF_METRIC, METRICS, STIFF_RETRIES, run_many

BASE = {"campaign": {"name": "t", "controllers": ["paper-printed", "mrac"],
                     "scenarios": ["speed-step"], "runs": 3, "seed": 11, "t_final_s": 60.0},
        "dispersions": {"EI": {"distribution": "normal", "sigma": 0.1, "truncate": [0.7, 1.3]},
                        "servo_omega_rad_s": {"distribution": "uniform", "low": 0.9,
                                              "high": 1.1}}}


def _with(**changes):
    import copy

    d = copy.deepcopy(BASE)
    for path, v in changes.items():
        table, key = path.split("__")
        d[table][key] = v
    return d


@pytest.mark.parametrize("data, field", [
    (_with(campaign__runs=0), "campaign.runs"),
    (_with(campaign__seed=-1), "campaign.seed"),
    (_with(campaign__name="../../elsewhere"), "campaign.name"),   # names the folder
    (_with(campaign__name="a/b"), "campaign.name"),
    (_with(campaign__name=""), "campaign.name"),
    (_with(campaign__controllers=[]), "campaign.controllers"),
    (_with(campaign__controllers=["paper-printed", "nope"]), "campaign.controllers"),
    (_with(campaign__scenarios=["no-such-file.toml"]), "campaign.scenarios"),
    (_with(campaign__modes=9), "campaign.modes"),
    (_with(campaign__speed=1), "campaign.speed"),
    (_with(campaign__atmosphere="mars"), "campaign.atmosphere"),
    (_with(campaign__atmosphere={"gamma-step": "frozen"}), "campaign.atmosphere.gamma-step"),
    (_with(campaign__atmosphere={"speed-step": "thin"}), "campaign.atmosphere.speed-step"),
    (_with(dispersions__wing={"distribution": "normal", "sigma": 0.1}), "dispersions.wing"),
    (_with(dispersions__EI={"distribution": "normal", "sigma": -0.1}), "dispersions.EI.sigma"),
    (_with(dispersions__EI={"distribution": "normal", "sd": 0.1}), "dispersions.EI.sd"),
    (_with(dispersions__EI={"distribution": "cauchy"}), "dispersions.EI.distribution"),
    (_with(dispersions__EI={"distribution": "uniform", "low": 1.2, "high": 0.8}),
     "dispersions.EI.low"),
    (_with(dispersions__EI={"distribution": "normal", "sigma": 0.1, "truncate": [1.1, 1.3]}),
     "dispersions.EI.truncate"),
    (_with(dispersions__n_modes={"distribution": "normal", "sigma": 1.0}),
     "dispersions.n_modes.distribution"),
    (_with(dispersions__n_modes={"distribution": "choice", "values": [1, 16]}),
     "dispersions.n_modes.values"),
    (_with(dispersions__n_modes={"distribution": "choice", "values": [1, 9]}),
     "dispersions.n_modes.values"),
    (_with(dispersions__n_modes={"distribution": "choice", "values": [1, 2],
                                 "weights": [1.0]}), "dispersions.n_modes.weights"),
    (_with(dispersions__delay_elevator_s={"distribution": "uniform", "low": 1e-4,
                                          "high": 0.01}), "dispersions.delay_elevator_s.low"),
    (_with(dispersions__delay_thrust_s={"distribution": "fixed", "value": 1e-3}),
     "dispersions.delay_thrust_s.value"),
    (_with(dispersions__noise_q_rad_s={"distribution": "normal", "sigma": 1e-4}),
     "dispersions.noise_q_rad_s.mean"),
    (_with(dispersions__noise_q_rad_s={"distribution": "uniform", "low": -1e-4, "high": 1e-4}),
     "dispersions.noise_q_rad_s.low"),
    (_with(dispersions__EI={"distribution": "normal", "sigma": 0.1, "mean": 1.1}),
     "dispersions.EI.mean"),
    (BASE | {"delay_margin": {"scenario": "speed-step", "gammas": [1e3]}},
     "delay_margin.controllers"),
    (BASE | {"delay_margin": {"controllers": ["mrac"], "scenario": "speed-step",
                              "gammas": [-1.0]}}, "delay_margin.gammas"),
    (BASE | {"delay_margin": {"controllers": ["nope"], "scenario": "speed-step",
                              "gammas": [1e3]}}, "delay_margin.controllers"),
    (BASE | {"delay_margin": {"controllers": ["mrac"], "scenario": "no-such.toml",
                              "gammas": [1e3]}}, "delay_margin.scenario"),
    (BASE | {"delay_margin": {"controllers": ["mrac"], "scenario": "speed-step",
                              "gammas": [1e3], "modes": 9}}, "delay_margin.modes"),
    (BASE | {"delay_margin": {"controllers": ["mrac"], "scenario": "speed-step",
                              "gammas": [1e3], "dt_s": 1e-3, "max_delay_s": 1e-4}},
     "delay_margin.max_delay_s"),
    # a distribution of the wrong type, delays longer than the loop keeps, a piecewise law the
    # step does not divide, runs that end before the command changes: each refused at load
    (_with(dispersions__EI={"distribution": ["normal"], "sigma": 0.1}),
     "dispersions.EI.distribution"),
    (_with(dispersions__delay_thrust_s={"distribution": "fixed", "value": 25.0}),
     "dispersions.delay_thrust_s.value"),
    (_with(dispersions__delay_elevator_s={"distribution": "uniform", "low": 0.01,
                                          "high": 10.0}), "dispersions.delay_elevator_s.high"),
    (_with(dispersions__delay_elevator_s={"distribution": "normal", "mean": 0.01,
                                          "sigma": 0.001, "truncate": [0.005, 2.0]}),
     "dispersions.delay_elevator_s.truncate"),
    (_with(campaign__controllers=["paper-l1-piecewise"], campaign__dt_s=1.5e-3),
     "campaign.dt_s"),
    (_with(campaign__t_final_s=10.0), "campaign.t_final_s"),
    # a step no run can fly (too long at the start; more steps than a run may take): every run
    # had been an error row, and the campaign a success
    (_with(campaign__dt_s=0.02), "campaign.dt_s"),
    (_with(campaign__dt_s=4e-3, dispersions__noise_q_rad_s={"distribution": "fixed",
                                                            "value": 1e-4}), "campaign.dt_s"),
    (_with(campaign__dt_s=1e-9), "campaign.dt_s"),
    (_with(campaign__t_final_s=1e5), "campaign.t_final_s"),     # a log of 2.6 GiB per run
    # one autopilot or scenario under two names, a gain twice, a truncated uniform
    (_with(campaign__controllers=["paper-l1", "paper-printed"]), "campaign.controllers"),
    (_with(campaign__scenarios=["speed-step", str(Path(__file__).parents[1] / "examples"
                                                  / "scenarios" / "speed-step.toml")]),
     "campaign.scenarios"),
    (BASE | {"delay_margin": {"controllers": ["mrac"], "scenario": "speed-step",
                              "gammas": [1e3, 1e3]}}, "delay_margin.gammas"),
    (_with(dispersions__EI={"distribution": "uniform", "low": 0.9, "high": 1.1,
                            "truncate": [0.95, 1.05]}), "dispersions.EI.truncate"),
    (BASE | {"delay_margin": {"controllers": ["mrac"], "scenario": "speed-step",
                              "gammas": [1e3], "t_final_s": 30.0}}, "delay_margin.t_final_s"),
    (BASE | {"delay_margin": {"controllers": ["mrac"], "scenario": "speed-step",
                              "gammas": [1e3], "t_final_s": 60.0}}, "delay_margin.t_final_s"),
    # a density scale the atmosphere does not take ([0.2, 5]): every run would be an error
    (_with(dispersions__density_scale={"distribution": "uniform", "low": 0.05, "high": 0.15}),
     "dispersions.density_scale.low"),
    (_with(dispersions__density_scale={"distribution": "uniform", "low": 0.5, "high": 6.0}),
     "dispersions.density_scale.high"),
    (_with(dispersions__density_scale={"distribution": "normal", "sigma": 0.03,
                                       "truncate": [0.1, 1.5]}),
     "dispersions.density_scale.truncate"),
    (_with(dispersions__density_scale={"distribution": "choice", "values": [0.9, 0.1]}),
     "dispersions.density_scale.values"),
])
def test_a_bad_campaign_is_refused_with_the_key_named(data, field):
    with pytest.raises(ParameterError) as exc:
        campaign_from_dict(data)
    assert exc.value.field == field


def test_a_step_too_long_for_one_controller_names_it_and_the_step_to_take():
    """paper-corrected's fastest loop at the start needs dt <= 3.42 ms; paper-printed's 11.5 ms:
    5 ms is refused for the one, named, and taken for the other."""
    with pytest.raises(ParameterError, match=r"'paper-corrected' on 'speed-step'.*nominal "
                                             r"vehicle.*use dt <= 0\.00342 s") as exc:
        campaign_from_dict(_with(campaign__controllers=["paper-printed", "paper-corrected"],
                                 campaign__dt_s=5e-3))
    assert exc.value.field == "campaign.dt_s"
    assert campaign_from_dict(_with(campaign__dt_s=5e-3)).dt_s == 5e-3
    # noise that cannot be drawn non-zero needs no step dividing its period
    zero = {"distribution": "fixed", "value": 0.0}
    assert campaign_from_dict(_with(campaign__dt_s=4e-3, dispersions__noise_q_rad_s=zero))


def test_an_untruncated_normal_density_scale_is_cut_at_the_atmospheres_range():
    c = campaign_from_dict(_with(dispersions__density_scale={"distribution": "normal",
                                                             "sigma": 2.0}))
    d = next(x for x in c.dispersions if x.quantity == "density_scale")
    assert d.bounds == (0.2, 5.0)
    v = [d.sample(np.random.default_rng(i)) for i in range(400)]
    assert 0.2 < min(v) and max(v) < 5.0 and min(v) < 0.5 and max(v) > 3.0


def test_a_refused_delay_names_the_value_that_is_too_short():
    """A truncated normal whose lower bound is below the step: the bound is the value quoted
    (the mean was, 0.004 s, which is allowed)."""
    d = _with(dispersions__delay_elevator_s={"distribution": "normal", "mean": 0.004,
                                             "sigma": 0.001, "truncate": [0.001, 0.006]})
    with pytest.raises(ParameterError, match=r"can draw delays from 0\.001 to 0\.002 s") as exc:
        campaign_from_dict(d)
    assert exc.value.field == "dispersions.delay_elevator_s.truncate"
    # a range from 0 (allowed) to above dt: the short delays between are what is refused (it
    # had said "can draw 0 s"; and "-inf s" for an untruncated normal, which is cut at 0)
    for spec, key in (({"distribution": "uniform", "low": 0.0, "high": 0.006}, "low"),
                      ({"distribution": "normal", "mean": 0.004, "sigma": 0.001}, "truncate")):
        with pytest.raises(ParameterError, match=r"can draw delays from 0 to 0\.002 s") as exc:
            campaign_from_dict(_with(dispersions__delay_elevator_s=spec))
        assert exc.value.field == f"dispersions.delay_elevator_s.{key}"
    with pytest.raises(ParameterError, match=r"a number > 0 \(the standard deviation\)") as exc:
        campaign_from_dict(_with(dispersions__noise_q_rad_s={      # it said ">= 0", got 0
            "distribution": "normal", "mean": 1e-4, "sigma": 0.0}))
    assert exc.value.field == "dispersions.noise_q_rad_s.sigma"
    with pytest.raises(ParameterError, match="known: sigma, mean, truncate"):
        campaign_from_dict(_with(dispersions__EI={"distribution": "normal", "sigma": 0.1,
                                                 "spread": 2.0}))


def test_the_python_api_takes_numpy_numbers_and_refuses_bad_arguments(tmp_path):
    """numpy's integers and floats are numbers in a campaign's mapping; run_campaign names a
    bad worker count and an output path that is a file."""
    c = campaign_from_dict(_with(campaign__runs=np.int64(2), campaign__seed=np.int64(11),
                                 campaign__t_final_s=np.float64(60.0)))
    assert c.runs == 2 and c.seed == 11
    for bad in (0, -1, "2", 1.5, True):
        with pytest.raises(ParameterError) as e:
            run_campaign(c, tmp_path / "o", workers=bad)
        assert e.value.field == "workers"
    f = tmp_path / "a-file"
    f.write_text("x")
    with pytest.raises(ParameterError, match="is a file") as e:
        run_campaign(c, f, workers=1)
    assert e.value.field == "out_dir" and f.read_text() == "x"
    assert not (tmp_path / "o").exists()


def test_each_draw_depends_on_its_index_alone():
    c = campaign_from_dict(BASE)
    big = c.with_runs(1000)
    assert [c.draw(i) for i in range(3)] == [big.draw(i) for i in range(3)]
    # the i-th child of SeedSequence(seed).spawn, whatever the campaign's size
    rng = np.random.default_rng(np.random.SeedSequence(11).spawn(1000)[2])
    first = rng.normal(1.0, 0.1)
    while not 0.7 < first < 1.3:
        first = rng.normal(1.0, 0.1)
    assert c.draw(2)["EI"] == first
    draws = [big.draw(i) for i in range(1000)]
    ei = np.array([d["EI"] for d in draws])
    w = np.array([d["servo_omega_rad_s"] for d in draws])
    assert 0.7 < ei.min() and ei.max() < 1.3 and abs(ei.std() - 0.1) < 0.01
    assert 0.9 <= w.min() and w.max() <= 1.1
    with pytest.raises(ParameterError, match="only"):
        c.draw(3)


def test_wilson_interval():
    lo, hi = wilson_interval(8, 10)            # textbook: 0.490 to 0.943
    assert lo == pytest.approx(0.4902, abs=1e-3) and hi == pytest.approx(0.9433, abs=1e-3)
    assert wilson_interval(10, 10)[1] == pytest.approx(1.0, abs=1e-12)


def _rows(table):
    df = table.read().drop(columns=["wall_s", "loop_s"])
    return df


def test_failures_are_rows_and_workers_do_not_change_the_table(tmp_path):
    c = campaign_from_dict(BASE)
    full = run_campaign(c, tmp_path / "one", workers=1).read()
    # the loops' thread overlaps the metrics: the share of the rest had come out negative
    assert (full["wall_s"] >= full["loop_s"]).all() and (full["loop_s"] > 0).all()
    one = _rows(RunTable(tmp_path / "one" / "runs"))
    two = _rows(run_campaign(c, tmp_path / "two", workers=2))
    assert len(one) == 6 and one.equals(two)
    st = dict(zip(zip(one["run"], one["controller"], strict=True), one["status"], strict=True))
    assert all(st[(i, "paper-printed")] == "ok" for i in range(3))
    assert all(st[(i, "mrac")] == "diverged" for i in range(3))      # MRAC loses it by 3 s
    assert one[one["controller"] == "mrac"]["t_fail_s"].between(1.0, 5.0).all()
    # run 1 again alone: the same numbers
    again = _rows(run_campaign(c, tmp_path / "again", only=[1]))
    np.testing.assert_array_equal(
        again.select_dtypes("number").to_numpy(),
        one[one["run"] == 1].select_dtypes("number").reset_index(drop=True).to_numpy())
    with pytest.raises(ParameterError, match="--resume"):
        run_campaign(c, tmp_path / "one")


def test_the_cli_prints_one_json_object(tmp_path, capsys):
    import tomllib  # noqa: F401  (the file is TOML)

    f = tmp_path / "c.toml"
    f.write_text(_toml(BASE | {"campaign": BASE["campaign"] | {"controllers": ["baseline"]}}))
    assert main(["campaign", str(f), "--out", str(tmp_path / "o"), "--runs", "2",
                 "--workers", "1", "--json", "--no-figures"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["runs"] == 2 and d["ok"] == 2 and d["failed"] == 0
    assert Path(d["table"]).is_dir() and "Success rate" in Path(d["report"]).read_text()
    assert "2 of the campaign's 2 parameter draws (seed 11) in the table, 2 runs" in \
        Path(d["report"]).read_text()
    assert main(["campaign", str(f), "--out", str(tmp_path / "p"), "--only", "5"]) == 2
    assert "only" in capsys.readouterr().err
    # a draw the table holds: said, not silently skipped; elsewhere it flies again, the same
    assert main(["campaign", str(f), "--out", str(tmp_path / "o"), "--only", "1"]) == 2
    assert "--only: draw(s) 1 are in the table" in capsys.readouterr().err
    assert main(["campaign", str(f), "--out", str(tmp_path / "q"), "--only", "1", "--json",
                 "--no-figures"]) == 0
    again = json.loads(capsys.readouterr().out)
    a, b = RunTable(Path(d["table"])).read(), RunTable(Path(again["table"])).read()
    assert b["run"].tolist() == [1]
    # the row's metrics again, the same (NaN where the 60 s run's speed is still moving)
    cols = [*METRICS, HF_METRIC]
    row_a = a.loc[a["run"] == 1, cols].to_numpy(float)[0]
    row_b = b[cols].to_numpy(float)[0]
    assert np.array_equal(row_a, row_b, equal_nan=True) and np.isfinite(row_a).sum() >= 5
    assert main(["campaign", str(f), "--out", "", "--runs", "1"]) == 2
    assert "--out: must name a folder" in capsys.readouterr().err


def test_a_campaign_that_fails_before_a_row_is_on_disk_leaves_no_folder(tmp_path, monkeypatch):
    """E.g. a scheduler that cannot be reached; here the first task fails. A row that was
    done when the failure came is written (nothing lost), and its folder stays."""
    import l1hsv.studies.campaign as C

    c = campaign_from_dict(BASE | {"campaign": BASE["campaign"] | {"runs": 1,
                                                                   "controllers": ["baseline"]}})

    def fail(*args):
        raise RuntimeError("stop")

    with monkeypatch.context() as m:
        m.setattr(C, "_task", fail)
        with pytest.raises(RuntimeError):
            run_campaign(c, tmp_path / "new", workers=1)
        assert not (tmp_path / "new").exists()
        (tmp_path / "mine").mkdir()               # a folder that was there stays
        with pytest.raises(RuntimeError):
            run_campaign(c, tmp_path / "mine", workers=1)
        assert (tmp_path / "mine").is_dir()
    with pytest.raises(RuntimeError):             # fails after its one row is done
        run_campaign(c, tmp_path / "late", workers=1, progress=fail)
    assert RunTable(tmp_path / "late" / "runs").read()["run"].tolist() == [0]


def _toml(d):
    out = []
    for table, body in d.items():
        if table == "dispersions":
            for q, spec in body.items():
                out.append(f"[dispersions.{q}]")
                out += [f"{k} = {json.dumps(v)}" for k, v in spec.items()]
        else:
            out.append(f"[{table}]")
            out += [f"{k} = {json.dumps(v)}" for k, v in body.items()]
    return "\n".join(out) + "\n"


def test_resume_after_sigkill_loses_and_repeats_nothing(tmp_path):
    """A campaign killed with SIGKILL once part of its table is on disk, then resumed: every
    (run, controller, scenario) once, the resumed rows equal to an uninterrupted campaign's."""
    d = BASE | {"campaign": BASE["campaign"] | {"controllers": ["paper-printed"], "runs": 40}}
    f = tmp_path / "c.toml"
    f.write_text(_toml(d))
    out = tmp_path / "o"
    code = ("import sys; from l1hsv.studies import load_campaign, run_campaign; "
            "run_campaign(load_campaign(sys.argv[1]), sys.argv[2], workers=1, "
            "flush_every_s=0.0)")
    p = subprocess.Popen([sys.executable, "-c", code, str(f), str(out)])
    try:
        deadline = time.monotonic() + 120
        while not list((out / "runs").glob("part-*.parquet")):
            assert p.poll() is None and time.monotonic() < deadline, "no part written"
            time.sleep(0.05)
        time.sleep(0.3)
        os.kill(p.pid, signal.SIGKILL)
        p.wait()
    finally:
        if p.poll() is None:
            p.kill()
    partial = RunTable(out / "runs").read()
    assert 0 < len(partial) < 40, len(partial)
    c = campaign_from_dict(d)
    full = _rows(run_campaign(c, out, workers=1, resume=True))
    assert len(full) == 40 and not full.duplicated(["run", "controller", "scenario"]).any()
    assert sorted(full["run"]) == list(range(40))
    ref = _rows(run_campaign(c, tmp_path / "ref", workers=1))
    assert full.equals(ref)


def test_ctrl_c_stops_a_campaign_on_two_workers_and_a_resume_completes_it(tmp_path):
    """SIGINT to the process group (a terminal's Ctrl-C) of `l1hsv campaign --workers 2` while
    its first batches fly: a worker died of it, broke the pool, and the pool's shutdown waited
    forever on the other, blocked writing its result (3 of 3 tries hung). Now the workers
    leave the interrupt to the campaign, which cancels what is queued and exits with its one
    line; a resume flies the rest, none repeated."""
    # (a campaign as a probe wrote it: an autopilot file, two scenario files, each kind of
    # dispersion; smaller ones did not hang in pytest)
    shutil.copy(Path(__file__).parents[1] / "examples" / "autopilots" / "narrow_notch.toml",
                tmp_path / "ap.toml")
    (tmp_path / "s_speed.toml").write_text(
        'name = "speed-low"\nt_final_s = 80\nouter = "gamma"\n[start]\nspeed_m_s = 2300\n'
        'altitude_ft = 80000\n[commands.speed]\ntype = "step"\nt_s = 5\nto_m_s = 2350\n')
    (tmp_path / "s_ramp.toml").write_text(
        'name = "ramp-hi"\nt_final_s = 60\n[start]\nspeed_m_s = 2600\naltitude_ft = 90000\n'
        '[commands.gamma]\ntype = "ramp"\nt_start_s = 5\nt_end_s = 15\nto_deg = 2\n')
    d = {"campaign": {"name": "t", "controllers": ["paper-corrected", "baseline", "ap.toml"],
                      "scenarios": ["s_speed.toml", "s_ramp.toml"], "runs": 4, "seed": 7,
                      "t_final_s": 400.0},
         "dispersions": {"EI": {"distribution": "normal", "sigma": 0.1, "truncate": [0.7, 1.3]},
                         "CM_alpha": {"distribution": "uniform", "low": 0.9, "high": 1.1},
                         "density_scale": {"distribution": "normal", "sigma": 0.05},
                         "delay_elevator_s": {"distribution": "choice",
                                              "values": [0.0, 0.002, 0.004]},
                         "noise_q_rad_s": {"distribution": "normal", "mean": 0.0,
                                           "sigma": 1e-4, "truncate": [0.0, 3e-4]},
                         "n_modes": {"distribution": "choice", "values": [1, 2]},
                         "servo_zeta": {"distribution": "fixed", "value": 1.05}}}
    f = tmp_path / "c.toml"
    f.write_text(_toml(d))
    out = tmp_path / "o"
    c = campaign_from_dict(d, base_dir=tmp_path)
    # its structures compiled first: a compile is never interrupted midway, and on a cold cache
    # the interrupt below waited for one (2 modes in lanes) past the timeout, every time
    short = d | {"campaign": d["campaign"] | {"t_final_s": 6.0}}     # the same structures
    run_campaign(campaign_from_dict(short, base_dir=tmp_path), tmp_path / "warm", workers=1)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}
    p = subprocess.Popen([sys.executable, "-m", "l1hsv", "campaign", str(f), "--out", str(out),
                          "--workers", "2", "--json"], start_new_session=True, env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        time.sleep(4.0)                             # started, its first batches in flight
        assert p.poll() is None, "the campaign ended before the interrupt"
        os.killpg(p.pid, signal.SIGINT)
        _, err = p.communicate(timeout=60)          # it had hung here
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    assert p.returncode == 130 and "interrupted (SIGINT)" in err, (p.returncode, err)
    done = len(RunTable(out / "runs").read()) if (out / "runs").is_dir() else 0
    assert done < 24, done
    full = _rows(run_campaign(c, out, workers=2, resume=True))
    assert len(full) == 24 and not full.duplicated(["run", "controller", "scenario"]).any()


def test_resume_refuses_another_campaign_and_takes_more_runs(tmp_path):
    """--resume (and --only) into a folder refuses a campaign other than the one that made its
    table (its rows would be mixed: another seed, another dispersion, an edited autopilot
    file), naming what differs; more runs of the same campaign resume."""
    d = BASE | {"campaign": BASE["campaign"] | {"controllers": ["paper-printed"], "runs": 2,
                                                "t_final_s": 55.0}}
    out = tmp_path / "o"
    run_campaign(campaign_from_dict(d), out, workers=1)
    other = BASE | {"campaign": d["campaign"] | {"seed": 12}}
    with pytest.raises(ParameterError, match=r"differs in seed") as e:
        run_campaign(campaign_from_dict(other), out, workers=1, resume=True)
    assert e.value.field == "out_dir"          # run_campaign's keyword (the CLI: --out)
    wider = d | {"dispersions": d["dispersions"] | {"EI": {"distribution": "uniform",
                                                           "low": 0.5, "high": 1.5}}}
    with pytest.raises(ParameterError, match=r"differs in dispersions"):
        run_campaign(campaign_from_dict(wider), out, workers=1, only=[0])
    # an autopilot file edited between the runs is another campaign
    ap = tmp_path / "ap.toml"
    shipped = Path(__file__).parents[1] / "examples" / "autopilots"
    src = sorted(shipped.glob("*.toml"))[0]
    ap.write_text(src.read_text())
    mine = d | {"campaign": d["campaign"] | {"controllers": [str(ap)]}}
    run_campaign(campaign_from_dict(mine), tmp_path / "f", workers=1)
    ap.write_text(src.read_text() + "\n# a comment: the same autopilot\n")
    run_campaign(campaign_from_dict(mine), tmp_path / "f", workers=1, resume=True)
    assert "zeta = 0.7" in src.read_text()
    ap.write_text(src.read_text().replace("zeta = 0.7", "zeta = 0.6", 1))
    with pytest.raises(ParameterError, match=r"differs in controllers"):
        run_campaign(campaign_from_dict(mine), tmp_path / "f", workers=1, resume=True)
    assert len(RunTable(tmp_path / "f" / "runs").read()) == 2
    more = _rows(run_campaign(campaign_from_dict(d).with_runs(3), out, workers=1, resume=True))
    assert sorted(more["run"]) == [0, 1, 2]


def test_a_dask_cluster_gives_the_same_table(tmp_path):
    """--scheduler local: a distributed.LocalCluster of 2 processes, the same rows as 1 worker."""
    d = BASE | {"campaign": BASE["campaign"] | {"controllers": ["paper-printed"], "runs": 3}}
    c = campaign_from_dict(d)
    ref = _rows(run_campaign(c, tmp_path / "ref", workers=1))
    got = _rows(run_campaign(c, tmp_path / "dask", workers=2, scheduler="local"))
    assert got.equals(ref)
    with pytest.raises(ParameterError, match="--scheduler"):
        run_campaign(c, tmp_path / "bad", scheduler="nowhere")


def test_a_scheduler_without_distributed_names_the_extra(tmp_path, monkeypatch):
    """dask.distributed is the optional extra "cluster": without it, --scheduler says so."""
    monkeypatch.setitem(sys.modules, "distributed", None)     # import distributed -> ImportError
    c = campaign_from_dict(BASE | {"campaign": BASE["campaign"] | {"runs": 1}})
    with pytest.raises(ParameterError, match=r"--scheduler.*l1hsv\[cluster\]"):
        run_campaign(c, tmp_path / "none", scheduler="local")
    assert not (tmp_path / "none").exists()       # refused before anything is written


def test_a_robustness_run_is_designed_on_the_nominal_vehicle(tmp_path):
    """simulate(design_vehicle=...): the gains from the nominal vehicle, the flown one (here a
    heavier mid-fuselage) starting at its own trim; the same vehicle twice changes nothing; the
    file re-runs to the same arrays."""
    from l1hsv.scenarios import BUILTIN
    from l1hsv.sim.simulate import SimResult, simulate
    from l1hsv.vehicle.model import Vehicle
    from l1hsv.vehicle.params import paper_params
    from l1hsv.vehicle.trim import trim

    nominal = Vehicle.paper()
    p = paper_params(1)
    heavy = Vehicle(p.replace(m0=p.m0 * 1.05))
    sc = BUILTIN["speed-step"]
    a = simulate(nominal, "paper-printed", sc, t_final=60.0)
    b = simulate(nominal, "paper-printed", sc, t_final=60.0, design_vehicle=nominal)
    np.testing.assert_array_equal(a.dataset["V"].values, b.dataset["V"].values)
    r = simulate(heavy, "paper-printed", sc, t_final=60.0, design_vehicle=nominal)
    own = trim(heavy, speed_m_s=sc.start.speed_m_s, altitude_m=sc.start.altitude_m)
    assert r.dataset["theta"].values[0] == own.x[3] != a.dataset["theta"].values[0]
    np.testing.assert_array_equal(r.gains.loops["pitch"].k_x, a.gains.loops["pitch"].k_x)
    f = tmp_path / "r.nc"
    r.dataset.to_netcdf(f)
    again = SimResult.from_netcdf(f)
    np.testing.assert_array_equal(again.dataset["V"].values, r.dataset["V"].values)


def test_a_controller_wound_up_beyond_any_meaning_is_a_failure_flown_again():
    """A draw (2 modes, density, servo, elevator mass, a thrust delay) whose speed loop winds
    up against the thrust limit: at 2 ms its adaptation rate overflows (u_velocity 5.6e255, the
    speed 530 m/s off its command), at 1 ms it reaches 3.5e150 x dt; every state stays finite.
    Both were 'stiff' runs, counted successes, not flown again. Now they have diverged (cause
    controller-overflow), and the campaign flies the draw again at 0.5 ms, where it holds."""
    from l1hsv.sim.simulate import OVERFLOW_RATE_DT, Cause, Status, simulate
    from l1hsv.studies.campaign import _case

    c = campaign_from_dict({
        "campaign": {"name": "wound", "controllers": ["paper-corrected"],
                     "scenarios": ["altitude-step"], "runs": 4, "seed": 0, "modes": 2,
                     "t_final_s": 100.0},
        "dispersions": {
            "density_scale": {"distribution": "normal", "sigma": 0.05},
            "servo_omega_rad_s": {"distribution": "uniform", "low": 0.8, "high": 1.2},
            "mt": {"distribution": "choice", "values": [0.9, 1.0, 1.1]},
            "delay_thrust_s": {"distribution": "normal", "mean": 0.004, "sigma": 0.001,
                               "truncate": [0.002, 0.006]}}})
    case = _case(c, c.draw(2), 2, "paper-corrected", "altitude-step")
    for dt in (2e-3, 1e-3):
        r = simulate(case.vehicle, case.autopilot, case.scenario, dt=dt, **case.overrides)
        assert r.status is Status.DIVERGED and r.cause is Cause.CONTROLLER_OVERFLOW, r.message
        assert not r.max_rate_dt <= OVERFLOW_RATE_DT and np.isfinite(r.log["V"]).all()
        assert r.t_stiff_s < r.t_fail_s <= 100.0
    row = run_many(c, [(2, "paper-corrected", "altitude-step")])[0]
    assert row["status"] == "stiff" and row["dt_used_s"] == 5e-4, row["message"]


def test_a_run_in_other_air_than_its_design_re_runs_from_its_file(tmp_path):
    """Flown in 5 % thinner air, designed in the standard one: the file records both, and the
    run from it is the same, bit for bit (the design was re-created in the flown air before:
    1220 N apart in thrust, measured)."""
    from l1hsv.scenarios import BUILTIN
    from l1hsv.sim.simulate import SimResult, simulate
    from l1hsv.vehicle.atmosphere import Atmosphere
    from l1hsv.vehicle.model import Vehicle

    nominal = Vehicle.paper()
    flown = Vehicle(nominal.params.replace(EI=nominal.params.EI * 0.9),
                    Atmosphere("us76", density_scale=0.95))
    r = simulate(flown, "paper-printed", BUILTIN["speed-step"], t_final=80.0,
                 design_vehicle=nominal)
    f = tmp_path / "r.nc"
    r.to_netcdf(f)
    again = SimResult.from_netcdf(f)
    for name in r.log.variables:
        assert np.array_equal(r.log[name], again.log[name], equal_nan=True), name


def test_a_density_scale_disperses_the_air_the_vehicle_flies_in(tmp_path):
    """density_scale: the flown atmosphere's density times the factor at every altitude (the
    design keeps the standard one); the row records the factor."""
    from l1hsv.vehicle.atmosphere import US76, Atmosphere, air_data

    thin = Atmosphere("us76", density_scale=0.8)
    t0, t1 = US76().table(9.81, 6.371e6), thin.table(9.81, 6.371e6)
    n = int(t0[2])
    np.testing.assert_array_equal(t1[4:4 + n], 0.8 * t0[4:4 + n])
    np.testing.assert_array_equal(t1[4 + n:], t0[4 + n:])                 # speed of sound
    assert air_data(26000.0, 9.81, 6.371e6, t1).density_kg_m3 == pytest.approx(
        0.8 * air_data(26000.0, 9.81, 6.371e6, t0).density_kg_m3, rel=1e-12)
    with pytest.raises(ParameterError, match="density_scale"):
        Atmosphere("us76", density_scale=0.0)
    for lo, hi in ((0.98, 0.99), (0.8, 0.9)):
        d = {"campaign": BASE["campaign"] | {"controllers": ["paper-printed"], "runs": 2},
             "dispersions": {"density_scale": {"distribution": "uniform", "low": lo,
                                               "high": hi}}}
        df = run_campaign(campaign_from_dict(d), tmp_path / f"o{lo}", workers=1).read()
        assert (df["factor_density_scale"].between(lo, hi)).all()
        if lo > 0.95:     # measured: 1-2 % thinner air flies at the campaign's step
            assert (df["status"] == "ok").all() and (df["dt_used_s"] == 2e-3).all()
        else:             # 10-20 %, the loops holding the standard atmosphere's trim: the
            # speed loop's adaptation outruns 2 ms (diverged there; flown again at 1, 0.5 ms)
            assert (df["status"] != "ok").all() and (df["dt_used_s"] < 2e-3).all(), df
            assert (df["dt_used_s"] >= 2e-3 / 2**STIFF_RETRIES).all()     # the step flown


def test_delays_noise_and_modes_are_drawn_as_values(tmp_path):
    """The quantities whose nominal is zero are values (columns value_<q>); the flown vehicle
    takes the drawn number of modes, the design keeps campaign.modes; each draw's noise has its
    own seed; the draws of the other quantities do not move when these are added. (The
    baseline: its pitch loop's delay margin, 17.6 ms, is far beyond the drawn 4-8 ms.)"""
    extra = {"delay_elevator_s": {"distribution": "uniform", "low": 0.004, "high": 0.008},
             "noise_q_rad_s": {"distribution": "fixed", "value": 1e-4},
             "n_modes": {"distribution": "choice", "values": [1, 2]}}
    d = {"campaign": BASE["campaign"] | {"controllers": ["baseline"], "runs": 4,
                                          "t_final_s": 60.0},
         "dispersions": BASE["dispersions"] | extra}
    c = campaign_from_dict(d)
    plain = campaign_from_dict(BASE | {"campaign": d["campaign"]})
    for i in range(4):
        got = c.draw(i)
        assert {k: got[k] for k in plain.draw(i)} == plain.draw(i)
        assert 0.004 <= got["delay_elevator_s"] <= 0.008 and got["n_modes"] in (1.0, 2.0)
    assert len({c.noise_seed(i) for i in range(4)}) == 4
    df = run_campaign(c, tmp_path / "o", workers=1).read()
    assert (df["status"] == "ok").all(), df["message"].tolist()
    for q in extra:
        assert f"value_{q}" in df and f"factor_{q}" not in df
    assert set(df["value_n_modes"]) == {1.0, 2.0}       # seed 11: both counts drawn
    assert df["delta_e_cmd_hf_rms_rad"].notna().all()
    # the same draw flown alone with simulate(): the row is that run
    from l1hsv.scenarios import BUILTIN
    from l1hsv.sim.simulate import simulate
    from l1hsv.vehicle.model import Vehicle
    from l1hsv.vehicle.params import paper_params

    r0 = df.iloc[0]
    got = c.draw(0)
    p = paper_params(int(got["n_modes"]))
    ap = __import__("l1hsv.autopilot.config", fromlist=["x"]).load_autopilot("baseline")
    r = simulate(Vehicle(p.replace(EI=p.EI * got["EI"])),
                 ap.replace(servo_omega_rad_s=ap.servo_omega_rad_s * got["servo_omega_rad_s"]),
                 BUILTIN["speed-step"], t_final=60.0, design_vehicle=Vehicle.paper(1),
                 input_delay_s={"elevator": got["delay_elevator_s"]},
                 sensor_noise={"q": 1e-4}, noise_seed=c.noise_seed(0))
    assert r.dataset.attrs["n_modes"] == int(got["n_modes"])
    assert r0["trajectory"][-1] == pytest.approx(float(r.dataset["V"].values[-1]), abs=1e-9)


def test_each_scenario_may_fly_in_its_own_atmosphere(tmp_path):
    """atmosphere = {default = "us76", <scenario> = "frozen"}: paper-corrected's flight-path
    step in the frozen atmosphere (as the paper's Fig. 2 needs), the speed step in us76."""
    d = {"campaign": BASE["campaign"] | {
        "controllers": ["paper-corrected"], "scenarios": ["gamma-step", "speed-step"], "runs": 1,
        "t_final_s": 120.0, "atmosphere": {"default": "us76", "gamma-step": "frozen"}}}
    c = campaign_from_dict(d)
    assert c.atmosphere_of("gamma-step") == "frozen" and c.atmosphere_of("speed-step") == "us76"
    df = run_campaign(c, tmp_path / "o", workers=1).read()
    g = df[df["scenario"] == "gamma-step"].iloc[0]
    assert g["status"] == "ok"
    # frozen: the climb does not thin the air, the flight path reaches its 3 deg command
    assert abs(g["trajectory"][-1] - g["command"][-1]) < 0.05 * 0.0524


def test_a_batch_of_mixed_structures_gives_the_rows_of_single_runs(monkeypatch):
    """One task's batch (run_many) mixing two controllers and 1 or 2 flown modes gives, key by
    key, the rows the keys give alone; a draw that cannot be built, and a run whose result
    cannot be made, are "error" rows with their message, and the other rows do not move."""
    from l1hsv.errors import DesignError
    from l1hsv.sim import ensemble
    from l1hsv.studies import campaign as cm

    d = {"campaign": BASE["campaign"] | {"controllers": ["baseline", "mrac"], "runs": 3,
                                          "seed": 3, "t_final_s": 52.0},   # past the step
         "dispersions": BASE["dispersions"]
         | {"n_modes": {"distribution": "choice", "values": [1, 2]}}}
    c = campaign_from_dict(d)
    keys = c.keys()
    assert {c.draw(i)["n_modes"] for i in range(3)} == {1.0, 2.0}
    skip = ("wall_s", "loop_s")

    def plain(v):       # NaN-aware comparison: NaN as None
        if isinstance(v, list):
            return [plain(x) for x in v]
        return None if isinstance(v, float) and np.isnan(v) else v

    def strip(row):
        return {k: plain(v) for k, v in row.items() if k not in skip}

    alone = [strip(cm.run_one(c, *k)) for k in keys]
    assert [strip(r) for r in cm.run_many(c, keys)] == alone
    real_case, real_finish = cm._case, ensemble.finish

    def bad_case(campaign, drawn, i, controller, scenario):
        if (i, controller) == (1, "baseline"):
            raise ParameterError("EI", "drawn out of range")
        return real_case(campaign, drawn, i, controller, scenario)

    def bad_finish(prep, raw, wall):
        if prep.autopilot.controller == "mrac" and prep.vehicle.n_modes == 2:
            raise DesignError("reference", "no reference response")
        return real_finish(prep, raw, wall)

    monkeypatch.setattr(cm, "_case", bad_case)
    monkeypatch.setattr(ensemble, "finish", bad_finish)
    rows = [strip(r) for r in cm.run_many(c, keys)]
    for k, row, want in zip(keys, rows, alone, strict=True):
        if k[:2] == (1, "baseline"):
            assert row["status"] == "error" and "drawn out of range" in row["message"]
        elif k[1] == "mrac" and c.draw(k[0])["n_modes"] == 2:
            assert row["status"] == "error" and "no reference response" in row["message"]
        else:
            assert row == want


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="prctl(PR_SET_PDEATHSIG)")
def test_a_campaign_killed_leaves_no_worker_behind(tmp_path):
    """SIGKILL of a campaign with two worker processes: the workers die with it (they would
    otherwise wait for work forever)."""
    d = BASE | {"campaign": BASE["campaign"] | {"controllers": ["paper-printed"], "runs": 40}}
    f = tmp_path / "c.toml"
    f.write_text(_toml(d))
    code = ("import sys; from l1hsv.studies import load_campaign, run_campaign; "
            "run_campaign(load_campaign(sys.argv[1]), sys.argv[2], workers=2)")
    p = subprocess.Popen([sys.executable, "-c", code, str(f), str(tmp_path / "o")])
    workers: list[int] = []

    def children():
        out = []
        for stat in Path("/proc").glob("[0-9]*/stat"):
            try:
                fields = stat.read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == p.pid:
                out.append(int(stat.parent.name))
        return out

    try:
        deadline = time.monotonic() + 120
        while len(children()) < 2:
            assert p.poll() is None and time.monotonic() < deadline, "no workers started"
            time.sleep(0.05)
        workers = children()
        time.sleep(0.5)
        os.kill(p.pid, signal.SIGKILL)
        p.wait()
        deadline = time.monotonic() + 20
        while any(Path(f"/proc/{w}").exists() and "Z" not in _state(w) for w in workers):
            assert time.monotonic() < deadline, f"workers {workers} outlived their campaign"
            time.sleep(0.05)
    finally:
        if p.poll() is None:
            p.kill()
        for w in workers:                       # none left behind by a failure either
            try:
                os.kill(w, signal.SIGKILL)
            except OSError:
                pass


def _state(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return "Z"


def test_the_report_says_how_much_of_a_normal_its_truncation_cuts():
    """A factor's normal is cut at 0 and a value's at 0 even without a truncate: the report
    says so, with the share of the normal removed (Phi(-1) = 15.87 % for sigma = 1; half of a
    value's normal of mean 0)."""
    from l1hsv.studies.campaign import Dispersion
    from l1hsv.studies.report import _cut

    assert _cut(Dispersion("EI", "normal", (("sigma", 1.0),))) == \
        ", truncated to > 0: the cut removes 15.9 % of the normal"
    assert _cut(Dispersion("EI", "normal", (("sigma", 0.1),))) == ", truncated to > 0"
    assert _cut(Dispersion("noise_q_rad_s", "normal", (("mean", 0.0), ("sigma", 1e-4)))) == \
        ", truncated to >= 0: the cut removes 50 % of the normal"
    assert _cut(Dispersion("EI", "uniform", (("low", 0.9), ("high", 1.1)))) == ""


@pytest.mark.parametrize("text", ["1,,2", "1,2,", "", "a", "1.5"])
def test_only_refuses_a_list_with_a_typo(text):
    from l1hsv.cli.campaign import _only

    with pytest.raises(ParameterError) as e:
        _only(text)
    assert e.value.field == "--only"


def test_a_report_without_figures_leaves_none_of_an_earlier_ones(tmp_path, capsys):
    """The report's figures are drawn and shown; resumed with --no-figures, the report shows
    none and none of the earlier ones is left beside it (they were, stale)."""
    d = BASE | {"campaign": BASE["campaign"] | {"controllers": ["baseline"],
                                                "scenarios": ["gamma-step"], "runs": 2,
                                                "t_final_s": 100.0}}
    f = tmp_path / "c.toml"
    f.write_text(_toml(d))
    out = tmp_path / "o"
    assert main(["campaign", str(f), "--out", str(out), "--workers", "1", "--json"]) == 0
    text = (out / "report.md").read_text()
    drawn = [n for n in ("settling.png", "bands.png") if (out / n).exists()]
    assert drawn == ["settling.png", "bands.png"] and all(f"({n})" in text for n in drawn)
    # a table with more draws than the campaign's count ("2 of the campaign's 1" before)
    from l1hsv.studies import load_campaign, write_report

    other = tmp_path / "other"
    other.mkdir()
    small = write_report(load_campaign(f).with_runs(1), RunTable(out / "runs").read(), other,
                         figures=False).read_text()
    assert ("2 (the 1 of this call's count and 1 more flown by an earlier call with a larger "
            "one) parameter draws") in small
    assert main(["campaign", str(f), "--out", str(out), "--resume", "--no-figures",
                 "--json"]) == 0
    text = (out / "report.md").read_text()
    assert ".png" not in text and not any((out / n).exists() for n in drawn)
    with pytest.raises(ParameterError, match="campaign's folder"):   # not its table: said
        RunTable(out).read()
    assert len(RunTable(tmp_path / "empty").read()) == 0         # a table not yet written
    assert not (tmp_path / "empty").exists()                     # and not created by reading


def test_bad_files_refused_at_load_not_at_the_first_draw_or_run(tmp_path):
    """A truncation holding almost none of the normal's probability loaded and failed at the
    first draw (named without .truncate); a t_final_s the step rounds onto the command's change
    (50.001 s at 2 ms: 50 s, the step at 50 s) loaded and gave no metrics in every row."""
    tight = BASE | {"dispersions": {"EI": {"distribution": "normal", "sigma": 1000.0,
                                           "truncate": [0.99999, 1.00001]}}}
    with pytest.raises(ParameterError, match=r"holds .* of the normal's probability") as e:
        campaign_from_dict(tight)
    assert e.value.field == "dispersions.EI.truncate"
    rounded = BASE | {"campaign": BASE["campaign"] | {"scenarios": ["gamma-step"],
                                                      "t_final_s": 50.001}}
    with pytest.raises(ParameterError, match=r"end at 50 s") as e:
        campaign_from_dict(rounded)
    assert e.value.field == "campaign.t_final_s"


def test_the_python_api_names_its_own_keywords_and_the_cli_its_options(tmp_path, capsys):
    c = campaign_from_dict(BASE | {"campaign": BASE["campaign"] | {
        "controllers": ["paper-printed"], "runs": 1, "t_final_s": 55.0}})
    out = tmp_path / "o"
    run_campaign(c, out, workers=1)
    with pytest.raises(ParameterError, match="already holds a campaign table") as e:
        run_campaign(c, out, workers=1)
    assert e.value.field == "out_dir"
    with pytest.raises(ParameterError) as e:
        c.with_runs(0)
    assert e.value.field == "runs"


def test_a_folder_that_cannot_be_written_is_refused_by_name(tmp_path, capsys, monkeypatch):
    """--out under a file, or in a folder the process may not write: a PermissionError
    traceback from the table's first mkdir before; now one line naming --out, nothing run."""
    blocker = tmp_path / "file.txt"
    blocker.write_text("mine")
    with pytest.raises(ParameterError, match=r"out_dir.*cannot write"):
        run_campaign(campaign_from_dict(BASE), blocker / "sub")
    path = tmp_path / "c.toml"
    path.write_text('[campaign]\nname = "t"\ncontrollers = ["paper-printed"]\n'
                    'scenarios = ["speed-step"]\nruns = 2\nseed = 1\nt_final_s = 60.0\n')
    import tempfile

    def denied(*a, **k):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(tempfile, "TemporaryFile", denied)   # a read-only folder, as root too
    ro = tmp_path / "ro"
    ro.mkdir()
    assert main(["campaign", str(path), "--out", str(ro), "--workers", "1", "--json"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out" in err[0] and "Permission denied" in err[0], err
    assert list(ro.iterdir()) == [] and blocker.read_text() == "mine"


def test_a_full_disk_while_a_campaign_writes_is_one_line_naming_out(tmp_path, capsys,
                                                                   monkeypatch):
    """A part of the table that cannot be written (a full disk): pyarrow's OSError traceback
    before; now one line naming --out and the part, the rows kept in memory for a retry."""
    import pyarrow.parquet as pq

    def full(*a, **k):
        raise OSError(28, "No space left on device")

    table = RunTable(tmp_path / "t" / "runs")
    table.add({"run": 0, "status": "ok"})
    monkeypatch.setattr(pq, "write_table", full)
    with pytest.raises(ParameterError, match=r"out_dir.*part-000000.*No space left"):
        table.flush()
    assert table._pending == [{"run": 0, "status": "ok"}]
    path = tmp_path / "c.toml"
    path.write_text('[campaign]\nname = "t"\ncontrollers = ["paper-printed"]\n'
                    'scenarios = ["speed-step"]\nruns = 1\nseed = 1\nt_final_s = 60.0\n')
    assert main(["campaign", str(path), "--out", str(tmp_path / "o"), "--workers", "1",
                 "--json"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out" in err[0] and "No space left" in err[0], err
    monkeypatch.undo()              # the table written, the report not: also --out
    real = Path.write_text

    def md_full(self, *a, **k):
        if self.suffix == ".md":
            raise OSError(28, "No space left on device")
        return real(self, *a, **k)

    monkeypatch.setattr(Path, "write_text", md_full)
    assert main(["campaign", str(path), "--out", str(tmp_path / "p"), "--workers", "1",
                 "--json", "--no-figures"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out" in err[0] and "report.md" in err[0], err


def test_a_file_named_in_a_campaign_is_looked_up_beside_it_only(tmp_path, monkeypatch):
    """A scenario file missing beside the campaign file but present in the current folder was
    flown from there: the study depended on where it was started."""
    from l1hsv.studies import load_campaign

    (tmp_path / "mine.toml").write_text((Path(__file__).parents[1] / "examples" / "scenarios"
                                         / "speed-step.toml").read_text())
    sub = tmp_path / "sub"
    sub.mkdir()
    text = ('[campaign]\nname = "t"\ncontrollers = ["paper-printed"]\nscenarios = '
            '["mine.toml"]\nruns = 2\nseed = 1\n')
    (sub / "c.toml").write_text(text)
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ParameterError, match=r"mine\.toml") as exc:
        load_campaign(sub / "c.toml")
    assert exc.value.field.startswith("campaign.scenarios")
    (tmp_path / "c.toml").write_text(text)                 # beside it: found
    assert load_campaign(tmp_path / "c.toml").scenarios == ("mine.toml",)


def test_only_an_empty_list_is_refused_as_such(tmp_path):
    with pytest.raises(ParameterError, match="names no draw") as exc:
        run_campaign(campaign_from_dict(BASE), tmp_path / "o", only=[])
    assert exc.value.field == "only" and not (tmp_path / "o").exists()


def test_a_half_normal_value_can_be_capped():
    """mean 0, truncate [0, cap] on a value: refused with a message that contradicted itself
    ("around the normal's mean (0) with low >= 0, got [0.0, 0.0003]")."""
    d = BASE | {"dispersions": {"noise_q_rad_s": {"distribution": "normal", "mean": 0.0,
                                                  "sigma": 1e-4, "truncate": [0.0, 3e-4]}}}
    c = campaign_from_dict(d)
    v = [c.with_runs(200).draw(i)["noise_q_rad_s"] for i in range(200)]
    assert min(v) >= 0.0 and max(v) <= 3e-4
    for bad in ([0.0, math.inf], [1e-4, 3e-4], [-1e-4, 3e-4]):
        d["dispersions"]["noise_q_rad_s"]["truncate"] = bad
        with pytest.raises(ParameterError, match="two finite bounds") as exc:
            campaign_from_dict(d)
        assert exc.value.field == "dispersions.noise_q_rad_s.truncate"


def test_runs_go_in_full_batches_of_lanes():
    """The vector-lane loop advances all its lanes whatever the number filled: 40 runs on 2
    workers went in batches of 5 (1.06 times one worker's runs per second, measured); now in
    full batches, fewer only where there are fewer runs than a full batch per worker, each
    batch of one controller and scenario, the groups taken in turn."""
    from l1hsv.sim.ensemble import LANES
    from l1hsv.studies.campaign import _chunks

    keys = [(i, c, "gamma-step") for c in ("a", "b") for i in range(40)]
    chunks = _chunks(keys, 2)
    assert [len(c) for c in chunks] == [LANES] * 10
    assert all(len({k[1:] for k in c}) == 1 for c in chunks)
    assert [c[0][1] for c in chunks[:2]] == ["a", "b"]
    assert sorted(k for c in chunks for k in c) == sorted(keys)
    assert [len(c) for c in _chunks(keys[:6], 2)] == [3, 3]
    assert [len(c) for c in _chunks(keys[:12], 1)] == [LANES, 4]


def test_the_reports_percentiles_say_how_many_runs_they_are_over(tmp_path):
    """Overshoot and the errors are NaN for a run that has none (its response does not move
    one way): the percentiles are over the others, and the report said "over the successful
    runs" (3) where one had a value."""
    import pandas as pd

    from l1hsv.studies.report import summary, write_report

    c = campaign_from_dict(BASE).with_runs(3)
    nan = float("nan")
    df = pd.DataFrame({
        "run": [0, 1, 2], "controller": ["paper-printed"] * 3, "scenario": ["speed-step"] * 3,
        "status": ["ok"] * 3, "message": [""] * 3, "dt_used_s": [2e-3] * 3,
        "settling_time_to_command_s": [50.0, 51.0, nan], "overshoot_pct": [nan, 73.4, nan],
        "steady_state_error_pct": [0.1, 0.2, 0.3], "reference_error_pct": [1.0, 2.0, 3.0],
        "factor_EI": [0.9, 1.0, 1.1], "factor_servo_omega_rad_s": [1.0, 1.05, 0.95]})
    (r,) = summary(df)
    assert (r["success"], r["reached"], r["overshoot_pct_n"], r["reference_error_pct_n"]) == \
        (3, 2, 1, 3)
    text = write_report(c, df, tmp_path, figures=False).read_text()
    row = next(ln for ln in text.splitlines() if ln.startswith("| paper-printed | speed-step"))
    assert "73.4 / 73.4 / 73.4 (1 of 3)" in row and row.count(" of 3)") == 1


@pytest.mark.parametrize("values", [[149.8239392 + 1e-7 * k for k in range(8)],
                                    [100.0, 100.02, 100.05], [0.0] * 3, [1.0, 2.0, 40.0]])
def test_a_histogram_of_nearly_equal_values_reads_as_them(tmp_path, monkeypatch, values):
    """Settling times equal to 1e-7 s are one bar at their value, the ticks written as values
    (they read "39.2, 40.0" beside an offset "1e-6+1.498239e2" over the axis label); a real
    spread keeps its bins from its least to its largest value."""
    import pandas as pd

    from l1hsv import plots

    drawn = []
    monkeypatch.setattr(plots, "_savefig_named", lambda fig, path: drawn.append(fig) or path)
    df = pd.DataFrame({"controller": "baseline", "scenario": "speed-step", "status": "ok",
                       "settling_time_s": values})
    plots.campaign_histograms(df, "settling_time_s", tmp_path / "h.png", "settling [s]")
    ax = drawn[0].axes[0]
    drawn[0].canvas.draw()
    lo, hi = ax.get_xlim()
    assert ax.xaxis.get_offset_text().get_text() == ""
    assert lo <= min(values) and max(values) <= hi
    # each tick labelled with its own value, three of them at least inside the axis
    shown = [float(t.get_text().replace("\u2212", "-")) for t in ax.get_xticklabels()]
    ticks = ax.get_xticks()
    assert np.allclose(shown, ticks, rtol=1e-9, atol=1e-12)
    assert np.sum((ticks >= lo) & (ticks <= hi)) >= 3
    width = hi - lo
    least = 1e-3 * max(abs(v) for v in values) or 1.0      # all zero: an axis of 1
    if np.ptp(values) < least:
        assert width >= least                                # one bar, on an axis of its own
        assert sum(b.get_height() > 0 for b in ax.patches) == 1
    else:
        assert width < 1.2 * np.ptp(values)          # the bins span the values (and margins)


def test_a_failure_before_any_row_leaves_no_record_in_ones_own_folder(tmp_path, monkeypatch):
    """The record of the campaign (campaign.json) had stayed in a folder that was there before
    the failure: the next campaign there was refused as 'another campaign's table'."""
    import l1hsv.studies.campaign as C

    c = campaign_from_dict(BASE | {"campaign": BASE["campaign"] | {"runs": 1,
                                                                   "controllers": ["baseline"]}})

    def fail(*args):
        raise RuntimeError("stop")

    (tmp_path / "mine").mkdir()
    with monkeypatch.context() as m:
        m.setattr(C, "_task", fail)
        with pytest.raises(RuntimeError):
            run_campaign(c, tmp_path / "mine", workers=1)
    assert (tmp_path / "mine").is_dir() and not any((tmp_path / "mine").iterdir())
    other = campaign_from_dict(BASE | {"campaign": BASE["campaign"] | {
        "runs": 1, "controllers": ["baseline"], "seed": 12}})
    run_campaign(other, tmp_path / "mine", workers=1)        # refused before
    assert RunTable(tmp_path / "mine" / "runs").read()["run"].tolist() == [0]


def test_rows_without_their_record_are_not_resumed(tmp_path):
    c = campaign_from_dict(BASE | {"campaign": BASE["campaign"] | {
        "runs": 1, "controllers": ["baseline"]}})
    run_campaign(c, tmp_path / "o", workers=1)
    (tmp_path / "o" / "campaign.json").unlink()
    other = campaign_from_dict(BASE | {"campaign": BASE["campaign"] | {
        "runs": 2, "controllers": ["baseline"], "seed": 12}})
    with pytest.raises(ParameterError, match="nothing tells which campaign") as e:
        run_campaign(other, tmp_path / "o", workers=1, resume=True)
    assert e.value.field == "out_dir"          # they had been resumed as seed 12's
    assert RunTable(tmp_path / "o" / "runs").read()["run"].tolist() == [0]


@pytest.mark.parametrize("only", [[1.5], ["1"], 2, "1", [True], [-1]])
def test_only_takes_a_list_of_whole_draw_numbers(tmp_path, only):
    with pytest.raises(ParameterError) as e:          # had raised from inside numpy, or flown
        run_campaign(campaign_from_dict(BASE), tmp_path / "o", only=only)   # True as draw 1
    assert e.value.field == "only" and not (tmp_path / "o").exists()


@pytest.mark.parametrize("key, value", [("modes", 3), ("dt_s", 0.001),
                                        ("atmosphere", "frozen"), ("t_final_s", 90.0)])
def test_a_delay_margin_file_refuses_the_monte_carlo_keys(key, value):
    data = {"campaign": {"name": "dm", key: value},
            "delay_margin": {"controllers": ["baseline"], "scenario": "gamma-step",
                             "gammas": [3e4]}}
    with pytest.raises(ParameterError, match=f"delay_margin.{key}") as e:
        campaign_from_dict(data)                 # accepted and ignored: us76 for "frozen"
    assert e.value.field == f"campaign.{key}"


@pytest.mark.parametrize("quantity", ["d", "CD_alpha", "CD_delta"])
def test_a_factor_on_a_quantity_of_nominal_zero_is_refused(quantity):
    from l1hsv.vehicle.params import paper_params

    assert getattr(paper_params(1), quantity) == 0.0
    data = _with(dispersions__x=None)
    data["dispersions"] = {quantity: {"distribution": "fixed", "value": 50.0}}
    with pytest.raises(ParameterError, match="nominal value is 0") as e:
        campaign_from_dict(data)               # accepted, and 50 x 0 had changed nothing
    assert e.value.field == f"dispersions.{quantity}"


def test_a_dispersion_built_in_python_checks_its_name_and_truncation():
    import dataclasses

    from l1hsv.studies.campaign import Dispersion

    for kw, field in (({"quantity": "nope"}, "dispersions.nope"),
                      ({"truncate": (0.7, "a")}, "dispersions.EI.truncate"),
                      ({"truncate": (0.7,)}, "dispersions.EI.truncate")):
        args = {"quantity": "EI", "distribution": "normal", "params": (("sigma", 0.1),)} | kw
        with pytest.raises(ParameterError) as e:      # a bare TypeError or ValueError before
            Dispersion(**args)
        assert e.value.field == field
    choice = Dispersion("n_modes", "choice", (("values", [1, 2]), ("weights", [1, 3])))
    again = dataclasses.replace(choice)          # it had refused its own tuple of values
    assert again == choice and again.params == (("values", (1, 2)), ("weights", (1, 3)))
