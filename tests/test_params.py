"""Parameter objects: validation, provenance, TOML loading."""

import math

import pytest

from l1hsv.errors import ParameterError
from l1hsv.vehicle.params import load_params, paper_params, parameter_names


def test_every_parameter_has_unit_and_provenance():
    for row in paper_params().table():
        assert row["unit"], row["name"]
        assert row["provenance"].startswith(("paper, Section", "fitted: `l1hsv calibrate`",
                                             "chosen: ", "U.S. Standard Atmosphere")), row


def test_given_values_are_the_papers():
    p = paper_params()
    assert (p.m0, p.beam_mass, p.length, p.a) == (2800.0, 1600.0, 10.0, 2.0)
    assert p.sigma == 160.0
    assert p.mass == pytest.approx(4400.0 + p.mt)
    assert p.provenance["m0"].startswith("paper")
    assert p.provenance["I0"].startswith("fitted")


def test_derived_quantities_follow_replace():
    p = paper_params().replace(beam_mass=800.0)
    assert p.sigma == 80.0
    assert p.provenance["beam_mass"].startswith("chosen")


@pytest.mark.parametrize("field,value", [("m0", -1.0), ("I0", 0.0), ("EI", float("nan")),
                                         ("mt", float("inf")), ("damping", -0.1),
                                         ("n_modes", 0), ("n_modes", 2.0), ("S", "big")])
def test_bad_values_name_the_field(field, value):
    with pytest.raises(ParameterError, match=field):
        paper_params().replace(**{field: value})


@pytest.mark.parametrize("field", ["alpha_min", "alpha_max", "delta_min", "delta_max"])
def test_an_angle_bound_in_degrees_written_as_rad_is_refused(field):
    """alpha_max = 10 "rad" (573 deg, meant as 10 deg) was accepted and turned the alpha range
    checks of trim and analyze off."""
    p = paper_params()
    value = 10.0 if field.endswith("max") else -10.0
    with pytest.raises(ParameterError, match=f"{field}: must be within \\+-pi/2 rad"):
        p.replace(**{field: value})
    p.replace(**{field: math.copysign(1.5, value)})         # 86 deg: accepted


def test_unknown_field_and_range_order():
    with pytest.raises(ParameterError, match="wingspan"):
        paper_params().replace(wingspan=3.0)
    with pytest.raises(ParameterError, match="alpha_min"):
        paper_params().replace(alpha_min=0.5, alpha_max=0.1)


def test_params_are_frozen():
    p = paper_params()
    with pytest.raises(AttributeError):
        p.m0 = 1.0


def _write(tmp_path, text):
    path = tmp_path / "p.toml"
    path.write_text(text)
    return path


def _shipped_text():
    from importlib import resources
    return resources.files("l1hsv.vehicle").joinpath("data/paper.toml").read_text()


def test_toml_round_trip(tmp_path):
    p = load_params(_write(tmp_path, _shipped_text()))
    assert p == paper_params()


def test_toml_wrong_unit_names_the_key(tmp_path):
    text = _shipped_text().replace('[length]\nvalue = 10.0\nunit = "m"',
                                   '[length]\nvalue = 32.8\nunit = "ft"')
    with pytest.raises(ParameterError, match=r"length.*unit 'ft'"):
        load_params(_write(tmp_path, text))


def test_toml_missing_and_unknown_keys(tmp_path):
    text = _shipped_text()
    start = text.index("[I0]")
    end = text.index("[beam_mass]")
    with pytest.raises(ParameterError, match="I0: missing"):
        load_params(_write(tmp_path, text[:start] + text[end:]))
    with pytest.raises(ParameterError, match="foo"):
        load_params(_write(tmp_path, text + '\n[foo]\nvalue = 1.0\nunit = "m"\n'
                                            'provenance = "x"\n'))
    with pytest.raises(ParameterError, match="not valid TOML"):
        load_params(_write(tmp_path, "[m0\nvalue = "))
    with pytest.raises(ParameterError, match="no parameter file"):
        load_params(tmp_path / "absent.toml")


def test_parameter_names_cover_the_model():
    names = parameter_names()
    for key in ("m0", "I0", "EI", "mt", "It", "d", "S", "cbar", "CM_alpha", "n_modes"):
        assert key in names
    assert math.isfinite(paper_params().EI)


def test_write_params_writes_the_named_file_only(tmp_path):
    from l1hsv.vehicle.calibrate import write_params
    from l1hsv.vehicle.params import load_params, paper_params

    p = paper_params()
    path = write_params(p.replace(EI=2.0 * p.EI), tmp_path / "mine.toml")
    back = load_params(path)
    assert back.EI == 2.0 * p.EI and back.m0 == p.m0
    assert paper_params().EI == p.EI           # the shipped file is untouched
    assert [f.name for f in tmp_path.iterdir()] == ["mine.toml"]   # no temporary left


@pytest.mark.parametrize("n", [True, 1.0, 0, 9])
def test_the_shipped_vehicle_refuses_what_is_not_a_number_of_modes(n):
    """True and 1.0 equal 1 but are not a number of modes; 0 and 9 are out of range."""
    with pytest.raises(ParameterError, match="n_modes"):
        paper_params(n)


def test_numpy_numbers_are_numbers_kept_as_python_ones():
    """np.int64(2) modes (a loop over np.arange) and an np.float32 EI were refused as not an
    integer / not a real number; they are held as int and float."""
    import numpy as np

    p = paper_params(np.int64(2))
    assert p.n_modes == 2 and type(p.n_modes) is int
    q = p.replace(EI=np.float32(2e7), n_modes=np.int32(3))
    assert q.EI == 2e7 and type(q.EI) is float and type(q.n_modes) is int
    assert q == p.replace(EI=2e7, n_modes=3)


def test_an_integer_beyond_any_float_is_refused_by_name():
    with pytest.raises(ParameterError, match="401 digits") as exc:
        paper_params().replace(EI=10**400)
    assert exc.value.field == "EI"


def test_the_cli_names_its_own_option_for_a_bad_number_of_modes(capsys):
    from l1hsv.cli import main

    assert main(["trim", "--modes", "0"]) == 2
    assert "--modes" in capsys.readouterr().err


@pytest.mark.parametrize("call, field", [
    (lambda v: v.state(V="x"), "V"),
    (lambda v: v.state(h=None), "h"),
    (lambda v: v.rhs(["a"] * 9, [0.0, 0.0]), "x"),
    (lambda v: v.rhs(v.state(V=2380.0), "ab"), "u")])
def test_the_vehicles_state_and_rhs_name_what_is_not_a_number(call, field):
    """They raised numpy's ValueError / TypeError from float()."""
    from l1hsv.vehicle.model import Vehicle

    with pytest.raises(ParameterError) as exc:
        call(Vehicle.paper())
    assert exc.value.field == field


@pytest.mark.parametrize("length", [1e-300, 1e300])
def test_parameters_valid_alone_but_beyond_a_float_together_are_named(length):
    """A beam of 1e-300 m has modes of beta = 1.9e300 1/m: OverflowError from the mode shapes."""
    import warnings

    from l1hsv.vehicle.model import Vehicle

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        with pytest.raises(ParameterError, match="beyond a float") as exc:
            Vehicle(paper_params().replace(length=length))
    assert exc.value.field == "params"


def test_a_parameter_file_of_ones_own_is_checked_key_by_key_and_named(tmp_path):
    """A misspelt key beside a value ("vlaue") was ignored; a bad value's error did not name
    the file."""
    from pathlib import Path

    from l1hsv.errors import ParameterError
    from l1hsv.vehicle.params import load_params

    shipped = (Path(__file__).resolve().parents[1] / "src" / "l1hsv" / "vehicle" / "data"
               / "paper.toml").read_text()
    i = shipped.index("[m0]")
    f = tmp_path / "mine.toml"
    f.write_text(shipped[:i] + "[m0]\nvlaue = 3000.0\n" + shipped[i + len("[m0]\n"):])
    with pytest.raises(ParameterError, match="unknown key") as exc:
        load_params(f)
    assert exc.value.field == "m0.vlaue"
    j = shipped.index("value", i)
    k = shipped.index("\n", j)
    f.write_text(shipped[:j] + "value = -5.0" + shipped[k:])
    with pytest.raises(ParameterError, match=f"in {f}") as exc:
        load_params(f)
    assert exc.value.field == "m0"
    f.write_text(shipped[:j] + "value = 3200.0" + shipped[k:])
    assert load_params(f).m0 == 3200.0


def _shipped_with(name: str, value: str) -> str:
    """The shipped paper.toml with parameter ``name``'s value replaced by ``value``."""
    from pathlib import Path

    shipped = (Path(__file__).resolve().parents[1] / "src" / "l1hsv" / "vehicle" / "data"
               / "paper.toml").read_text()
    j = shipped.index("value", shipped.index(f"[{name}]"))
    k = shipped.index("\n", j)
    return shipped[:j] + f"value = {value}" + shipped[k:]


def test_the_cli_flies_a_vehicle_of_ones_own(tmp_path, capsys):
    import json

    from l1hsv.cli import main

    f = tmp_path / "heavy.toml"
    f.write_text(_shipped_with("m0", "3200.0"))
    assert main(["trim", "--json"]) == 0
    paper = json.loads(capsys.readouterr().out)["thrust_N"]
    assert main(["trim", "--params", str(f), "--modes", "2", "--json"]) == 0
    heavy = json.loads(capsys.readouterr().out)
    assert heavy["thrust_N"] > paper and len(heavy["xi_m"]) == 2
    assert main(["trim", "--params", str(tmp_path / "none.toml")]) == 2
    assert "--params: " in capsys.readouterr().err
    f.write_text(_shipped_with("m0", "-1.0"))
    assert main(["trim", "--params", str(f)]) == 2
    err = capsys.readouterr().err
    assert f"--params {f}: m0: " in err


def test_provenance_given_to_replace_is_checked_and_kept_with_a_run():
    """replace(provenance="lab") raised a ValueError from dict(); an empty provenance was
    stored; a run's file kept the values and dropped where they came from."""
    from l1hsv.errors import ParameterError
    from l1hsv.sim.simulate import SimResult, rerun, simulate
    from l1hsv.vehicle.model import Vehicle
    from l1hsv.vehicle.params import paper_params

    p = paper_params()
    for bad, field in (("lab", "provenance"), (None, "provenance"), ({"m0": ""}, "provenance.m0"),
                       ({"m0": 5}, "provenance.m0")):
        with pytest.raises(ParameterError) as exc:
            p.replace(m0=3000.0, provenance=bad)
        assert exc.value.field == field
    mine = p.replace(m0=3200.0, provenance={"m0": "my lab: weighed 2024"})
    r = simulate(Vehicle(mine), scenario="speed-step", t_final=5.0)
    again = rerun(dict(r.dataset.attrs))
    assert isinstance(again, SimResult)
    import json

    prov = json.loads(r.dataset.attrs["vehicle_provenance_json"])
    assert prov["m0"] == "my lab: weighed 2024" and prov["EI"].startswith("fitted")
    assert json.loads(again.dataset.attrs["vehicle_provenance_json"]) == prov   # re-run too


def test_a_parameter_files_own_mode_count_is_flown(tmp_path, capsys):
    """A file with n_modes = 3 was trimmed with 1 mode (the option's default), while n_modes = 9
    in it was refused: the file's count stands unless --modes gives another."""
    import json

    from l1hsv.cli import main

    f = tmp_path / "three.toml"
    f.write_text(_shipped_with("n_modes", "3"))
    assert main(["trim", "--params", str(f), "--json"]) == 0
    assert len(json.loads(capsys.readouterr().out)["xi_m"]) == 3
    assert main(["trim", "--params", str(f), "--modes", "2", "--json"]) == 0
    assert len(json.loads(capsys.readouterr().out)["xi_m"]) == 2
    assert main(["trim", "--json"]) == 0
    assert len(json.loads(capsys.readouterr().out)["xi_m"]) == 1
    assert main(["trim", "--modes", "9"]) == 2
    assert "--modes: must be from 1 to 8" in capsys.readouterr().err


def test_a_crossed_range_names_both_ends():
    """delta_max = -0.6 (below delta_min) was reported as delta_min's error alone."""
    p = paper_params()
    with pytest.raises(ParameterError) as exc:
        p.replace(delta_max=-0.6)
    assert exc.value.field == "delta_min/delta_max"
    assert "delta_max (-0.6)" in exc.value.message
