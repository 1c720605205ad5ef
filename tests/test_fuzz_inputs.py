"""Fuzz the file loaders (hypothesis): any input gives a result or a typed l1hsv error with a
one-line message, never another exception."""

import string
from importlib import resources

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from l1hsv.autopilot.config import load_autopilot
from l1hsv.autopilot.l1_designs import load_l1_designs
from l1hsv.errors import L1HSVError
from l1hsv.scenarios import load_scenario, scenario_from_dict
from l1hsv.vehicle.params import load_params

SETTINGS = settings(max_examples=150, deadline=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture])

_scalars = st.one_of(st.booleans(), st.integers(-10**6, 10**6),
                     st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=12))
_keys = st.sampled_from(["name", "t_final_s", "outer", "primary", "start", "commands",
                         "description", "gamma", "speed", "altitude", "type", "t_s", "to_deg",
                         "to_m_s", "to_ft", "to_m", "t_start_s", "t_end_s", "amplitude_deg",
                         "width_s", "terms", "path", "speed_m_s", "altitude_ft", "gamma_deg",
                         "step", "ramp", "doublet", "sum", "hold", "csv", "x"])
_values = st.recursive(_scalars, lambda kids: st.one_of(st.lists(kids, max_size=3),
                                                        st.dictionaries(_keys, kids,
                                                                        max_size=5)),
                       max_leaves=12)


def _ok_or_typed(fn, *args):
    try:
        fn(*args)
    except L1HSVError as exc:
        assert "\n" not in str(exc), str(exc)


@SETTINGS
@given(st.dictionaries(_keys, _values, max_size=7))
def test_scenario_mappings(data):
    _ok_or_typed(scenario_from_dict, data, ".")


_shipped = resources.files("l1hsv.autopilot").joinpath("data/paper_autopilot.toml").read_text()
_designs = resources.files("l1hsv.autopilot").joinpath("data/paper_l1.toml").read_text()


def _mutate(text: str, data) -> str:
    """The shipped file with some values replaced by garbage (the structure stays TOML-like)."""
    lines = text.splitlines()
    for _ in range(data.draw(st.integers(1, 4))):
        i = data.draw(st.integers(0, len(lines) - 1))
        if "=" in lines[i]:
            key = lines[i].split("=", 1)[0]
            val = data.draw(st.one_of(st.text(string.printable, max_size=10),
                                      st.sampled_from(["-1.0", "nan", "inf", "0", "true",
                                                       '"x"', "[]", "[1, 2]", "1e400",
                                                       "{a = 1}", '"l1"', '"mrac"']),
                                      st.integers(-5, 5).map(str)))
            lines[i] = f"{key}= {val}"
        else:
            lines[i] = data.draw(st.text(string.printable, max_size=20))
    return "\n".join(lines)


@SETTINGS
@given(st.data())
def test_autopilot_files(tmp_path_factory, data):
    d = tmp_path_factory.mktemp("ap")
    (d / "paper_l1.toml").write_text(_mutate(_designs, data) if data.draw(st.booleans())
                                     else _designs)
    ap = d / "autopilot.toml"
    ap.write_text(_mutate(_shipped, data))
    _ok_or_typed(load_autopilot, ap)
    _ok_or_typed(load_l1_designs, d / "paper_l1.toml")


@SETTINGS
@given(st.binary(max_size=300))
def test_any_bytes_as_any_input_file(tmp_path_factory, blob):
    d = tmp_path_factory.mktemp("bin")
    f = d / "input.toml"
    f.write_bytes(blob)
    for loader in (load_scenario, load_autopilot, load_l1_designs, load_params):
        _ok_or_typed(loader, f)


def test_a_folder_or_a_binary_file_is_a_one_line_error(tmp_path):
    import pytest

    (tmp_path / "bin.toml").write_bytes(b"\x00\x01\x02\xff")
    for loader in (load_scenario, load_autopilot, load_l1_designs, load_params):
        for arg, needle in ((tmp_path, "folder"), (tmp_path / "bin.toml", "not a text")):
            with pytest.raises(L1HSVError, match=needle):
                loader(arg)
