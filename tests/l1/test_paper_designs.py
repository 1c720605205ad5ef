"""The paper's four loop designs, the loader, the design-check CLI and the library boundary."""

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import l1hsv.cli
from l1hsv.autopilot.l1_designs import load_l1_designs, paper_l1_designs
from l1hsv.errors import DesignError
from l1hsv.l1 import design_check

SRC = Path(__file__).resolve().parents[2] / "src" / "l1hsv"


def test_paper_designs_exact_values():
    d = paper_l1_designs()
    assert set(d) == {"pitch", "gamma", "velocity", "altitude"}
    p = d["pitch"]
    assert np.array_equal(p.Am, [[0, 1], [-400, -40]]) and np.array_equal(p.b, [0, -11])
    assert p.gamma_theta == p.gamma_sigma == p.gamma_omega == 30000 and p.k == 20
    assert p.D.num == (1.0,) and p.D.den == (1.0, 0.0)
    assert p.k_g == pytest.approx(-400 / 11, rel=1e-14)
    g = d["gamma"]
    assert g.Am[0, 0] == -0.06 and g.b[0] == 0.06 and g.k == 1 and g.D.num == (0.12,)
    assert g.gamma_theta == 5000
    v = d["velocity"]
    assert v.Am[0, 0] == -0.02 and v.k == 20 and v.D.den == (1.0, 0.0) and v.gamma_omega == 1000
    h = d["altitude"]
    assert h.Am[0, 0] == -0.025 and h.k == 10 and h.D.num == (0.1,) and h.gamma_sigma == 2000
    for design in d.values():
        assert all(design.provenance[key].startswith(("paper", "chosen:"))
                   for key in ("Am", "theta_bound", "sigma_bound", "omega_l", "c"))


def test_design_check_predicts_C0_warnings():
    d = paper_l1_designs()
    checks = {name: design_check(design) for name, design in d.items()}
    assert checks["gamma"].C0 == pytest.approx(0.5)
    assert checks["altitude"].C0 == pytest.approx(10 / 11)
    assert any("C(0)" in w for w in checks["gamma"].warnings)
    assert any("C(0)" in w for w in checks["altitude"].warnings)
    assert not any("C(0)" in w for w in checks["pitch"].warnings + checks["velocity"].warnings)
    assert checks["pitch"].time_delay_margin_s == pytest.approx(np.pi / 40)
    assert checks["altitude"].time_delay_margin_s == pytest.approx(
        (np.pi - np.arctan(np.sqrt(0.99) / 0.1)) / np.sqrt(0.99), rel=1e-9)
    assert checks["gamma"].time_delay_margin_s == float("inf")
    for c in checks.values():
        assert c.lambda_condition["satisfied"]


def test_the_l1_condition_must_hold_over_the_whole_omega_set(tmp_path, capsys):
    """The pitch loop with theta bound 2.5: lambda 0.853 at omega = 1 but 1.013 at omega_l =
    0.5. It had read satisfied (omega = 1 only), --strict exited 0 and the bounds of (7) were
    given; the admissible bound was 2.93 (omega = 1) where the set allows 2.47."""
    import dataclasses

    pitch = paper_l1_designs()["pitch"]
    ok = design_check(pitch, L2=1.0, r_max=0.1)
    lam = ok.lambda_condition
    assert lam["satisfied"] and lam["omega_worst"] == 0.5 and lam["omega_points"] == 17
    assert lam["value_worst"] == pytest.approx(0.40505, rel=1e-4) and lam["value"] < 0.35
    assert ok.theta_bound_admissible == pytest.approx(1.0 / lam["value_worst"], rel=1e-12)
    bad = design_check(dataclasses.replace(pitch, theta_bound=2.5), L2=1.0, r_max=0.1)
    lam = bad.lambda_condition
    assert lam["value"] < 1.0 < lam["value_worst"] and not lam["satisfied"]
    assert bad.bounds is None and bad.theta_bound_admissible < 2.5
    assert any("fails at omega = 0.5" in w for w in bad.warnings)
    text = (SRC / "autopilot" / "data" / "paper_l1.toml").read_text()
    f = tmp_path / "wide.toml"
    f.write_text(text.replace("theta_bound = 1.0", "theta_bound = 2.5", 1))
    assert l1hsv.cli.main(["design-check", "--strict", "--loop", "pitch", "--file", str(f)]) == 1
    assert "L1 condition fails at omega = 0.5" in capsys.readouterr().out


def _write(tmp_path, text):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    return path


def _paper_text():
    return (SRC / "autopilot" / "data" / "paper_l1.toml").read_text()


def test_loader_names_the_bad_key(tmp_path):
    text = _paper_text().replace("k = 20.0", 'k = "twenty"', 1)
    with pytest.raises(DesignError) as info:
        load_l1_designs(_write(tmp_path, text))
    assert info.value.field == "pitch.k"
    text = _paper_text().replace("omega_l = 0.5", "omega_l = -0.5", 1)
    with pytest.raises(DesignError) as info:
        load_l1_designs(_write(tmp_path, text))
    assert info.value.field == "pitch.omega_l/omega_h"      # the file's keys
    text = _paper_text().replace('theta_bound = "chosen', 'theta_bound = "guess', 1)
    with pytest.raises(DesignError) as info:
        load_l1_designs(_write(tmp_path, text))
    assert info.value.field == "pitch.provenance.theta_bound"
    with pytest.raises(DesignError, match="path"):
        load_l1_designs(tmp_path / "missing.toml")


def _main(monkeypatch, argv):
    # the dispatcher imports every registered module; on this branch only ours exists
    monkeypatch.setattr(l1hsv.cli, "COMMANDS", {"design-check": "l1hsv.cli.design_check"})
    return l1hsv.cli.main(argv)


def test_cli_json(monkeypatch, capsys):
    assert _main(monkeypatch, ["design-check", "--json"]) == 0
    def refuse(name):                   # Python reads Infinity/NaN; other readers do not
        raise AssertionError(f"{name} in the JSON output")

    data = json.loads(capsys.readouterr().out, parse_constant=refuse)
    assert [d["name"] for d in data] == ["pitch", "gamma", "velocity", "altitude"]
    assert data[1]["time_delay_margin_s"] is None         # inf: no phase crossover (above)
    for d in data:
        for key in ("Am", "b", "P", "k_g", "C0", "G_l1_norm", "lambda_condition",
                    "time_delay_margin_s", "warnings"):
            assert key in d
        assert {"value", "theta_bound_L1"} <= set(d["lambda_condition"])


def test_cli_table_and_single_loop(monkeypatch, capsys):
    assert _main(monkeypatch, ["design-check", "--loop", "gamma"]) == 0
    out = capsys.readouterr().out
    assert "gamma" in out and "warning [gamma]: C(0)" in out
    # lambda at omega = 1 and the worst over the set, at omega_l = 0.5: 0.5 and 2/3
    header, _, row = out.splitlines()[:3]
    assert "lam worst" in header and row.split()[5:7] == ["0.5", "0.666667"]


def test_cli_bad_option_one_line(monkeypatch, capsys):
    assert _main(monkeypatch, ["design-check", "--loop", "yaw"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert "loop 'yaw' is not in the design file: its loops are pitch, gamma" in err


def test_a_file_of_ones_own_names_its_loops_and_the_json_has_one_shape(monkeypatch, capsys,
                                                                       tmp_path):
    """--loop offered the paper's four names only (a file's loop "roll" could be checked with
    all alone); --loop all on a one-loop file printed an object, not the array it prints for
    several; an error of a loop's check table did not name the file."""
    text = _paper_text()
    one = _write(tmp_path, text[:text.index("[gamma]")].replace("[pitch", "[roll"))
    assert _main(monkeypatch, ["design-check", "--file", str(one), "--loop", "roll",
                               "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["name"] == "roll"
    assert _main(monkeypatch, ["design-check", "--file", str(one), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert isinstance(data, list) and [d["name"] for d in data] == ["roll"]
    bad = _write(tmp_path, text.replace("L2 = 1.0\nr_max = 0.0524", "L2 = -1.0\nr_max = 0.0524"))
    assert _main(monkeypatch, ["design-check", "--file", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"--file {bad}: pitch: its checks failed" in err


def test_cli_bad_file_one_line(monkeypatch, capsys, tmp_path):
    path = _write(tmp_path, _paper_text().replace("k = 20.0", "k = -20.0", 1))
    assert _main(monkeypatch, ["design-check", "--file", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "pitch.k" in err


@pytest.mark.parametrize("k", ["1e12", "1e30"])
def test_a_design_too_stiff_for_the_l1_norm_is_refused_at_once(monkeypatch, capsys, tmp_path, k):
    """A filter gain k = 1e12 once ran for hours in compiled code that no signal stops; 1e30
    overflowed the step count (a TypingError from numba). Both are refused before any step."""
    path = _write(tmp_path, _paper_text().replace("k = 20.0", f"k = {k}", 1))
    assert _main(monkeypatch, ["design-check", "--file", str(path), "--loop", "pitch"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "pitch:" in err and "too stiff" in err


def test_a_file_of_another_kind_is_named_with_what_is_expected(monkeypatch, capsys):
    scenario = SRC.parent.parent / "examples" / "scenarios" / "speed-step.toml"
    assert _main(monkeypatch, ["design-check", "--file", str(scenario)]) == 2
    err = capsys.readouterr().err
    assert f"--file {scenario}: " in err and "an L1 design file" in err


@pytest.mark.parametrize("old, new, key", [
    ("D_num = [1.0]", "D_num = [1.0, 0.0]", "pitch.D_num/D_den"),       # not strictly proper
    ("omega_l = 0.5", "omega_l = 5.0", "pitch.omega_l/omega_h"),        # omega_l > omega_h
])
def test_a_bad_design_names_the_file_keys(monkeypatch, capsys, tmp_path, old, new, key):
    path = _write(tmp_path, _paper_text().replace(old, new, 1))
    assert _main(monkeypatch, ["design-check", "--file", str(path)]) == 2
    assert f"error: --file {path}: {key}:" in capsys.readouterr().err
    assert _main(monkeypatch, ["design-check", "--file", str(tmp_path / "none.toml")]) == 2
    assert "error: --file:" in capsys.readouterr().err


def test_l1_imports_nothing_from_vehicle():
    pattern = re.compile(r"^\s*(from|import)\s+l1hsv\.vehicle", re.MULTILINE)
    for path in (SRC / "l1").rglob("*.py"):
        assert not pattern.search(path.read_text()), path
    code = ("import sys, l1hsv.l1, l1hsv.l1.sim, l1hsv.l1.analysis; "
            "print(any(m.startswith('l1hsv.vehicle') for m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_cli_strict_exits_1_when_a_loop_fails_its_condition(monkeypatch, capsys, tmp_path):
    """The pitch loop's theta bound raised from 1 to 50: ||G||_L1 L = 17 >= 1, reported either
    way; only --strict makes it the exit code (a script or CI can then act on it)."""
    path = _write(tmp_path, _paper_text().replace("theta_bound = 1.0", "theta_bound = 50.0", 1))
    assert _main(monkeypatch, ["design-check", "--file", str(path)]) == 0
    assert _main(monkeypatch, ["design-check", "--file", str(path), "--strict"]) == 1
    assert _main(monkeypatch, ["design-check", "--file", str(path), "--strict", "--json"]) == 1
    assert _main(monkeypatch, ["design-check", "--strict"]) == 0       # the paper's: all hold
