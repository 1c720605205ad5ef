"""``l1hsv simulate`` and ``l1hsv reproduce``: the command-line contract of issue 4."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from l1hsv.cli import main

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "scenarios"


def test_simulate_json(tmp_path, capsys):
    assert main(["simulate", "speed-step", "--t-final", "120", "--out", str(tmp_path),
                 "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    for key in ("name", "status", "settling_time_s", "overshoot_pct", "figure_files",
                "wall_time_s", "real_time_factor"):
        assert key in d
    assert d["status"] == "ok" and d["name"] == "speed-step"
    for f in d["figure_files"] + d["data_files"]:
        assert Path(f).stat().st_size > 1000
    assert {Path(f).suffix for f in d["figure_files"]} == {".png", ".pdf"}
    assert {Path(f).suffix for f in d["data_files"]} == {".nc", ".csv"}


def test_simulate_a_scenario_file(tmp_path, capsys):
    path = EXAMPLES / "altitude-step.toml"
    assert main(["simulate", str(path), "--t-final", "80", "--dt", "0.004", "--no-figures",
                 "--out", str(tmp_path), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["status"] == "ok" and d["figure_files"] == [] and d["dt_s"] == 0.004


def _figures(d):
    return [Path(f).name for f in d["figure_files"]]


def test_simulate_figures_are_the_same_with_and_without_the_worker(tmp_path, capsys,
                                                                   monkeypatch):
    args = ["simulate", "gamma-step", "--t-final", "60", "--dt", "0.004", "--json"]
    assert main([*args, "--out", str(tmp_path / "w")]) == 0
    with_worker = json.loads(capsys.readouterr().out)
    monkeypatch.setenv("L1HSV_FIGURE_WORKER", "0")
    assert main([*args, "--out", str(tmp_path / "m")]) == 0
    here = json.loads(capsys.readouterr().out)
    assert _figures(with_worker) == _figures(here) == ["gamma-step.png", "gamma-step.pdf"]
    for d in (with_worker, here):
        assert all(Path(f).stat().st_size > 1000 for f in d["figure_files"])


def test_simulate_draws_in_the_main_process_when_the_worker_dies(tmp_path, capsys,
                                                                  monkeypatch):
    from l1hsv._figure_worker import FigureWorker, worker_wanted
    from l1hsv.errors import WorkerError

    def dead(self):
        self._pending.pop(0)
        raise WorkerError("the figure worker process exited (-9) before drawing 'gamma-step'")

    monkeypatch.setattr(FigureWorker, "result", dead)
    assert main(["simulate", "gamma-step", "--t-final", "60", "--dt", "0.004", "--json",
                 "--out", str(tmp_path)]) == 0
    out = capsys.readouterr()
    d = json.loads(out.out)
    if worker_wanted():                         # a worker was used (Linux, two CPUs)
        assert "drawing its figures in the main process" in out.err
    assert _figures(d) == ["gamma-step.png", "gamma-step.pdf"]
    assert all(Path(f).is_file() for f in d["figure_files"])


def test_reproduce_links_each_scenarios_figures(tmp_path, capsys):
    assert main(["reproduce", "--t-final", "60", "--dt", "0.004", "--out", str(tmp_path),
                 "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    report = Path(d["report"]).read_text()
    for s in d["scenarios"]:
        assert _figures(s) == [f"{s['name']}.png", f"{s['name']}.pdf"]
        assert all(Path(f).stat().st_size > 1000 for f in s["figure_files"])
        assert f"{s['name']}.png" in report


def test_reproduce_json(tmp_path, capsys):
    assert main(["reproduce", "--t-final", "100", "--no-figures", "--out", str(tmp_path),
                 "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    names = [s["name"] for s in d["scenarios"]]
    assert names == ["gamma-step", "speed-step", "altitude-step"]
    for s in d["scenarios"]:
        for key in ("status", "settling_time_s", "overshoot_pct", "figure_files", "wall_time_s",
                    "real_time_factor"):
            assert key in s
    report = Path(d["report"]).read_text()
    assert "170" in report and "200" in report


def _run(*args):
    return subprocess.run([sys.executable, "-m", "l1hsv.cli", *args], capture_output=True,
                          text=True, timeout=300)


@pytest.mark.parametrize("args,needle", [
    (["simulate", "no-such-scenario"], "no-such-scenario"),
    (["simulate", "speed-step", "--dt", "-1"], "--dt"),
    (["simulate", "speed-step", "--t-final", "0"], "--t-final"),
    (["reproduce", "--autopilot", "/nonexistent.toml"], "autopilot"),
])
def test_bad_options(args, needle, tmp_path):
    r = _run(*args, "--out", str(tmp_path))
    assert r.returncode != 0
    assert "Traceback" not in r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and needle in lines[0], r.stderr
    assert not any(tmp_path.iterdir())      # nothing half-written
