"""``l1hsv simulate`` and ``l1hsv reproduce``: the command-line contract."""

import json
import subprocess
import sys
from itertools import pairwise
from pathlib import Path

import pytest

from l1hsv.cli import main

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "scenarios"


def test_simulate_json(tmp_path, capsys):
    assert main(["simulate", "speed-step", "--t-final", "120", "--out", str(tmp_path),
                 "--csv", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    for key in ("name", "status", "settling_time_s", "overshoot_pct", "figure_files",
                "wall_time_s", "real_time_factor"):
        assert key in d
    assert d["status"] == "ok" and d["name"] == "speed-step"
    for f in d["figure_files"] + d["data_files"]:
        assert Path(f).stat().st_size > 1000
    assert {Path(f).suffix for f in d["figure_files"]} == {".png", ".pdf"}
    assert {Path(f).suffix for f in d["data_files"]} == {".nc", ".csv"}
    # wall_time_s is the compiled loop's, as the file's attribute gives it; the call's beside it
    import xarray as xr

    nc = next(f for f in d["data_files"] if f.endswith(".nc"))
    with xr.open_dataset(nc) as ds:
        assert d["wall_time_s"] == ds.attrs["wall_time_s"]
        assert d["real_time_factor"] == ds.attrs["t_simulated_s"] / d["wall_time_s"]
    assert d["call_time_s"] > d["wall_time_s"] > 0


def test_simulate_a_scenario_file(tmp_path, capsys):
    path = EXAMPLES / "altitude-step.toml"
    assert main(["simulate", str(path), "--t-final", "80", "--dt", "0.004", "--no-figures",
                 "--out", str(tmp_path), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["figure_files"] == [] and d["dt_s"] == 0.004
    # at 4 ms the step check marks the run (the speed loop's omega projection at its bound)
    assert d["status"] == "stiff" and d["t_stiff_s"] > 50.0 and d["t_fail_s"] is None


def test_a_note_on_an_ok_run_is_printed_under_its_line(tmp_path, capsys):
    """A 3 deg flight-path step is flown limited to an autopilot's 1 deg: the run is ok, and
    the note was only in the files and the JSON, so the terminal read as a clean 3 deg step."""
    f = tmp_path / "g3.toml"
    f.write_text(LATE_STEP.replace('"late-step"', '"g3"').replace("t_final_s = 100",
                                                                  "t_final_s = 10")
                 .replace("[commands.speed]", '[commands.gamma]')
                 .replace("t_s = 120", "t_s = 5").replace("to_m_s = 2400", "to_deg = 3"))
    ap = tmp_path / "limited.toml"
    ap.write_text((EXAMPLES.parent / "autopilots" / "narrow_notch.toml").read_text()
                  .replace("gamma_cmd_max_deg = 10.0", "gamma_cmd_max_deg = 1.0"))
    assert main(["simulate", str(f), "--autopilot", str(ap), "--atmosphere", "frozen",
                 "--no-figures", "--out", str(tmp_path / "o")]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].split()[:2] == ["g3", "ok"]
    assert "flown limited to +-1 deg" in out[1]
    # a plain ok run prints its line alone
    assert main(["simulate", "speed-step", "--t-final", "5", "--no-figures", "--out",
                 str(tmp_path / "p")]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].split()[:2] == ["speed-step", "ok"] and out[1].startswith("  wrote ")


def test_a_command_outside_the_envelope_names_its_scenario_file(tmp_path, capsys):
    """Refused at the run (the envelope is the vehicle's), it was the one scenario error that
    did not say which file (docs/scenarios.md: errors in a scenario file name the file)."""
    f = tmp_path / "fast.toml"
    f.write_text(LATE_STEP.replace("t_s = 120", "t_s = 10").replace("2400", "7000"))
    assert main(["simulate", str(f), "--no-figures", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "commands.speed: asks for 7000 m/s" in err and f"(in {f})" in err
    assert not (tmp_path / "o").exists()


LATE_STEP = """name = "late-step"
t_final_s = 100
[start]
speed_m_s = 2380
altitude_ft = 85000
[commands.speed]
type = "step"
t_s = 120
to_m_s = 2400
"""


def test_a_run_longer_than_its_file_is_measured_as_flown(tmp_path, capsys):
    """--t-final beyond the file's t_final_s flies the step at 120 s (the commands go on as
    the file defines them); its metrics and event time were those of the file's 100 s, which
    has no step: "no command change inside the run". The Python API the same."""
    from l1hsv.metrics import scenario_metrics
    from l1hsv.scenarios import load_scenario
    from l1hsv.sim.simulate import simulate

    path = tmp_path / "late.toml"
    path.write_text(LATE_STEP)
    assert main(["simulate", str(path), "--t-final", "400", "--autopilot", "paper-corrected",
                 "--no-figures", "--out", str(tmp_path / "out"), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["t_event_s"] == 120.0 and d["reaches_command"] is True
    assert 140.0 < d["settling_time_s"] < 160.0               # measured 150 s after the step
    sc = load_scenario(path)
    m = scenario_metrics(simulate(scenario=sc, autopilot="paper-corrected", t_final=400.0), sc)
    assert m["settling_time_to_command_s"] == pytest.approx(d["settling_time_s"], rel=1e-12)


def _figures(d):
    return [Path(f).name for f in d["figure_files"]]


def test_reproduce_links_each_runs_figures_and_draws_each_before_the_next_runs(tmp_path,
                                                                              capsys):
    assert main(["reproduce", "--t-final", "60", "--dt", "0.003", "--out", str(tmp_path),
                 "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    report = Path(d["report"]).read_text()
    for s in d["scenarios"]:
        assert _figures(s) == [f"{s['stem']}.png", f"{s['stem']}.pdf"]
        assert all(Path(f).stat().st_size > 1000 for f in s["figure_files"])
        assert f"{s['stem']}.png" in report
    t = {p.name: p.stat().st_mtime_ns for p in tmp_path.iterdir()}
    rows = d["scenarios"]
    for a, b in pairwise(rows):
        assert t[f"{a['stem']}.pdf"] <= t[f"{b['stem']}.nc"]


def test_reproduce_json(tmp_path, capsys):
    assert main(["reproduce", "--t-final", "100", "--no-figures", "--out", str(tmp_path),
                 "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    runs = [(s["autopilot"], s["name"], s["atmosphere"]) for s in d["scenarios"]]
    # both autopilots side by side, the corrected one first, its flight-path step frozen
    assert runs == [("paper-corrected", "gamma-step", "frozen"),
                    ("paper-corrected", "speed-step", "us76"),
                    ("paper-corrected", "altitude-step", "us76"),
                    ("paper-printed", "gamma-step", "us76"),
                    ("paper-printed", "speed-step", "us76"),
                    ("paper-printed", "altitude-step", "us76")]
    for s in d["scenarios"]:
        for key in ("status", "settling_time_s", "overshoot_pct", "figure_files", "wall_time_s",
                    "real_time_factor", "law"):
            assert key in s
    report = Path(d["report"]).read_text()
    assert "170" in report and "200" in report
    assert report.count(", run 100 s") == 6 and ", run 400 s" not in report   # --t-final
    assert "paper-corrected: gamma-step (frozen atmosphere)" in report


def test_reproduce_one_autopilot(tmp_path, capsys):
    assert main(["reproduce", "--autopilot", "mrac", "--t-final", "20", "--no-figures",
                 "--out", str(tmp_path), "--json"]) in (0, 1)
    d = json.loads(capsys.readouterr().out)
    assert [s["autopilot"] for s in d["scenarios"]] == ["mrac"] * 3
    assert [s["stem"] for s in d["scenarios"]] == [
        "mrac-gamma-step", "mrac-speed-step", "mrac-altitude-step"]


def test_a_step_too_long_at_the_start_names_the_run_and_the_state(tmp_path, capsys):
    """reproduce --dt 0.0035 said "too long for the fastest mode of this closed loop (730.2
    rad/s ...)": of which of its six runs, and which mode, it did not say (paper-corrected's
    structural filter, on the flight-path step)."""
    assert main(["reproduce", "--dt", "0.0035", "--t-final", "5", "--no-figures", "--out",
                 str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and not (tmp_path / "o").exists()
    assert "--dt: paper-corrected on gamma-step: 0.0035 s is too long" in err
    assert "(730.2 rad/s, dominated by filter_q_" in err


def test_reproduce_with_a_file_named_like_a_shipped_autopilot(tmp_path, capsys):
    """A file paper-corrected.toml of one's own was labelled, and its flight-path step flown
    in the frozen air, as the shipped paper-corrected (its files would replace the shipped
    one's in a shared folder)."""
    f = tmp_path / "paper-corrected.toml"
    f.write_text((EXAMPLES.parent / "autopilots" / "narrow_notch.toml").read_text())
    assert main(["reproduce", "--autopilot", str(f), "--t-final", "20", "--no-figures",
                 "--out", str(tmp_path / "o"), "--json"]) in (0, 1)
    d = json.loads(capsys.readouterr().out)
    assert [s["stem"] for s in d["scenarios"]] == [
        "paper-corrected-file-gamma-step", "paper-corrected-file-speed-step",
        "paper-corrected-file-altitude-step"]
    assert {s["atmosphere"] for s in d["scenarios"]} == {"us76"}


def _run(*args):
    return subprocess.run([sys.executable, "-m", "l1hsv.cli", *args], capture_output=True,
                          text=True, timeout=300)


@pytest.mark.parametrize("args,needle", [
    (["simulate", "no-such-scenario"], "no-such-scenario"),
    (["simulate", "speed-step", "--dt", "-1"], "--dt"),
    (["simulate", "speed-step", "--t-final", "0"], "--t-final"),
    (["reproduce", "--autopilot", "/nonexistent.toml"], "autopilot"),
    # the option, not the Python keyword (it read "error: autopilot: 'bogus' ...")
    (["simulate", "speed-step", "--autopilot", "bogus"], "error: --autopilot: 'bogus'"),
])
def test_bad_options(args, needle, tmp_path):
    r = _run(*args, "--out", str(tmp_path))
    assert r.returncode != 0
    assert "Traceback" not in r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and needle in lines[0], r.stderr
    assert not any(tmp_path.iterdir())      # nothing half-written


@pytest.mark.parametrize("name", ["../../escaped", "sub/dir", "a:b", ".hidden", " padded",
                                  "x" * 121, "tab\there"])
def test_a_scenario_name_that_cannot_name_files_is_refused_before_anything_runs(name, tmp_path,
                                                                               capsys):
    """The run's files are named after its scenario: a name that would write outside the
    output folder, into a subfolder, a hidden file or past the file-name limit is refused
    with its key, and nothing is written anywhere."""
    text = (EXAMPLES / "gamma-step.toml").read_text().replace('name = "gamma-step"',
                                                              f"name = {json.dumps(name)}")
    path = tmp_path / "in" / "sc.toml"
    path.parent.mkdir()
    path.write_text(text)
    out = tmp_path / "deep" / "out"
    assert main(["simulate", str(path), "--t-final", "5", "--no-figures", "--out",
                 str(out)]) == 2
    assert "error: name: names the output files" in capsys.readouterr().err
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == \
        [Path("in"), Path("in/sc.toml")]


def test_a_scenario_name_with_spaces_and_letters_beyond_ascii_names_its_files(tmp_path,
                                                                             capsys):
    text = (EXAMPLES / "gamma-step.toml").read_text().replace('name = "gamma-step"',
                                                              'name = "Manöver 2 (kurz)"')
    path = tmp_path / "sc.toml"
    path.write_text(text)
    assert main(["simulate", str(path), "--t-final", "5", "--no-figures", "--out",
                 str(tmp_path / "out"), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert [Path(f).name for f in d["data_files"]] == ["Manöver 2 (kurz).nc"]
    assert (tmp_path / "out" / "Manöver 2 (kurz).nc").is_file()


@pytest.mark.parametrize("args, option", [
    (["--t-final", "1e-3"], "--t-final"),          # simulate's t_final check, named as the option
    (["--max-steps", "-5"], "--max-steps"),
    (["--max-steps", "10"], "gamma-step: t_final_s"),   # too long for the limit: its length
    (["--max-steps", "10", "--t-final", "100"], "--t-final"),   # the length the option gave
])
def test_a_refused_option_is_named_as_the_option(tmp_path, capsys, args, option):
    out = tmp_path / "out"
    assert main(["simulate", "gamma-step", "--no-figures", "--out", str(out), *args]) == 2
    err = capsys.readouterr().err
    assert f"error: {option}:" in err and err.count("\n") == 1
    assert not out.exists()


@pytest.mark.parametrize("line, edited, needles", [
    # t_final_s = 1e6 in the file was blamed on --t-final, an option never given
    ("t_final_s = 400\n", "t_final_s = 1e6\n", ["error: gamma-step: t_final_s:"]),
    # a start the trim refuses had no key in the message
    ("speed_m_s = 2380\n", "speed_m_s = 500\n",
     ["error: start of scenario 'gamma-step': trim at V = 500 m/s",
      "speed must be in [1794.0, 2989.9] m/s"])])
def test_a_scenario_files_refused_value_is_named_as_its_key(tmp_path, capsys, line, edited,
                                                              needles):
    text = (EXAMPLES / "gamma-step.toml").read_text()
    assert line in text
    path = tmp_path / "edited.toml"
    path.write_text(text.replace(line, edited))
    assert main(["simulate", str(path), "--no-figures", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert all(n in err for n in needles) and "--t-final" not in err, err
    assert err.count("\n") == 1 and not (tmp_path / "o").exists()


def test_a_run_that_diverged_before_its_command_changed_says_so(tmp_path, capsys):
    """MRAC diverges at 2.65 s of the gamma step (its step at 50 s): the line said "no command
    change inside the run"."""
    assert main(["simulate", "gamma-step", "--autopilot", "mrac", "--t-final", "60",
                 "--no-figures", "--out", str(tmp_path)]) == 1          # diverged
    out = capsys.readouterr().out
    assert "diverged before the command changed at 50 s" in out, out
    assert "no command change" not in out


def test_a_loop_unstable_at_any_step_is_not_blamed_on_its_step(tmp_path, capsys):
    """A run that diverges after the step check marked it is flown again at half the step.
    That run merely diverging later (a growing mode of the loop does at any step) counted as
    surviving: a servo of 40 rad/s, unstable in analyze (+10.2 +- 36.4j), was blamed on --dt
    0.002 and then on each step advised in turn. It must not diverge at all to acquit the
    loop. The step's own failure is still found (the flight-path step at 4 ms in the frozen
    atmosphere: diverges at 56.9 s, flies at 2 ms)."""
    shipped = Path(__file__).resolve().parents[1] / "src" / "l1hsv" / "autopilot" / "data"
    text = (shipped / "paper_corrected.toml").read_text()
    text = text.replace('file = "paper_corrected_l1.toml"',
                        'file = "package:paper_corrected_l1.toml"')
    text = text.replace("omega_rad_s = 100.0", "omega_rad_s = 40.0")
    slow = tmp_path / "slow_servo.toml"
    slow.write_text(text)
    assert main(["simulate", "gamma-step", "--autopilot", str(slow), "--t-final", "40",
                 "--atmosphere", "frozen", "--no-figures", "--out", str(tmp_path / "a"),
                 "--json"]) == 1
    d = json.loads(capsys.readouterr().out)
    assert d["status"] == "diverged" and d["survives_at_dt_checked"] is False
    assert "diverges as well: most likely the closed loop itself" in d["message"]
    import xarray as xr

    # the file says what the command line found (it had kept "a run at a shorter step
    # tells", the question the second run answered)
    with xr.open_dataset(tmp_path / "a" / "gamma-step.nc") as ds:
        assert ds.attrs["message"] == d["message"]
    assert main(["simulate", "gamma-step", "--atmosphere", "frozen", "--dt", "0.004",
                 "--t-final", "100", "--no-figures", "--out", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err
    assert "--dt: 0.004 s is too long for this closed loop" in err and "at --dt 0.002" in err
    with xr.open_dataset(tmp_path / "b" / "gamma-step.nc") as ds:
        assert ds.attrs["message"].endswith("; at dt = 0.002 s the whole run completes: the "
                                            "step, not the loop, diverged")


def test_the_shorter_step_is_checked_over_the_whole_run(tmp_path, capsys):
    """A 10 deg flight-path step diverges at 84.7 s; flown again at 1 ms only to 1.2 times that
    plus 10 s, it survived, and --dt 0.001 was advised: at 1 ms it diverges at 134 s, and the
    next advice was 0.0005. The whole run is flown again: the loop's own failure (exit 1)."""
    f = tmp_path / "g10.toml"
    f.write_text('name = "g10"\nt_final_s = 200\n[start]\nspeed_m_s = 2380\n'
                 'altitude_ft = 85000\n[commands.gamma]\ntype = "step"\nt_s = 50\nto_deg = 10\n')
    assert main(["simulate", str(f), "--no-figures", "--out", str(tmp_path / "o"),
                 "--json"]) == 1
    d = json.loads(capsys.readouterr().out)
    assert d["status"] == "diverged" and d["t_fail_s"] == pytest.approx(84.7, abs=0.1)
    assert d["survives_at_dt_checked"] is False and d["dt_checked_s"] == 0.001
    # a --max-steps the run itself met (100,000 steps at 2 ms) is scaled for the recheck's
    # twice as many (it was refused with an error about a run the user never asked for)
    assert main(["simulate", str(f), "--no-figures", "--out", str(tmp_path / "p"), "--json",
                 "--max-steps", "150000"]) == 1
    assert json.loads(capsys.readouterr().out)["survives_at_dt_checked"] is False


def test_a_stiff_runs_note_is_printed_once(tmp_path, capsys):
    """The metrics' reason starts with the run's status and message, which the line under
    the run gives already: the stiff note had been printed twice."""
    assert main(["simulate", "gamma-step", "--t-final", "60", "--out", str(tmp_path),
                 "--no-figures"]) == 0
    out = capsys.readouterr().out
    assert out.count("the adaptive laws reached a rate") == 1, out
    assert "gamma is still moving" in out


def test_a_file_the_run_would_not_replace_is_refused_before_the_run(tmp_path, capsys):
    """A user's report.md (or a file named as a run's): refused at the end, after the whole
    run had been flown and its results printed; now before anything is flown."""
    (tmp_path / "speed-step.nc").write_text("mine")
    assert main(["simulate", "speed-step", "--out", str(tmp_path), "--no-figures"]) == 2
    cap = capsys.readouterr()
    assert cap.out == "" and "not a file of an earlier l1hsv run" in cap.err
    assert (tmp_path / "speed-step.nc").read_text() == "mine"
    (tmp_path / "r").mkdir()
    (tmp_path / "r" / "report.md").write_text("notes")
    assert main(["reproduce", "--out", str(tmp_path / "r"), "--no-figures",
                 "--t-final", "55"]) == 2
    cap = capsys.readouterr()
    assert cap.out == "" and "not a file of an earlier l1hsv run" in cap.err
    assert (tmp_path / "r" / "report.md").read_text() == "notes"
