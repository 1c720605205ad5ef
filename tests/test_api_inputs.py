"""The flat Python API on arguments of the wrong kind: a typed error naming the argument and
what it takes, never an AttributeError or a numpy error from deep inside (each case was one,
found by scripting around the API as a user would)."""

import math

import numpy as np
import pytest

import l1hsv
from l1hsv.errors import ParameterError
from l1hsv.scenarios import BUILTIN


@pytest.fixture(scope="module")
def result():
    return l1hsv.simulate(scenario="speed-step", t_final=60.0, dt=0.004)


def test_simulate_many_of_one_number_or_one_case():
    for cases in (1, None, {"scenario": "speed-step"}, "speed-step"):
        with pytest.raises(ParameterError, match="must be a list") as exc:
            l1hsv.simulate_many(cases)
        assert exc.value.field == "cases"


@pytest.mark.parametrize("ds", [None, {}, "run.nc", 3.0])
def test_scenario_metrics_of_what_is_no_result(ds):
    with pytest.raises(ParameterError, match="simulation result") as exc:
        l1hsv.scenario_metrics(ds, BUILTIN["speed-step"])
    assert exc.value.field == "ds"


def test_scenario_metrics_takes_a_scenario_by_name_and_refuses_other_things(result):
    by_name = l1hsv.scenario_metrics(result, "speed-step")
    assert by_name == l1hsv.scenario_metrics(result, BUILTIN["speed-step"])
    with pytest.raises(ParameterError, match="must be a Scenario") as exc:
        l1hsv.scenario_metrics(result, 7)
    assert exc.value.field == "scenario"


def test_an_autopilots_replace_names_an_unknown_field():
    with pytest.raises(ParameterError, match="not a field of AutopilotConfig") as exc:
        l1hsv.load_autopilot("paper-l1").replace(foo=1)
    assert exc.value.field == "foo"


def test_a_scenarios_command_at_times_that_are_no_numbers():
    sc = BUILTIN["speed-step"]
    with pytest.raises(ParameterError, match="time") as exc:
        sc.command("speed", "x")
    assert exc.value.field == "t"
    assert sc.command("speed", [0.0, 60.0]).tolist() == [2400.0, 2500.0]


def test_from_netcdf_of_what_is_no_path():
    with pytest.raises(ParameterError, match="netCDF file's path") as exc:
        l1hsv.SimResult.from_netcdf(1)
    assert exc.value.field == "path"


def test_a_linear_model_of_matrices_that_do_not_agree():
    from l1hsv.vehicle.linearize import LinearModel

    states, units = ("a", "b"), ("m", "m/s")
    with pytest.raises(ParameterError, match=r"shape \(2, 1\)") as exc:
        LinearModel(np.zeros((2, 2)), np.zeros((3, 1)), states, units, ("u",), ("N",))
    assert exc.value.field == "B"
    with pytest.raises(ParameterError, match="finite") as exc:
        LinearModel(np.array([[math.nan, 0.0], [0.0, 1.0]]), np.zeros((2, 1)), states, units,
                    ("u",), ("N",))
    assert exc.value.field == "A"
    ok = LinearModel(np.array([[0.0, 1.0], [-4.0, -0.4]]), np.zeros((2, 1)), states, units,
                     ("u",), ("N",))
    assert ok.modes()[0].frequency_hz == pytest.approx(2.0 / (2 * math.pi))


def test_writing_a_result_where_it_cannot_be_written(result, tmp_path):
    """A folder as the path, a path under a file: a typed error naming the user's path (a raw
    IsADirectoryError named the temporary file beside it)."""
    blocker = tmp_path / "file.txt"
    blocker.write_text("mine")
    for write in (result.to_netcdf, result.to_csv):
        with pytest.raises(ParameterError, match="is a folder, not a file") as exc:
            write(tmp_path)
        assert exc.value.field == "path"
        with pytest.raises(ParameterError, match="a file, not a folder") as exc:
            write(blocker / "run.nc")
        assert exc.value.field == "path" and blocker.read_text() == "mine"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file.txt"]     # no temporary left


def test_result_files_are_named_inside_their_folder(result, tmp_path):
    """A stem of "../escape" wrote beside the folder; "" wrote hidden files ".nc", ".csv"."""
    from l1hsv.plots import plot_scenario
    from l1hsv.report import save_dataset

    out = tmp_path / "out"
    for stem in ("../escape", "", ".hidden"):
        with pytest.raises(ParameterError) as exc:
            save_dataset(result, out, stem)
        assert exc.value.field == "stem"
        with pytest.raises(ParameterError) as exc:
            plot_scenario(result.dataset, BUILTIN["speed-step"], out, stem=stem)
        assert exc.value.field == "stem"
    assert list(tmp_path.iterdir()) == []
    assert [p.name for p in save_dataset(result, out, "run")] == ["run.nc", "run.csv"]


def test_calibrate_write_names_its_option(tmp_path, capsys):
    from l1hsv.cli import main
    from l1hsv.vehicle.calibrate import write_params
    from l1hsv.vehicle.params import paper_params

    blocker = tmp_path / "file.txt"
    blocker.write_text("mine")
    with pytest.raises(ParameterError, match="a file, not a folder") as exc:
        write_params(paper_params(), blocker / "p.toml")
    assert exc.value.field == "path"
    assert main(["calibrate", "--write", str(blocker / "p.toml")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--write: " in err[-1] and "a file, not a folder" in err[-1], err


@pytest.mark.parametrize("path", [3, b"run.nc", ""])
def test_writing_a_result_to_what_is_no_path(result, path):
    for write in (result.to_netcdf, result.to_csv):
        with pytest.raises(ParameterError, match="a file's path") as exc:   # a TypeError before
            write(path)
        assert exc.value.field == "path"


def test_writing_a_result_leaves_links_and_devices_alone(result, tmp_path):
    """The atomic rename replaces whatever the name holds: a link (not its target) or a device
    node (``/dev/full``, as root, had become a regular file and the write a success)."""
    import os

    target = tmp_path / "target.nc"
    target.write_text("keep")
    (tmp_path / "link.nc").symlink_to(target)
    os.mkfifo(tmp_path / "pipe.csv")
    for write, name in ((result.to_netcdf, "link.nc"), (result.to_csv, "pipe.csv")):
        with pytest.raises(ParameterError, match="regular file") as exc:
            write(tmp_path / name)
        assert exc.value.field == "path"
    assert (tmp_path / "link.nc").is_symlink() and target.read_text() == "keep"
    assert not (tmp_path / "pipe.csv").is_file()
    assert result.to_netcdf(tmp_path / "plain.nc").is_file()


class _Duck:
    """A scenario of one's own, to simulate's documented contract: a hold at 2380 m/s and
    25908 m, with the gamma and speed commands given."""

    name = "duck"
    outer = "gamma"
    t_final_s = 2.0

    def __init__(self, **breakpoints):
        from l1hsv.scenarios import Start

        self.start = Start(2380.0, 25908.0)
        self.points = {"gamma": ([0.0, 2.0], [0.0, 0.0]), "speed": ([0.0, 2.0], [2380.0] * 2),
                       "altitude": ([0.0, 2.0], [25908.0] * 2)} | breakpoints

    def breakpoints(self, channel):
        t, v = self.points[channel]
        return np.asarray(t, dtype=float), np.asarray(v, dtype=float)


def test_a_scenario_of_ones_own_runs_and_re_runs_from_its_file(tmp_path):
    r = l1hsv.simulate(scenario=_Duck(speed=([0.0, 1.0, 1.0, 2.0], [2380.0, 2380.0, 2390.0,
                                                                     2390.0])), t_final=2.0)
    assert r.status.value == "ok"          # it had raised AttributeError 'primary' after the run
    again = l1hsv.SimResult.from_netcdf(r.to_netcdf(tmp_path / "duck.nc"))
    assert np.array_equal(again.log["V"], r.log["V"])


@pytest.mark.parametrize("points, field", [
    ({"speed": ([0.0, 1.0, 2.0], [2380.0, 2380.0])}, "commands.speed"),    # an IndexError
    ({"speed": ([[0.0, 2.0]], [[2380.0, 2380.0]])}, "commands.speed"),     # a numpy error
    ({"gamma": ([0.0, 1.0, 1.0, 1.0, 2.0], [0.0] * 5)}, "commands.gamma"),  # no re-run from file
    ({"altitude": ([0.0, 2.0], [25908.0, 26008.0])}, "commands.altitude"),  # untracked, moving
])
def test_a_scenario_of_ones_own_meets_a_scenarios_rules(points, field):
    with pytest.raises(ParameterError) as exc:
        l1hsv.simulate(scenario=_Duck(**points), t_final=2.0)
    assert exc.value.field == field


def test_a_run_is_measured_on_the_scenario_it_flew(result):
    with pytest.raises(ParameterError, match="flew 'speed-step'") as exc:
        l1hsv.scenario_metrics(result, "gamma-step")   # "the gamma_cmd command does not change"
    assert exc.value.field == "scenario"
    assert l1hsv.scenario_metrics(result.dataset, "speed-step")["primary"] == "speed"


def test_simulate_many_says_which_case_failed():
    cases = [{"scenario": "speed-step", "t_final": 1.0},
             {"scenario": "speed-step", "t_final": 1.0, "dt": 0.02}]
    with pytest.raises(ParameterError) as exc:
        l1hsv.simulate_many(cases)
    assert exc.value.field == "dt" and exc.value.case_index == 1
    assert "in cases[1]" in exc.value.__notes__
    got = l1hsv.simulate_many(cases, return_exceptions=True)
    assert got[1].case_index == 1 and got[0].status.value == "ok"


def test_numpy_integers_and_mappings_are_taken():
    from types import MappingProxyType

    r = l1hsv.simulate(scenario="speed-step", t_final=1.0, sensor_noise={"q": 1e-4},
                       noise_seed=np.int64(3),             # refused as "not a whole number"
                       initial_offset=MappingProxyType({"q": 1e-4}))    # "must be a dict"
    assert r.status.value == "ok"


@pytest.mark.parametrize("kw, field", [({"t_step_s": None}, "t_step_s"),
                                       ({"t_step_s": "50"}, "t_step_s"),
                                       ({"flex_frequency_hz": 0.0}, "flex_frequency_hz"),
                                       ({"flex_frequency_hz": -1.0}, "flex_frequency_hz"),
                                       ({"flex_frequency_hz": "2"}, "flex_frequency_hz")])
def test_step_metrics_checks_its_numbers(result, kw, field):
    from l1hsv.metrics import step_metrics

    args = {"t_step_s": 50.0} | kw
    with pytest.raises(ParameterError) as exc:      # a TypeError or a ZeroDivisionError before
        step_metrics(result, "speed", **args)
    assert exc.value.field == field


def test_a_step_refused_at_a_noisy_start_names_the_noise():
    with pytest.raises(ParameterError, match="sensor noise's first sample") as exc:
        l1hsv.simulate(scenario="speed-step", t_final=1.0, sensor_noise={"q": 1e3})
    assert exc.value.field == "dt" and "q 1000" in exc.value.message    # it blamed dt alone
    with pytest.raises(ParameterError) as exc:     # too long without the noise: not blamed on it
        l1hsv.simulate(scenario="speed-step", t_final=1.0, dt=0.02, sensor_noise={"q": 1e-4},
                       noise_period_s=0.04)
    assert exc.value.field == "dt" and "noise" not in exc.value.message


def test_from_netcdf_takes_the_runs_limits(result, tmp_path):
    path = result.to_netcdf(tmp_path / "r.nc")
    with pytest.raises(ParameterError, match="max_steps"):     # the limits reach the run
        l1hsv.SimResult.from_netcdf(path, max_steps=10)
    again = l1hsv.SimResult.from_netcdf(path, max_steps=1e9)
    assert np.array_equal(again.log["V"], result.log["V"])


def test_a_run_is_measured_on_its_scenario_whatever_its_end():
    """The step 0.007 s does not divide 60 s: the run ends at 60.004 s, the scenario measured
    is lengthened to it, the flown one was not: the commands agree by value (the arrays had
    been compared, and the run refused on its own scenario)."""
    r = l1hsv.simulate(scenario="speed-step", t_final=60.0, dt=0.007)
    assert float(r.log.time[-1]) != 60.0
    assert l1hsv.scenario_metrics(r, "speed-step")["primary"] == "speed"
    assert l1hsv.scenario_metrics(r.dataset, "speed-step")["primary"] == "speed"
    duck = l1hsv.simulate(scenario=_Duck(speed=([0.0, 1.0, 1.0, 5.0], [2380.0, 2380.0, 2390.0,
                                                                        2390.0])), t_final=2.0)
    assert l1hsv.scenario_metrics(duck, duck.scenario)["primary"] == "speed"


def test_a_dataclass_scenario_of_ones_own_sets_its_longer_runs_commands():
    """A ramp of 5 m/s per s from 1 s, defined by the object up to its t_final_s: run 1 s
    longer than it, its own breakpoints at the longer end are flown (they had been frozen at
    its own end and held)."""
    import dataclasses

    from l1hsv.scenarios import Start

    @dataclasses.dataclass(frozen=True)
    class Ramp:
        name: str = "ramp"
        start: Start = dataclasses.field(default_factory=lambda: Start(2380.0, 25908.0))
        outer: str = "gamma"
        t_final_s: float = 2.0

        def breakpoints(self, channel):
            end = self.t_final_s
            if channel == "speed":
                return np.array([0.0, 1.0, end]), np.array([2380.0, 2380.0,
                                                             2380.0 + 5.0 * (end - 1.0)])
            value = {"gamma": 0.0, "altitude": 25908.0}[channel]
            return np.array([0.0, end]), np.array([value, value])

    r = l1hsv.simulate(scenario=Ramp(), t_final=3.0)
    assert r.log["V_cmd"][-1] == pytest.approx(2390.0)       # 2385 had been held from 2 s


def test_a_divergence_at_the_elevators_limit_says_so(tmp_path):
    """At 1850 m/s and 100,000 ft the trim elevator is 28.7 deg, 1.3 deg from the 30 deg
    limit: a 1 deg gamma step saturates it from 14.4 s and the run diverges at 16.3 s; the
    message had put it down to the step alone."""
    f = tmp_path / "low.toml"
    f.write_text('name = "low"\nt_final_s = 30\nouter = "gamma"\n[start]\nspeed_m_s = 1850\n'
                 'altitude_ft = 100000\n[commands.gamma]\ntype = "step"\nt_s = 10\n'
                 'to_deg = 1\n')
    r = l1hsv.simulate(autopilot="paper-corrected", scenario=f)
    assert r.status.value == "diverged"
    assert "elevator command reached its +-30 deg limit at t = 14.38 s" in r.message, r.message
    ok = l1hsv.simulate(scenario="speed-step", t_final=60.0)
    assert "elevator command reached" not in ok.message
