"""Scenarios: signals, breakpoints, built-ins, TOML loader and its errors, CSV series."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from l1hsv.errors import AtmosphereRangeError, ParameterError
from l1hsv.scenarios import (
    BUILTIN,
    Doublet,
    Hold,
    Ramp,
    Scenario,
    Series,
    Start,
    Step,
    Sum,
    load_scenario,
)
from l1hsv.vehicle.atmosphere import FT

ROOT = Path(__file__).resolve().parents[2]
START = Start(2380.0, 85000 * FT, 0.0)


def _toml(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


BASE = """
name = "t"
outer = "gamma"
primary = "gamma"
[start]
speed_m_s = 2380
altitude_ft = 85000
gamma_deg = 0
"""


def test_builtins_are_the_papers_section_v():
    g, v, h = BUILTIN["gamma-step"], BUILTIN["speed-step"], BUILTIN["altitude-step"]
    for s in (g, v, h):
        assert s.t_final_s == 400.0
        assert s.start.altitude_m == pytest.approx(85000 * 0.3048, abs=1e-9)
        assert s.event_time_s() == 50.0
    assert g.start.speed_m_s == 2380 and g.outer == "gamma" and g.primary == "gamma"
    t, x = g.breakpoints("gamma")
    np.testing.assert_allclose(t, [0, 50, 50, 400])
    np.testing.assert_allclose(x, [0, 0, math.radians(3), math.radians(3)])
    np.testing.assert_allclose(g.breakpoints("speed")[1], [2380, 2380])
    assert v.start.speed_m_s == 2400 and v.outer == "gamma" and v.primary == "speed"
    np.testing.assert_allclose(v.breakpoints("speed")[1], [2400, 2400, 2500, 2500])
    np.testing.assert_allclose(v.breakpoints("gamma")[1], [0, 0])
    assert h.outer == "altitude" and h.primary == "altitude" and h.start.speed_m_s == 2380
    np.testing.assert_allclose(h.breakpoints("altitude")[1] / FT, [85000, 85000, 88000, 88000])


@pytest.mark.parametrize("name", sorted(BUILTIN))
def test_example_toml_loads_equal_to_builtin(name):
    loaded = load_scenario(ROOT / "examples" / "scenarios" / f"{name}.toml")
    assert loaded == BUILTIN[name]
    assert load_scenario(name) is BUILTIN[name]


def test_value_at_duplicated_time_is_the_later_one():
    s = Scenario("s", START, {"gamma": Step(50.0, 0.05)})
    assert s.command("gamma", [49.999, 50.0, 50.001]).tolist() == [0.0, 0.05, 0.05]


def test_ramp_doublet_and_sum():
    s = Scenario("s", START, {"gamma": Sum((Ramp(10, 20, 0.1), Doublet(100, 0.01, 2.0)))})
    c = s.command("gamma", [0, 15, 20, 100, 101.9, 102, 103, 104, 200])
    np.testing.assert_allclose(c, [0, 0.05, 0.1, 0.11, 0.11, 0.09, 0.09, 0.1, 0.1])
    assert s.event_time_s() == 10.0


def _signals():
    step = st.builds(Step, st.floats(0, 500), st.floats(-0.2, 0.2))
    ramp = st.tuples(st.floats(0, 400), st.floats(0.1, 100), st.floats(-0.2, 0.2)).map(
        lambda a: Ramp(a[0], a[0] + a[1], a[2]))
    doublet = st.builds(Doublet, st.floats(0, 500), st.floats(-0.1, 0.1), st.floats(0.1, 50))
    base = st.one_of(st.just(Hold()), step, ramp, doublet)
    return st.one_of(base, st.lists(base, min_size=1, max_size=4).map(lambda x: Sum(tuple(x))))


@settings(max_examples=60, deadline=None)
@given(_signals(), st.floats(1.0, 600.0))
def test_breakpoints_cover_the_run_and_are_monotonic(signal, t_final):
    s = Scenario("s", START, {"gamma": signal}, t_final_s=t_final)
    t, v = s.breakpoints("gamma")
    assert t.dtype == np.float64 and v.dtype == np.float64 and t.ndim == 1 and t.shape == v.shape
    assert t[0] == 0.0 and t[-1] == t_final
    assert np.all(np.diff(t) >= 0) and np.all(np.isfinite(v))
    assert not np.any((np.diff(t)[1:] == 0) & (np.diff(t)[:-1] == 0))  # at most a pair
    assert v[0] == 0.0 or t[1] == 0.0


@settings(max_examples=40, deadline=None)
@given(st.lists(_signals(), min_size=1, max_size=3), st.floats(0, 400))
def test_sum_is_trim_plus_sum_of_deviations(terms, t_query):
    trim = 0.01
    start = Start(2380.0, 85000 * FT, trim)
    total = Scenario("s", start, {"gamma": Sum(tuple(terms))}).command("gamma", t_query)[0]
    parts = [Scenario("s", start, {"gamma": x}).command("gamma", t_query)[0] - trim
             for x in terms]
    assert total == pytest.approx(trim + sum(parts), abs=1e-12)


@pytest.mark.parametrize("kwargs, field", [
    ({"outer": "pitch"}, "outer"),
    ({"primary": "theta"}, "primary"),
    ({"t_final_s": -1.0}, "t_final_s"),
    ({"commands": {"altitude": Step(10, 26000.0)}}, "commands.altitude"),
    ({"outer": "altitude", "primary": "altitude", "commands": {"gamma": Step(10, 0.1)}},
     "commands.gamma"),
    ({"primary": "altitude"}, "primary"),
    ({"commands": {"roll": Hold()}}, "commands.roll"),
])
def test_bad_scenarios_name_the_field(kwargs, field):
    with pytest.raises(ParameterError) as err:
        Scenario("s", START, **kwargs)
    assert err.value.field == field


def test_bad_signals():
    with pytest.raises(ParameterError, match="t_end_s"):
        Ramp(10, 5, 1.0)
    with pytest.raises(ParameterError, match="width_s"):
        Doublet(10, 1.0, 0.0)
    with pytest.raises(ParameterError, match="to"):
        Step(10, math.nan)
    with pytest.raises(ParameterError, match="altitude_m"):
        Start(2380, 200000.0)
    # trim's range of flight-path angles, not only (-pi/2, pi/2): a start it cannot fly from
    with pytest.raises(ParameterError, match=r"start.gamma_rad.*-30 and \+30 deg.*31 deg"):
        Start(2380, 25908.0, math.radians(31.0))
    assert Start(2380, 25908.0, -math.radians(29.9)).gamma_rad == -math.radians(29.9)


@pytest.mark.parametrize("extra, field", [
    ('[commands.gamma]\ntype = "step"\nt_s = 50\nto_deg = "three"\n', "commands.gamma.to_deg"),
    ('[commands.gamma]\ntype = "step"\nt_s = 50\n', "commands.gamma.to_rad"),
    ('[commands.gamma]\ntype = "step"\nto_deg = 3\n', "commands.gamma.t_s"),
    ('[commands.gamma]\ntype = "step"\nt_s = 50\nto_deg = 3\nto_rad = 0.05\n',
     "commands.gamma.to_deg"),
    ('[commands.gamma]\ntype = "wobble"\n', "commands.gamma.type"),
    ('[commands.gamma]\nt_s = 50\nto_deg = 3\n', "commands.gamma.type"),    # missing, so said
    ('[commands.gamma]\ntype = "step"\nt_s = 50\nto_ft = 3\n', "commands.gamma.to_ft"),
    ('[commands.gamma]\ntype = "ramp"\nt_start_s = 50\nt_end_s = 40\nto_deg = 3\n',
     "commands.gamma.t_end_s"),
    ('[commands.gamma]\ntype = "sum"\n[[commands.gamma.terms]]\ntype = "step"\nt_s = 1\n'
     'to_deg = true\n', "commands.gamma.terms[0].to_deg"),
    ('[commands.speed]\ntype = "step"\nt_s = -5\nto_m_s = 2400\n', "commands.speed.t_s"),
    ('[commands.pitch]\ntype = "hold"\n', "commands.pitch"),
    ('[commands.gamma]\ntype = "csv"\npath = "nope.csv"\n', "commands.gamma.path"),
])
def test_toml_errors_name_the_key(tmp_path, extra, field):
    with pytest.raises(ParameterError) as err:
        load_scenario(_toml(tmp_path, BASE + extra))
    assert err.value.field == field
    if "type" not in extra:
        assert "missing" in err.value.message          # it had read "got None"


def test_toml_unknown_top_level_key(tmp_path):
    with pytest.raises(ParameterError) as err:
        load_scenario(_toml(tmp_path, "bogus = 1\n" + BASE))
    assert err.value.field == "bogus"


def test_toml_start_errors(tmp_path):
    text = 'name = "t"\n[start]\nspeed_m_s = 2380\n'
    with pytest.raises(ParameterError) as err:
        load_scenario(_toml(tmp_path, text))
    assert err.value.field == "start.altitude_m"
    with pytest.raises(ParameterError) as err:
        load_scenario(_toml(tmp_path, text + "altitude_ft = 85000\nmach = 8\n"))
    assert err.value.field == "start.mach"
    with pytest.raises(ParameterError, match="neither a built-in"):
        load_scenario("no-such-scenario")
    with pytest.raises(ParameterError, match="not valid TOML"):
        load_scenario(_toml(tmp_path, "name = \n"))


def test_csv_series_converts_units_and_loads_relative_to_toml(tmp_path):
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "h.csv").write_text(
        "time_s,altitude_ft\n10,85000\n60,86000\n60,87000\n100,88000\n")
    text = BASE.replace('outer = "gamma"', 'outer = "altitude"').replace(
        'primary = "gamma"', 'primary = "altitude"')
    s = load_scenario(_toml(tmp_path, text + '[commands.altitude]\ntype = "csv"\n'
                                             'path = "data/h.csv"\n'))
    t, v = s.breakpoints("altitude")
    np.testing.assert_allclose(t, [0, 10, 60, 60, 100, 400])
    np.testing.assert_allclose(v / FT, [85000, 85000, 86000, 87000, 88000, 88000])
    assert s.event_time_s() == 10.0


@pytest.mark.parametrize("body, match", [
    ("time_s,gamma_deg\n0,0\n10,1\n5,2\n", "non-decreasing"),
    ("time_s,gamma_deg\n0,0\n10,nan\n", "finite"),
    ("time_s,gamma_deg\n0,0\n1,1\n1,2\n1,3\n", "at most once"),
    ("time_s,speed_m_s\n0,0\n", "one of"),
    ("t,gamma_deg\n0,0\n", "time_s"),
    ("time_s,gamma_deg\n0,x\n", "not a number"),
    ("time_s,gamma_deg\n-1,0\n", ">= 0"),
    ("time_s,gamma_deg\n0,0\n10,5_0\n", "line 3: not a number"),   # float() takes "5_0" as 50
    ("# a comment\ntime_s,gamma_deg\n", "no data rows"),
])
def test_csv_series_validation(tmp_path, body, match):
    p = tmp_path / "g.csv"
    p.write_text(body)
    with pytest.raises(ParameterError, match=match) as err:
        Series.from_csv(p, "gamma")
    assert err.value.field == "path"


def test_a_csv_error_names_the_line_of_the_file(tmp_path):
    """Comment and blank lines count: the bad value below is on line 5 of the file (it was
    reported as line 3, the third row read)."""
    p = tmp_path / "g.csv"
    p.write_text("# gamma command\n\ntime_s,gamma_deg\n0,0\n10,x\n")
    with pytest.raises(ParameterError, match=r"line 5: not a number"):
        Series.from_csv(p, "gamma")
    p.write_text("# gamma command\ntime_s,gamma_deg\n0,0\n# a note\n10\n")
    with pytest.raises(ParameterError, match=r"line 5: expected 2 fields"):
        Series.from_csv(p, "gamma")


def test_csv_series_deg_to_rad(tmp_path):
    p = tmp_path / "g.csv"
    p.write_text("# a comment\ntime_s,gamma_deg\n0,0\n100,3\n")
    s = Series.from_csv(p, "gamma")
    assert s.value == (0.0, pytest.approx(math.radians(3)))


def test_a_csv_series_with_a_byte_order_mark_loads(tmp_path):
    """Excel's "CSV UTF-8" starts with a byte-order mark: the header read '\\ufefftime_s' and
    the file was refused for lacking a time_s column."""
    p = tmp_path / "g.csv"
    p.write_bytes("time_s,gamma_deg\n0,0\n100,3\n".encode("utf-8-sig"))
    s = Series.from_csv(p, "gamma")
    assert s.value == (0.0, pytest.approx(math.radians(3)))


def test_primary_defaults_to_the_outer_loops_channel(tmp_path):
    """An altitude-hold file without a primary line was refused: "primary: 'gamma' is not
    tracked with outer = 'altitude'", a key it never wrote."""
    text = ('name = "h"\nouter = "altitude"\n[start]\nspeed_m_s = 2380\naltitude_ft = 85000\n'
            '[commands.altitude]\ntype = "step"\nt_s = 50\nto_ft = 86000\n')
    s = load_scenario(_toml(tmp_path, text))
    assert s.outer == "altitude" and s.primary == "altitude"
    s = load_scenario(_toml(tmp_path, text.replace('outer = "altitude"\n', "").replace(
        "[commands.altitude]\ntype = \"step\"\nt_s = 50\nto_ft = 86000\n",
        "[commands.gamma]\ntype = \"step\"\nt_s = 50\nto_deg = 1\n")))
    assert s.outer == "gamma" and s.primary == "gamma"
    # the one channel commanded to move (a speed step under the gamma loop read "no command
    # change inside the run": its primary was gamma)
    s = load_scenario(_toml(tmp_path, text.replace('outer = "altitude"\n', "").replace(
        "[commands.altitude]\ntype = \"step\"\nt_s = 50\nto_ft = 86000\n",
        "[commands.speed]\ntype = \"step\"\nt_s = 50\nto_m_s = 2400\n")))
    assert s.outer == "gamma" and s.primary == "speed" and s.event_time_s() == 50.0


def test_a_scenario_built_in_python_takes_the_files_primary_rule(tmp_path):
    """The same scenario built in Python and read from its file: the file's primary was the
    one channel commanded to move (speed), the dataclass's "gamma"; the two flew different
    runs (the flight-path loop's reference logged) and the Python one had no metrics."""
    text = ('name = "sp"\nt_final_s = 80\n[start]\nspeed_m_s = 2400\naltitude_ft = 85000\n'
            '[commands.speed]\ntype = "step"\nt_s = 50\nto_m_s = 2450\n')
    a = load_scenario(_toml(tmp_path, text))
    b = Scenario("sp", Start(2400.0, 85000 * FT), {"speed": Step(50.0, 2450.0)}, t_final_s=80.0)
    assert a.primary == b.primary == "speed" and a == b
    assert Scenario("h", Start(2380.0, 85000 * FT), outer="altitude").primary == "altitude"
    assert Scenario("g", Start(2380.0, 85000 * FT)).primary == "gamma"
    both = {"speed": Step(50.0, 2450.0), "gamma": Step(50.0, 0.01)}
    assert Scenario("two", Start(2400.0, 85000 * FT), both).primary == "gamma"   # the outer's
    # a primary named explicitly is kept, unless it holds while another channel moves: its
    # run had read "no command change inside the run", no metrics, nothing said
    assert Scenario("v", Start(2400.0, 85000 * FT), both, primary="speed").primary == "speed"
    with pytest.raises(ParameterError, match="primary: 'gamma' holds while \\['speed'\\] moves"):
        Scenario("v", Start(2400.0, 85000 * FT), {"speed": Step(50.0, 2450.0)}, primary="gamma")
    # a step to the trim value holds: it does not move (it had made gamma the primary beside
    # the speed step, and the run had no metrics: "no command change inside the run")
    held = {"speed": Step(20.0, 2450.0), "gamma": Step(0.0, 0.0)}
    sc = Scenario("held", Start(2400.0, 85000 * FT), held)
    assert sc.primary == "speed" and sc.event_time_s() == 20.0
    c = load_scenario(_toml(tmp_path, text + '[commands.gamma]\ntype = "step"\nt_s = 0\n'
                                              'to_deg = 0\n'))
    assert c.primary == "speed" and c.event_time_s() == 50.0
    # a step after the scenario's own end moves (in a longer run), a doublet moves
    late = Scenario("late", Start(2400.0, 85000 * FT), {"speed": Step(120.0, 2450.0),
                                                        "gamma": Step(0.0, 0.0)}, t_final_s=100.0)
    assert late.primary == "speed"
    assert Scenario("d", Start(2400.0, 85000 * FT), {"speed": Doublet(20.0, 5.0, 2.0),
                                                     "gamma": Step(0.0, 0.0)}).primary == "speed"


def test_an_altitude_loop_starts_level(tmp_path):
    """outer = "altitude" from a 3 deg climbing trim climbed to 95,400 ft and fell to 82,700 ft
    against a 3000 ft step, status ok: a climbing trim holds no altitude. Refused, the key named
    as given; a climb under outer = "gamma" is flown as before."""
    text = ('name = "h"\nouter = "altitude"\n[start]\nspeed_m_s = 2380\naltitude_ft = 85000\n'
            'gamma_deg = 3\n[commands.altitude]\ntype = "step"\nt_s = 20\nto_ft = 88000\n')
    with pytest.raises(ParameterError) as e:
        load_scenario(_toml(tmp_path, text))
    assert e.value.field == "start.gamma_deg" and "outer = 'altitude'" in e.value.message
    with pytest.raises(ParameterError) as e:
        Scenario("h", Start(2380.0, 85000 * FT, 0.05), outer="altitude", primary="altitude")
    assert e.value.field == "start.gamma_rad"
    assert load_scenario(_toml(tmp_path, text.replace("gamma_deg = 3", "gamma_deg = 0")))
    climb = 'name = "c"\n[start]\nspeed_m_s = 2380\naltitude_ft = 85000\ngamma_deg = 3\n'
    assert load_scenario(_toml(tmp_path, climb)).start.gamma_rad == pytest.approx(
        math.radians(3))


def test_a_scenario_files_errors_name_the_file_and_the_key_as_written(tmp_path):
    """An error inside a file named its key but not the file; [start] errors named the SI key
    and value (speed_ft_s = -5 read 'start.speed_m_s: must be > 0, got -1.524'); an empty file
    read 'name: missing'."""
    p = _toml(tmp_path, BASE + '[commands.gamma]\ntype = "step"\nt_s = nan\nto_deg = 3\n')
    with pytest.raises(ParameterError) as e:
        load_scenario(p)
    assert str(p) in e.value.message
    p = _toml(tmp_path, 'name = "x"\n[start]\nspeed_ft_s = -5\naltitude_ft = 85000\n', "v.toml")
    with pytest.raises(ParameterError) as e:
        load_scenario(p)
    assert e.value.field == "start.speed_ft_s" and "-5" in e.value.message
    p = _toml(tmp_path, 'name = "x"\n[start]\nspeed_m_s = 2380\naltitude_ft = -1e6\n', "h.toml")
    with pytest.raises(AtmosphereRangeError) as e:       # its type kept, as for altitude_m
        load_scenario(p)
    assert e.value.field == "start.altitude_ft"
    p = _toml(tmp_path, "", "empty.toml")
    with pytest.raises(ParameterError) as e:
        load_scenario(p)
    assert "is empty" in e.value.message


def test_csv_errors_give_the_files_lines(tmp_path):
    """Errors counted the data rows from 0 ("row 2 (50.0 s) is before row 1" for lines 4 and 3
    of the file); a Series of strings raised a bare ValueError; command(nan) gave the final
    value."""
    from l1hsv.scenarios import Series

    f = tmp_path / "nonmono.csv"
    f.write_text("time_s,gamma_deg\n0,0\n60,1\n50,2\n")
    with pytest.raises(ParameterError) as e:
        Series.from_csv(f, "gamma")
    assert "line 4: time_s 50 s is before line 3's 60 s" in e.value.message
    f = tmp_path / "nan.csv"
    f.write_text("# a comment\ntime_s,gamma_deg\n0,0\n10,nan\n")
    with pytest.raises(ParameterError) as e:
        Series.from_csv(f, "gamma")
    assert "line 4:" in e.value.message
    for bad in ((("a",), (1.0,)), (("1",), (1.0,)), ((0.0,), ("x",)), ("01", (1.0, 2.0))):
        with pytest.raises(ParameterError):
            Series(*bad)
    with pytest.raises(ParameterError) as e:
        BUILTIN["gamma-step"].command("gamma", float("nan"))
    assert e.value.field == "t"
