"""Every failure handled: interrupts at any moment, consistent output folders (docs/cli.md)."""

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from l1hsv.cli import main


def _leftovers(folder: Path) -> list[str]:
    """Temporary files or staging folders anywhere under ``folder``."""
    if not folder.exists():
        return []
    return [str(p) for p in folder.rglob("*")
            if p.name.startswith((".l1hsv-run-", ".")) and p.name != "manifest.json"]


@pytest.mark.parametrize("sig,code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_an_interrupt_at_any_moment_exits_cleanly(tmp_path, sig, code):
    """A short version of the interrupt loop: ``reproduce`` signalled at times spread over its
    run (measured before the fix, 51 SIGINTs: 9 SystemError tracebacks, 2 segfaults, 2 hangs;
    SIGTERM left temporary files 3 times in 4)."""
    exits = []
    for i, delay in enumerate((0.2, 0.6, 1.0, 1.4, 1.8, 2.2, 2.6, 3.0)):
        out = tmp_path / f"run{i}"
        p = subprocess.Popen([sys.executable, "-m", "l1hsv.cli", "reproduce", "--t-final", "100",
                              "--out", str(out)], stdout=subprocess.DEVNULL,
                             stderr=subprocess.PIPE, text=True)
        time.sleep(delay)
        p.send_signal(sig)
        try:
            _, err = p.communicate(timeout=120)
        except subprocess.TimeoutExpired:       # a hang is a failure, not a stuck test
            p.kill()
            pytest.fail(f"no exit within 120 s of the signal at {delay} s")
        exits.append(p.returncode)
        assert p.returncode in (code, 0), (delay, p.returncode, err)
        assert "Traceback" not in err and "SystemError" not in err, err
        if p.returncode == code:
            lines = [ln for ln in err.splitlines() if ln.strip()]
            assert len(lines) == 1 and "interrupted" in lines[0], err
            # interrupted: the folder holds nothing of this run, not even an empty folder
            assert not out.exists() or not any(out.iterdir()), sorted(out.iterdir())
        assert _leftovers(out) == [], _leftovers(out)
    assert exits.count(code) >= 4, exits        # most signals arrived while it ran


def test_an_interrupt_during_a_long_compiled_loop_stops_it_at_once(tmp_path):
    """The loop of 300 s at dt = 1e-5 s takes 20 s or more (3e7 steps); a signal 8 s after the
    start lands in it (or, on a slow machine, while the run is prepared). The command waited
    for the loop before: 23 s after a Ctrl-C, a second one included (a signal's Python handler
    runs only when the main thread runs Python; the loop now runs in a thread it waits for)."""
    out = tmp_path / "out"
    p = subprocess.Popen([sys.executable, "-m", "l1hsv.cli", "simulate", "gamma-step", "--dt",
                          "1e-5", "--t-final", "300", "--no-figures", "--out", str(out)],
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    time.sleep(8.0)
    assert p.poll() is None, "the run ended before the signal: not the case tested"
    t0 = time.perf_counter()
    p.send_signal(signal.SIGINT)
    try:
        _, err = p.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        p.kill()
        pytest.fail("still running 10 s after the signal: it waits for the compiled loop")
    assert p.returncode == 130, err
    assert time.perf_counter() - t0 < 10
    assert "interrupted" in err and "Traceback" not in err, err
    assert not out.exists() or not any(out.iterdir())


@pytest.mark.parametrize("sig,code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_an_interrupt_while_the_parser_imports_the_commands_is_one_line(monkeypatch, capsys,
                                                                        sig, code):
    """A signal that lands while the parser is built (it imports every command's module: the
    first 0.1-0.3 s of a run on a loaded machine) exits like one that lands later: one line,
    the signal's code, no traceback (it escaped ``main`` before, seen on a loaded host)."""
    import l1hsv.cli as cli
    from l1hsv._signals import Interrupted

    def interrupted():
        raise Interrupted(sig)

    monkeypatch.setattr(cli, "build_parser", interrupted)
    assert cli.main(["trim"]) == code
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "interrupted" in err[0], err


def test_a_run_replaces_its_own_stems_and_keeps_the_others(tmp_path, capsys):
    """A second scenario into the same folder keeps the first one's results (they were
    removed with nothing said); a run of the same stem replaces its files, stale ones too."""
    out = tmp_path / "out"
    assert main(["simulate", "speed-step", "--t-final", "60", "--dt", "0.004", "--csv",
                 "--out", str(out), "--json"]) == 0
    m1 = json.loads((out / "manifest.json").read_text())
    assert sorted(m1["files"]) == ["speed-step.csv", "speed-step.nc", "speed-step.pdf",
                                   "speed-step.png"]
    for name, entry in m1["files"].items():
        assert (out / name).stat().st_size == entry["bytes"]
    (out / "mine.txt").write_text("not ours")             # a file of the user's: kept
    assert main(["simulate", "gamma-step", "--t-final", "60", "--dt", "0.004", "--no-figures",
                 "--out", str(out), "--json"]) == 0
    m2 = json.loads((out / "manifest.json").read_text())
    assert sorted(m2["files"]) == ["gamma-step.nc", *sorted(m1["files"])]
    assert {n: m2["files"][n] for n in m1["files"]} == m1["files"]       # entries kept
    assert m2["files"]["gamma-step.nc"]["command"] == m2["command"]
    assert all(m2["files"][n]["command"] == m1["command"] for n in m1["files"])
    # the speed step again without --csv: its stale CSV goes, the flight-path step stays
    assert main(["simulate", "speed-step", "--t-final", "40", "--dt", "0.004", "--no-figures",
                 "--out", str(out), "--json"]) == 0
    m3 = json.loads((out / "manifest.json").read_text())
    assert sorted(m3["files"]) == ["gamma-step.nc", "speed-step.nc"]
    assert sorted(p.name for p in out.iterdir()) == ["gamma-step.nc", "manifest.json",
                                                     "mine.txt", "speed-step.nc"]
    for name, entry in m3["files"].items():
        assert hashlib.sha256((out / name).read_bytes()).hexdigest() == entry["sha256"]
    assert m3["command"].startswith("l1hsv")


def test_a_folder_in_the_way_is_refused_before_anything_moves(tmp_path, capsys):
    """A folder named as one of the run's files: the commit moved the others and then raised
    IsADirectoryError (a traceback, exit 1, the folder half old, half new)."""
    out = tmp_path / "out"
    assert main(["simulate", "speed-step", "--t-final", "40", "--dt", "0.004", "--out",
                 str(out), "--json"]) == 0
    capsys.readouterr()
    (out / "speed-step.pdf").unlink()
    (out / "speed-step.pdf").mkdir()
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    assert main(["simulate", "speed-step", "--t-final", "50", "--dt", "0.004", "--csv",
                 "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out" in err[0] and "speed-step.pdf" in err[0], err
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before
    assert _leftovers(out) == []


def test_a_file_that_no_earlier_run_wrote_is_never_replaced(tmp_path, capsys):
    """A file of the run's names that the folder's manifest does not list (the user's own, a
    campaign's report.md that reproduce would overwrite) is kept and the run refused."""
    out = tmp_path / "out"
    out.mkdir()
    (out / "speed-step.nc").write_text("the user's own")
    assert main(["simulate", "speed-step", "--t-final", "40", "--dt", "0.004", "--no-figures",
                 "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not a file of an earlier l1hsv run" in err[0], err
    assert (out / "speed-step.nc").read_text() == "the user's own"
    assert sorted(p.name for p in out.iterdir()) == ["speed-step.nc"]


def test_a_stem_with_a_dot_keeps_its_files_beside_a_shorter_one(tmp_path):
    """Two scenarios in one folder, gamma-2.5deg and gamma-2: the second run removed the
    first's files (their stems had been cut at the first dot, both "gamma-2"); each run
    replaces only its own stem's."""
    from l1hsv import _io

    out = tmp_path / "out"
    for stem, suffixes in (("gamma-2.5deg", ("nc", "csv")), ("gamma-2", ("nc",)),
                           ("gamma-2", ("nc", "png"))):
        run = _io.RunFolder(out, f"run {stem}")
        for suffix in suffixes:
            (run.stage / f"{stem}.{suffix}").write_text(f"{stem} {suffixes}")
        run.commit()
    names = sorted(p.name for p in out.iterdir())
    assert names == ["gamma-2.5deg.csv", "gamma-2.5deg.nc", "gamma-2.nc", "gamma-2.png",
                     _io.MANIFEST]
    listed = json.loads((out / _io.MANIFEST).read_text())["files"]
    assert sorted(listed) == names[:-1]
    assert (out / "gamma-2.5deg.nc").read_text() == "gamma-2.5deg ('nc', 'csv')"


def test_a_move_that_fails_puts_every_file_back(tmp_path, monkeypatch):
    from l1hsv import _io
    from l1hsv.errors import ParameterError

    out = tmp_path / "out"
    first = _io.RunFolder(out, "first")
    for name in ("a.nc", "a.csv", "b.nc"):
        (first.stage / name).write_text(f"old {name}")
    first.commit()
    before = {p.name: p.read_text() for p in out.iterdir() if p.is_file()}
    second = _io.RunFolder(out, "second", field="--out")
    for name in ("a.nc", "a.png"):
        (second.stage / name).write_text(f"new {name}")
    real, calls = os.replace, []

    def failing(src, dst):
        calls.append((src, dst))
        if Path(src).name == "a.png" and Path(dst).parent == out:
            raise PermissionError(13, "Permission denied")
        return real(src, dst)

    monkeypatch.setattr(_io.os, "replace", failing)
    with pytest.raises(ParameterError, match=r"--out.*as it was"), second:
        second.commit()
    monkeypatch.setattr(_io.os, "replace", real)
    assert {p.name: p.read_text() for p in out.iterdir() if p.is_file()} == before
    assert len(calls) > 3 and _leftovers(out) == []


def test_a_manifest_that_cannot_be_written_fails_before_anything_moves(tmp_path, monkeypatch):
    """A folder named manifest.json, or a full disk when the manifest is written: the run's
    files had been moved in first, and then IsADirectoryError (a traceback) or a folder of
    files without their manifest."""
    from l1hsv import _io
    from l1hsv.errors import ParameterError

    out = tmp_path / "out"
    (out / _io.MANIFEST).mkdir(parents=True)
    run = _io.RunFolder(out, "run", field="--out")
    (run.stage / "a.nc").write_text("a")
    with pytest.raises(ParameterError, match=r"--out.*manifest.json.*not a file"), run:
        run.commit()
    assert sorted(p.name for p in out.iterdir()) == [_io.MANIFEST]
    (out / _io.MANIFEST).rmdir()
    first = _io.RunFolder(out, "first")
    (first.stage / "a.nc").write_text("old a")
    first.commit()
    before = {p.name: p.read_text() for p in out.iterdir()}
    real = Path.write_text

    def full(self, *args, **kwargs):
        if self.name == _io.MANIFEST:
            raise OSError(28, "No space left on device")
        return real(self, *args, **kwargs)

    second = _io.RunFolder(out, "second", field="--out")
    (second.stage / "a.nc").write_text("new a")
    monkeypatch.setattr(Path, "write_text", full)
    with pytest.raises(ParameterError, match=r"--out.*No space left.*as it was"), second:
        second.commit()
    monkeypatch.setattr(Path, "write_text", real)
    assert {p.name: p.read_text() for p in out.iterdir()} == before


def test_a_netcdf_library_failure_names_the_file(tmp_path, monkeypatch):
    """netCDF4 reports a full disk as RuntimeError("NetCDF: HDF error"): a traceback from the
    writer; now the file's error, and no temporary file left."""
    from l1hsv import _io
    from l1hsv.errors import ParameterError
    from l1hsv.sim.simulate import Log, SimResult

    def full(path, log, attrs):            # what netCDF4 does on a full disk: half a file
        Path(path).write_bytes(b"\x89HDF")
        raise RuntimeError("NetCDF: HDF error")

    monkeypatch.setattr(_io, "_write_log", full)
    log = Log(np.arange(3.0), {"h": (np.zeros(3), {"units": "m"})}, {})
    res = SimResult(log, None, "", None)
    target = tmp_path / "run.nc"
    with pytest.raises(ParameterError, match=r"out_dir.*run\.nc.*netCDF library could not "
                                             r"write it.*HDF error"):
        _io.write_file(lambda p: _io.write_netcdf(res, p), target, "out_dir")
    assert list(tmp_path.iterdir()) == []


def test_a_rejected_run_leaves_the_folder_as_it_was(tmp_path, capsys):
    out = tmp_path / "new" / "out"
    # valid options, refused by the step check once the closed loop is built
    assert main(["simulate", "gamma-step", "--dt", "0.02", "--out", str(out)]) == 2
    assert not (tmp_path / "new").exists()
    assert "dt" in capsys.readouterr().err
    assert main(["simulate", "speed-step", "--t-final", "20", "--dt", "0.004", "--no-figures",
                 "--out", str(out)]) == 0
    before = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    assert main(["simulate", "gamma-step", "--dt", "0.02", "--out", str(out)]) == 2
    assert {p.name: p.stat().st_mtime_ns for p in out.iterdir()} == before


def test_an_empty_out_is_rejected(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["simulate", "speed-step", "--out", ""]) == 2
    assert "--out" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_two_runs_into_one_folder_at_once_both_succeed(tmp_path):
    out = tmp_path / "shared"
    env = {**os.environ}
    procs = [subprocess.Popen([sys.executable, "-m", "l1hsv.cli", "simulate", name,
                               "--t-final", "30", "--dt", "0.004", "--no-figures", "--out",
                               str(out)], env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.PIPE, text=True)
             for name in ("speed-step", "gamma-step")]
    for p in procs:
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, err
    assert _leftovers(out) == []
    assert json.loads((out / "manifest.json").read_text())["files"]


def _cli_line(*args, timeout=120):
    r = subprocess.run([sys.executable, "-m", "l1hsv.cli", *args], capture_output=True,
                       text=True, timeout=timeout)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    return r.returncode, lines


@pytest.mark.parametrize("args,needle", [
    (["--dt", "1e-9", "--t-final", "1"], "max_steps"),      # ran for more than 5 minutes
    (["--t-final", "1e7"], "max_steps"),                   # ended in a MemoryError traceback
])
def test_a_run_too_costly_is_refused_up_front_with_the_figures(tmp_path, args, needle):
    t0 = time.perf_counter()
    code, lines = _cli_line("simulate", "gamma-step", "--no-figures", "--out",
                            str(tmp_path / "o"), *args)
    assert code == 2 and len(lines) == 1 and needle in lines[0], lines
    assert "steps" in lines[0] and time.perf_counter() - t0 < 60
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("dt", ["0.008", "0.0115"])
def test_a_step_the_adaptive_laws_outrun_is_one_error_with_the_way_out(tmp_path, dt):
    """--dt 0.008 is inside the accepted range; the run used to diverge at 58.6 s with no word
    on why. Now the step check marks it (from 50.75 s) before it diverges (54.16 s), and the
    command ends with one line that names the step, exit 2. At 0.0115 s (just inside the start
    check's limit) the run at half the step diverges too, and the one at 2 ms does not: the
    error advises the step flown again (it said "the closed loop itself" before)."""
    code, lines = _cli_line("simulate", "gamma-step", "--no-figures", "--dt", dt,
                            "--out", str(tmp_path / "o"))
    errors = [ln for ln in lines if "error" in ln]
    assert code == 2 and len(errors) == 1, lines
    assert "--dt" in errors[0] and "too long" in errors[0], errors
    assert "--dt 0.002 the whole run completes" in errors[0], errors
    assert (tmp_path / "o" / "gamma-step.nc").exists()       # what happened is kept


def test_a_signal_in_importlibs_module_lock_callback_is_delivered_again():
    """importlib's module-lock weak-reference callback drops an exception raised in it ("Exception
    ignored in ... cb", once in a CI run of the interrupt test above): the handler treats it as
    it treats llvmlite's callbacks, delivering the signal again a moment later."""
    import importlib._bootstrap as bootstrap
    import types

    from l1hsv._signals import _in_llvm

    cb = next(c for c in bootstrap._get_module_lock.__code__.co_consts
              if getattr(c, "co_name", None) == "cb")
    def frame(name, code, back=None):
        return types.SimpleNamespace(f_globals={"__name__": name}, f_code=code, f_back=back)

    here = frame.__code__
    # the handler's frame is the code the signal interrupted, inside the callback
    assert _in_llvm(frame("l1hsv.cli", here, frame("importlib._bootstrap", cb)))
    assert not _in_llvm(frame("l1hsv.cli", here, frame("importlib._bootstrap",
                                                       cb.replace(co_name="other"))))
