"""Autopilot configuration files: the shipped one loads; bad ones name the key."""

import math

import pytest

from l1hsv.autopilot.config import load_autopilot, paper_autopilot
from l1hsv.autopilot.synthesis import synthesize
from l1hsv.errors import DesignError, ParameterError
from l1hsv.vehicle.trim import trim


def test_shipped_configuration():
    ap = paper_autopilot()
    assert ap.nominal_feedback == "linear-model" and ap.scaling == "match-b"
    assert ap.servo_omega_rad_s == 100.0 and ap.delta_e_max_rad == pytest.approx(math.radians(30))
    assert ap.state_units["altitude"] == 1e-3
    for section in ("designs", "nominal_feedback", "scaling", "servo", "limits", "state_units"):
        assert ap.provenance[section]
    # the paper's loop designs, exactly
    d = ap.designs
    assert d["pitch"].Am.tolist() == [[0.0, 1.0], [-400.0, -40.0]]
    assert d["pitch"].b.tolist() == [0.0, -11.0] and d["pitch"].k == 20.0
    assert d["gamma"].Am.tolist() == [[-0.06]] and d["gamma"].k == 1.0
    assert d["velocity"].Am.tolist() == [[-0.02]] and d["velocity"].k == 20.0
    assert d["altitude"].Am.tolist() == [[-0.025]] and d["altitude"].k == 10.0


def test_synthesis_puts_the_known_dynamics_at_Am():
    ap = paper_autopilot()
    g = synthesize(ap, trim())
    p = g.loops["pitch"]
    closed = p.a_plant[1] + p.b_plant[1] * p.k_x
    assert closed == pytest.approx(ap.designs["pitch"].Am[1], abs=1e-9)
    assert p.b_plant[1] * p.scale == pytest.approx(-11.0)
    for loop in ("gamma", "velocity", "altitude"):
        lg = g.loops[loop]
        bs = lg.state_unit * lg.b_plant[0]
        assert lg.a_plant[0, 0] + bs * lg.k_x[0] == pytest.approx(ap.designs[loop].Am[0, 0])
        assert bs * lg.scale == pytest.approx(ap.designs[loop].b[0])


def _shipped():
    from importlib import resources
    return resources.files("l1hsv.autopilot").joinpath("data/paper_autopilot.toml").read_text()


def _write(tmp_path, text):
    (tmp_path / "paper_l1.toml").write_text(
        __import__("importlib").resources.files("l1hsv.autopilot").joinpath(
            "data/paper_l1.toml").read_text())
    p = tmp_path / "ap.toml"
    p.write_text(text)
    return p


def test_file_round_trip(tmp_path):
    ap = load_autopilot(_write(tmp_path, _shipped()))
    assert ap == paper_autopilot()


@pytest.mark.parametrize("old,new,key", [
    ("omega_rad_s = 100.0", "omega_rad_s = -1.0", "servo.omega_rad_s: must be a positive"),
    ("delta_e_max_deg = 30.0", "delta_e_max_deg = 0.0",
     "limits.delta_e_max_deg: must be a positive finite angle in degrees, at most 90, got 0.0"),
    # an angle limit beyond 90 deg limits nothing (1000 and 500 had been taken)
    ("delta_e_max_deg = 30.0", "delta_e_max_deg = 1000.0",
     "limits.delta_e_max_deg: must be a positive finite angle in degrees, at most 90, got "
     "1000.0"),
    ("gamma_cmd_max_deg = 10.0", "gamma_cmd_max_deg = 500.0", "limits.gamma_cmd_max_deg"),
    ("omega_rad_s = 100.0", "omega_rad_s = \"fast\"", "servo.omega_rad_s"),
    ('mode = "match-b"', 'mode = "magic"', "scaling.mode"),
    ('altitude = "km"', 'altitude = "furlong"', "state_units.altitude"),
    ("zeta = 0.7", "zeta = 0.7\nspeed = 3", "servo.speed"),
    ("[limits]", "[limitz]", "limitz"),
])
def test_bad_files_name_the_key(tmp_path, old, new, key):
    text = _shipped()
    assert old in text
    with pytest.raises(ParameterError, match=key.replace(".", r"\.")):
        load_autopilot(_write(tmp_path, text.replace(old, new, 1)))


def test_bad_design_file_is_named(tmp_path):
    text = _shipped().replace('file = "paper_l1.toml"', 'file = "missing.toml"')
    with pytest.raises(DesignError, match=r"missing\.toml"):
        load_autopilot(_write(tmp_path, text))


def test_an_error_in_a_design_file_of_ones_own_names_that_file_and_its_key(tmp_path):
    """It read 'pitch.k: missing' (which file?) and 'path: ... is a folder' (no designs.file)."""
    from pathlib import Path

    from l1hsv.autopilot.config import load_autopilot

    root = Path(__file__).resolve().parents[1]
    text = (root / "examples" / "autopilots" / "narrow_notch.toml").read_text()
    design = (root / "src" / "l1hsv" / "autopilot" / "data" / "paper_corrected_l1.toml")
    (tmp_path / "mine.toml").write_text("\n".join(
        ln for ln in design.read_text().splitlines() if not ln.startswith("k = ")))
    ap = tmp_path / "ap.toml"
    ap.write_text(text.replace('file = "package:paper_corrected_l1.toml"', 'file = "mine.toml"'))
    with pytest.raises(ParameterError, match=r"'mine.toml' \(.*mine.toml\): pitch.k: missing"
                       ) as exc:
        load_autopilot(ap)
    assert exc.value.field == "designs.file"
    ap.write_text(text.replace('file = "package:paper_corrected_l1.toml"',
                               f'file = "{tmp_path}"'))
    with pytest.raises(ParameterError, match="is a folder") as exc:
        load_autopilot(ap)
    assert exc.value.field == "designs.file"


def test_the_piecewise_law_on_designs_it_cannot_take_is_refused_at_load_naming_the_loop(
        tmp_path):
    from pathlib import Path

    from l1hsv.autopilot.config import load_autopilot

    root = Path(__file__).resolve().parents[1]
    text = (root / "examples" / "autopilots" / "narrow_notch.toml").read_text()
    ap = tmp_path / "ap.toml"
    ap.write_text(text + '\n[controller]\nlaw = "l1-piecewise"\nsample_time_s = 0.01\n')
    with pytest.raises(ParameterError, match="l1-piecewise law on the gamma loop") as exc:
        load_autopilot(ap)
    assert exc.value.field == "designs.gamma.predictor_gain"


def test_errors_in_ones_own_file_name_it_and_a_copy_is_told_how_to_name_its_designs(tmp_path):
    """A copy of a shipped autopilot names its design file bare ("paper_l1.toml"): read beside
    the copy, it is missing; the error now says how to name the package's own. Errors of
    values in one's own file named the key only ("servo.zeta: must be a number")."""
    from pathlib import Path

    from l1hsv.autopilot.config import load_autopilot
    from l1hsv.errors import ParameterError

    shipped = Path(__file__).resolve().parents[1] / "src" / "l1hsv" / "autopilot" / "data"
    copy = tmp_path / "mine.toml"
    copy.write_text((shipped / "paper_autopilot.toml").read_text())
    with pytest.raises(ParameterError, match=r'file = "package:paper_l1\.toml"') as exc:
        load_autopilot(copy)
    assert exc.value.field == "designs.file" and str(copy) in exc.value.message
    text = copy.read_text().replace('file = "paper_l1.toml"', 'file = "package:paper_l1.toml"')
    copy.write_text(text.replace("zeta = 0.7", 'zeta = "0.7"'))
    with pytest.raises(ParameterError, match="must be a number") as exc:
        load_autopilot(copy)
    assert exc.value.field == "servo.zeta" and f"(in {copy})" in exc.value.message
    copy.write_text(text)
    assert load_autopilot(copy).designs == load_autopilot("paper-l1").designs


def test_a_design_file_with_a_loop_the_cascade_has_not_is_refused(tmp_path):
    from pathlib import Path

    from l1hsv.autopilot.config import load_autopilot
    from l1hsv.errors import ParameterError

    shipped = Path(__file__).resolve().parents[1] / "src" / "l1hsv" / "autopilot" / "data"
    designs = (shipped / "paper_l1.toml").read_text()
    gamma = designs[designs.index("[gamma]"):designs.index("[velocity]")]
    (tmp_path / "d.toml").write_text(designs + "\n" + gamma.replace("[gamma", "[gamma2"))
    (tmp_path / "a.toml").write_text((shipped / "paper_autopilot.toml").read_text().replace(
        'file = "paper_l1.toml"', 'file = "d.toml"'))
    with pytest.raises(ParameterError, match="gamma2 that the cascade has no loop for") as exc:
        load_autopilot(tmp_path / "a.toml")
    assert exc.value.field == "designs.file"


def test_a_law_that_is_no_name_and_a_filter_no_double_holds_are_named(tmp_path):
    """law = ["l1"] had raised TypeError 'unhashable type'; a notch at 1e-300 rad/s (its
    square 0 in double precision) packed to nan and raised numpy's LinAlgError at the run."""
    from pathlib import Path

    shipped = Path(load_autopilot.__code__.co_filename).parent / "data" / "paper_corrected.toml"
    text = shipped.read_text().replace('file = "paper_corrected_l1.toml"',
                                       'file = "package:paper_corrected_l1.toml"')
    assert "frequency_rad_s = 730.0" in text
    for changed, key in ((text + '\n[controller]\nlaw = ["l1"]\n', "controller.law"),
                         (text.replace("frequency_rad_s = 730.0", "frequency_rad_s = 1e-300"),
                          "structural_filters.q")):
        f = tmp_path / "ap.toml"
        f.write_text(changed)
        with pytest.raises(ParameterError) as exc:
            load_autopilot(f)
        assert exc.value.field.startswith(key), exc.value


def test_provenance_says_something_and_is_kept(tmp_path):
    """A blank provenance was taken, the controller's as any value (42) and then dropped; a
    design file's misspelt provenance key, "paperclip", and an unknown key of its check table
    were taken and ignored."""
    import re
    from pathlib import Path

    from l1hsv.autopilot.l1_designs import load_check_assumptions, load_l1_designs
    from l1hsv.errors import DesignError

    data = Path(load_autopilot.__code__.co_filename).parent / "data"
    text = (data / "paper_corrected.toml").read_text().replace(
        'file = "paper_corrected_l1.toml"', 'file = "package:paper_corrected_l1.toml"')
    f = tmp_path / "ap.toml"
    f.write_text(text + '\n[controller]\nlaw = "l1"\nprovenance = "chosen: the paper\'s law"\n')
    assert load_autopilot(f).provenance["controller"] == "chosen: the paper's law"
    for bad, key in ((text + "\n[controller]\nprovenance = 42\n", "controller.provenance"),
                     (re.sub(r'provenance = "[^"]*"', 'provenance = "  "', text, count=1),
                      ".provenance")):
        f.write_text(bad)
        with pytest.raises(ParameterError) as exc:
            load_autopilot(f)
        assert exc.value.field.endswith(key), exc.value
    design = (data / "paper_l1.toml").read_text()
    for changed, key in (
            (design.replace("[pitch.provenance]", '[pitch.provenance]\nAmm = "paper"', 1),
             "pitch.provenance.Amm"),
            (re.sub(r'(\[pitch\.provenance\][^\[]*?\nAm = )"[^"]*"', r'\1"paperclip"', design,
                    count=1), "pitch.provenance.Am")):
        assert changed != design
        g = tmp_path / "d.toml"
        g.write_text(changed)
        with pytest.raises(DesignError) as exc:
            load_l1_designs(g)
        assert exc.value.field == key
    g.write_text(design.replace("[pitch.check]", "[pitch.check]\nfoo = 3", 1))
    with pytest.raises(DesignError) as exc:
        load_check_assumptions(g)
    assert exc.value.field == "pitch.check.foo"
