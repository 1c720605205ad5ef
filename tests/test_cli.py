"""The command-line contract of trim, linearize and the errors (other tools rely on it)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from l1hsv.cli import main


def _run(*args):
    return subprocess.run([sys.executable, "-m", "l1hsv.cli", *args], capture_output=True,
                          text=True, timeout=300)


def test_trim_json(capsys):
    assert main(["trim", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    for key in ("theta_deg", "delta_e_deg", "xi_m", "thrust_N", "actuator_moment_Nm",
                "residual_norm"):
        assert key in d
    assert isinstance(d["xi_m"], list) and len(d["xi_m"]) == 1
    assert d["theta_deg"] == pytest.approx(1.62, abs=0.05)


def test_trim_options(capsys):
    assert main(["trim", "--speed", "2500", "--altitude-m", "26000", "--gamma-deg", "1",
                 "--modes", "2", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert len(d["xi_m"]) == 2 and d["speed_m_s"] == 2500 and d["altitude_m"] == 26000


def test_the_trim_header_gives_the_point_as_asked(capsys):
    """gamma 29.999999 deg read "gamma = 30 deg" in the table's header."""
    assert main(["trim", "--gamma-deg", "29.999999", "--speed", "2380.0001"]) == 0
    head = capsys.readouterr().out.splitlines()[0]
    assert "gamma = 29.999999 deg" in head and "V = 2380.0001 m/s" in head


def test_linearize_json(capsys):
    assert main(["linearize", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    for key in ("states", "inputs", "A", "B", "eigenvalues", "modes", "subsystems",
                "paper_comparison"):
        assert key in d
    n = len(d["states"])
    assert len(d["A"]) == n and len(d["B"][0]) == 2 and len(d["eigenvalues"]) == n
    assert {"eigenvalue", "frequency_hz", "damping_ratio", "dominant_state"} <= set(d["modes"][0])
    assert d["eigenvalue_units"] == d["modes"][0]["eigenvalue_units"] == "1/s, [real, imaginary]"
    assert d["subsystems"]["rigid"]["eigenvalue_units"] == "1/s, [real, imaginary]"
    subs = d["subsystems"]
    assert subs["rigid"]["states"] == ["V", "gamma", "theta", "q"]
    assert subs["actuator"]["states"] == ["delta_e", "delta_e_dot"]
    assert subs["flexible"]["states"] == ["xi1", "xi1_dot"]
    assert all(len(e) == 2 for e in subs["rigid"]["eigenvalues"])
    assert any(r["name"] == "trim xi" for r in d["paper_comparison"])
    # away from the paper's trim point its numbers compare nothing: not shown
    assert main(["linearize", "--json", "--speed", "2500", "--altitude-m", "27000"]) == 0
    assert json.loads(capsys.readouterr().out)["paper_comparison"] is None
    assert main(["linearize", "--speed", "2500", "--altitude-m", "27000"]) == 0
    assert "Not compared with the paper: the paper's numbers are at its trim point" in \
        capsys.readouterr().out
    # nor with another number of modes (B[xi_dot, M_a] +2.1e-5 beside the paper's -1e-4 for 3)
    assert main(["linearize", "--json", "--modes", "3"]) == 0
    assert json.loads(capsys.readouterr().out)["paper_comparison"] is None
    assert main(["linearize", "--modes", "3"]) == 0
    assert "the paper's model has 1 mode, this one 3" in capsys.readouterr().out
    assert main(["trim"]) == 0
    assert len(next(ln.split() for ln in capsys.readouterr().out.splitlines()
                    if ln.startswith("theta_deg"))) == 3            # ours and the paper's
    assert main(["trim", "--modes", "3"]) == 0
    row = next(ln.split() for ln in capsys.readouterr().out.splitlines()
               if ln.startswith("theta_deg"))
    assert len(row) == 2                                           # ours alone


def test_readable_tables(capsys):
    assert main(["trim"]) == 0
    out = capsys.readouterr().out
    assert "paper" in out and "theta_deg" in out
    assert main(["linearize"]) == 0
    out = capsys.readouterr().out
    assert "Ours beside the paper's" in out
    # the model's multiple zero, split by the eigensolver into tiny roots, is shown as zero,
    # without a damping ratio; every other mode keeps its frequency and damping
    modes = out.split("Modes of the full system")[1].split("Subsystem blocks")[0]
    tiny = [row for row in modes.splitlines() if "zero within round-off)" in row]
    assert len(tiny) == 2 and all(" n/a " in row for row in tiny)
    assert "2 row(s) below" in modes and "1e-05 of the largest rigid-body eigenvalue" in modes
    assert "2.292" in modes and "0.01031" in modes            # the flexible mode as before
    # --json the same: those two flagged, no frequency or damping (it gave 4e-7 Hz, damping 1)
    assert main(["linearize", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["modes"]
    zero = [m for m in rows if m["zero_within_round_off"]]
    assert len(zero) == 2 and all(m["frequency_hz"] is None and m["damping_ratio"] is None
                                  for m in zero)
    flex = next(m for m in rows if m["dominant_state"] == "xi1")
    assert flex["frequency_hz"] == pytest.approx(2.292, abs=5e-4) and not flex[
        "zero_within_round_off"]


@pytest.mark.parametrize("modes", [1, 3, 8])
def test_a_slow_pole_stays_a_pole_whatever_the_mode_count(capsys, modes):
    """-0.00173 1/s at 2200 m/s, 75,000 ft, gamma -10 deg: shown as a pole with 1 mode, hidden
    as "zero within round-off" with 3 and 8 (the cut-off was relative to the largest eigenvalue,
    which each bending mode raises)."""
    assert main(["linearize", "--speed", "2200", "--altitude-ft", "75000", "--gamma-deg", "-10",
                 "--modes", str(modes)]) == 0
    table = capsys.readouterr().out.split("Modes of the full system")[1].split("Subsystem")[0]
    row = next(r for r in table.splitlines() if "-0.0017283" in r)
    assert "round-off" not in row and row.split()[-1] == "V", row


def test_python_dash_m_l1hsv_is_the_command_line():
    """``python -m l1hsv`` runs the same command line as the console script (it had said "No
    module named l1hsv.__main__")."""
    r = subprocess.run([sys.executable, "-m", "l1hsv", "trim", "--bogus"], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.strip() == "l1hsv: error: unrecognized arguments: --bogus"


@pytest.mark.parametrize("args,needle", [
    (["trim", "--speed", "-5"], "--speed"),
    (["trim", "--altitude-ft", "500000"], "altitude"),
    (["trim", "--modes", "12"], "--modes"),
    (["trim", "--bogus"], "unrecognized arguments"),
    (["linearize", "--speed", "abc"], "invalid float"),
    # an empty path is no file (it read "parameter file '.' is a folder")
    (["trim", "--params", ""], "--params: must name the parameter file, got ''"),
    (["design-check", "--file", ""], "--file: must name the L1 design file, got ''"),
])
def test_bad_options_exit_nonzero_with_one_line(args, needle):
    r = _run(*args)
    assert r.returncode != 0
    assert "Traceback" not in r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and needle in lines[0], r.stderr


@pytest.mark.parametrize("unbuffered", [False, True])
@pytest.mark.parametrize("json_out", [False, True])
def test_lost_output_is_an_error_not_a_silent_success(unbuffered, json_out):
    """The console entry point exits without the interpreter's teardown; output it cannot
    write (a full disk) still gives one line of error and exit 120, whether the write fails
    at the end (buffered) or inside the command's print (unbuffered: it had been a
    traceback)."""
    import os

    if not os.path.exists("/dev/full"):
        pytest.skip("no /dev/full here")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}
    if unbuffered:
        env["PYTHONUNBUFFERED"] = "1"
    with open("/dev/full", "w") as full:
        res = subprocess.run([sys.executable, "-m", "l1hsv", "trim",
                              *(["--json"] if json_out else [])], stdout=full,
                             stderr=subprocess.PIPE, text=True, env=env, timeout=300)
    assert res.returncode == 120
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "could not write the output" in lines[0], res.stderr


def test_version():
    import l1hsv

    r = _run("--version")
    assert r.returncode == 0 and r.stdout.strip() == f"l1hsv {l1hsv.__version__}"


def test_json_output_is_strict(capsys):
    """Every --json goes through one printer: non-finite numbers (numpy's too) become null."""
    import numpy as np

    from l1hsv.cli._common import print_json

    print_json({"a": float("inf"), "b": [np.float64("nan"), 1.5, {"c": -np.inf}], "d": (2, "x")})
    assert json.loads(capsys.readouterr().out) == {"a": None, "b": [None, 1.5, {"c": None}],
                                                   "d": [2, "x"]}


def test_calibrate_refuses_an_empty_write_path_before_fitting(capsys):
    assert main(["calibrate", "--write", ""]) == 2
    assert "--write: must name a file" in capsys.readouterr().err


def test_an_empty_scenario_path_is_named_as_such():
    from l1hsv.errors import ParameterError
    from l1hsv.scenarios import load_scenario

    with pytest.raises(ParameterError, match="scenario: must be a name"):
        load_scenario("")


def test_a_negative_value_in_scientific_notation_or_inf_is_the_options_value(capsys):
    """argparse took "-1e3" and "-inf" for options: "argument --altitude-m: expected one
    argument"."""
    assert main(["trim", "--altitude-m", "-1e3", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["altitude_m"] == -1000.0
    assert main(["trim", "--altitude-ft", "-inf"]) == 2
    assert "--altitude-ft: must be finite" in capsys.readouterr().err


@pytest.mark.parametrize("where", ["out", "scenario", "autopilot", "write", "campaign"])
def test_a_path_too_long_for_the_system_is_one_line_and_exit_2(tmp_path, where):
    """Path.exists() raises on a name longer than the system takes (Python 3.11): a
    traceback and exit 1, the code of a diverged run, had come from four places."""
    long = str(tmp_path / ("c" * 300))
    args = {"out": ["simulate", "speed-step", "--out", long],
            "scenario": ["simulate", long + ".toml", "--out", str(tmp_path / "o")],
            "autopilot": ["analyze", "--autopilot", long + ".toml"],
            "write": ["calibrate", "--write", long + ".toml"],
            "campaign": ["campaign", str(Path(__file__).parents[1] / "examples" / "campaigns"
                                         / "delay-margin.toml"), "--out", long]}[where]
    r = _run(*args)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "too long" in lines[0], r.stderr


def test_a_scenario_named_like_the_folders_own_files_is_refused(tmp_path):
    """A scenario named "report" had removed the report.md of the runs beside it (a stale
    file of its own stem), and reproduce then its report.nc."""
    f = tmp_path / "report.toml"
    f.write_text('name = "report"\nt_final_s = 60\n[start]\nspeed_m_s = 2380\n'
                 'altitude_ft = 85000\n[commands.speed]\ntype = "step"\nt_s = 50\n'
                 'to_m_s = 2390\n')
    r = _run("simulate", str(f), "--out", str(tmp_path / "o"), "--no-figures")
    assert r.returncode == 2 and "output folder's own files" in r.stderr, r.stderr
    assert str(f) in r.stderr and not (tmp_path / "o").exists()
