"""``l1hsv simulate`` and ``l1hsv reproduce``: the command-line contract of issue 4."""

import json
import os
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


def _two_cpus():
    try:
        return len(os.sched_getaffinity(0)) >= 2
    except AttributeError:
        return False


def _cli(*args, env):
    return subprocess.run([sys.executable, "-m", "l1hsv.cli", *args], capture_output=True,
                          text=True, timeout=300, env={**os.environ, **env})


@pytest.mark.skipif(not (sys.platform.startswith("linux") and _two_cpus()),
                    reason="the CLI uses its figure worker on Linux with two CPUs")
def test_the_cli_process_draws_in_its_worker_the_same_files(tmp_path):
    args = ["simulate", "gamma-step", "--t-final", "60", "--dt", "0.004", "--json"]
    runs = {}
    for name, env in (("worker", {}), ("main", {"L1HSV_FIGURE_WORKER": "0"})):
        r = _cli(*args, "--out", str(tmp_path / name), env=env)
        assert r.returncode == 0, r.stderr
        runs[name] = json.loads(r.stdout)
    assert runs["worker"]["figure_worker"] is True and runs["main"]["figure_worker"] is False
    assert _figures(runs["worker"]) == _figures(runs["main"]) == ["gamma-step.png",
                                                                  "gamma-step.pdf"]
    png = [Path(runs[n]["figure_files"][0]).read_bytes() for n in ("worker", "main")]
    assert png[0] == png[1]
    drop = ("wall_time_s", "engine_time_s", "real_time_factor", "figure_files", "data_files",
            "figure_worker")
    assert ({k: v for k, v in runs["worker"].items() if k not in drop}
            == {k: v for k, v in runs["main"].items() if k not in drop})


@pytest.fixture
def forced_worker(monkeypatch):
    """Let the in-process CLI use a worker (pytest's process has numpy's thread, so it would
    not), and return the workers it starts."""
    import l1hsv._figure_worker as fw

    started = []
    start = fw.FigureWorker.start.__func__

    def start_and_keep(cls, *a, **k):
        w = start(cls, *a, **{**k, "check": False})
        started.append(w)
        return w

    monkeypatch.setattr(fw.FigureWorker, "start", classmethod(start_and_keep))
    return started


def _no_temporaries(folder):
    return not [p for p in Path(folder).iterdir() if p.name.startswith(".")]


def _kill_before_each_job(monkeypatch):
    import l1hsv._figure_worker as fw

    submit = fw.FigureWorker.submit

    def die_first(self, *a):
        self._process.kill()
        self._process.join()
        return submit(self, *a)

    monkeypatch.setattr(fw.FigureWorker, "submit", die_first)


def test_the_cli_draws_here_when_its_worker_died_before_the_job(tmp_path, capsys,
                                                                forced_worker, monkeypatch):
    _kill_before_each_job(monkeypatch)
    assert main(["simulate", "gamma-step", "--t-final", "60", "--dt", "0.004", "--json",
                 "--out", str(tmp_path)]) == 0
    out = capsys.readouterr()
    d = json.loads(out.out)
    assert forced_worker and "drawing its figures in the main process" in out.err
    assert d["figure_worker"] is False
    assert _figures(d) == ["gamma-step.png", "gamma-step.pdf"]
    assert all(Path(f).stat().st_size > 1000 for f in d["figure_files"] + d["data_files"])
    assert _no_temporaries(tmp_path)


def test_the_cli_draws_here_when_its_worker_dies_with_the_job(tmp_path, capsys, forced_worker,
                                                              monkeypatch):
    import l1hsv._figure_worker as fw

    submit = fw.FigureWorker.submit

    def die_after_a_partial_write(self, data, out_dir, stem):
        submit(self, data, out_dir, stem)
        self._process.kill()
        self._process.join()
        # what a worker killed inside atomic_write leaves (plots -> _io.atomic_write names)
        (Path(out_dir) / f".{stem}.png.x1y2z3.png").write_bytes(b"\x89PNG partial")

    monkeypatch.setattr(fw.FigureWorker, "submit", die_after_a_partial_write)
    assert main(["reproduce", "--t-final", "60", "--dt", "0.004", "--json",
                 "--out", str(tmp_path)]) == 0
    out = capsys.readouterr()
    d = json.loads(out.out)
    assert out.err.count("drawing its figures in the main process") == 3
    for s in d["scenarios"]:
        assert s["figure_worker"] is False
        assert _figures(s) == [f"{s['name']}.png", f"{s['name']}.pdf"]
        assert all(Path(f).stat().st_size > 1000 for f in s["figure_files"])
    assert _no_temporaries(tmp_path)


def test_a_broken_stderr_does_not_cost_the_files(tmp_path, forced_worker, monkeypatch):

    class Broken:      # writing fails; flushing nothing does not (as with a closed pipe)
        def write(self, _):
            raise BrokenPipeError(32, "Broken pipe")

        def flush(self):
            pass

    _kill_before_each_job(monkeypatch)
    monkeypatch.setattr(sys, "stderr", Broken())
    out = tmp_path / "out"
    assert main(["simulate", "gamma-step", "--t-final", "60", "--dt", "0.004", "--out",
                 str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == [
        "gamma-step.csv", "gamma-step.nc", "gamma-step.pdf", "gamma-step.png"]


def test_serial_reproduce_draws_each_scenario_before_the_next_runs(tmp_path, capsys,
                                                                    monkeypatch):
    monkeypatch.setenv("L1HSV_FIGURE_WORKER", "0")
    assert main(["reproduce", "--t-final", "60", "--dt", "0.004", "--out", str(tmp_path)]) == 0
    t = {p.name: p.stat().st_mtime_ns for p in tmp_path.iterdir()}
    assert t["gamma-step.pdf"] <= t["speed-step.nc"] and t["speed-step.pdf"] <= t[
        "altitude-step.nc"]


def test_the_cli_uses_a_working_worker_in_process_too(tmp_path, capsys, forced_worker):
    assert main(["reproduce", "--t-final", "60", "--dt", "0.004", "--json",
                 "--out", str(tmp_path)]) == 0
    d = json.loads(capsys.readouterr().out)
    assert len(forced_worker) == 1 and forced_worker[0]._conn.closed
    assert [s["figure_worker"] for s in d["scenarios"]] == [True, True, True]
    assert _no_temporaries(tmp_path)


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
