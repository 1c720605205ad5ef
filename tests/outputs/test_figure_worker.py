"""The CLI's figure worker process (l1hsv._figure_worker) and the picklable figure data."""

from __future__ import annotations

import math
import os
import pickle
import signal
import subprocess
import sys

import numpy as np
import pytest

from l1hsv._figure_worker import ENV_VAR, FigureWorker, worker_wanted
from l1hsv.errors import ParameterError, WorkerError
from l1hsv.plots import figure_data, render
from l1hsv.scenarios import BUILTIN
from tests.outputs.synth import first_order, make_result

T = np.arange(0.0, 120.0 + 0.025, 0.05)


def _data():
    s = BUILTIN["gamma-step"]
    flex = 1e-4 * np.sin(2 * np.pi * 2.0 * T) * (T >= 60)
    ds = make_result(T, gamma=first_order(T, 50.0, math.radians(3), 20.0),
                     gamma_cmd=s.command("gamma", T), delta_e=0.2 + 50 * flex)
    return figure_data(ds, s)


def _tiny():   # a job small enough to sit in the pipe's buffer of a stopped worker
    t = np.linspace(0.0, 10.0, 200)
    from l1hsv.plots import FigureData

    return FigureData(time_s=t, series={"gamma": np.sin(t)}, scenario="tiny", title="tiny",
                      zoom_s=(2.0, 7.0))


def _start(**kw):
    w = FigureWorker.start(check=False, **kw)   # here even where the CLI would not use one
    if w is None:
        pytest.skip("the figure worker needs os.fork")
    return w


@pytest.fixture
def worker():
    w = _start()
    yield w
    w.close()


def test_figure_modules_import_neither_numba_xarray_nor_matplotlib():
    # the worker is forked before the heavy imports; what it imports itself must stay light
    code = ("import sys, l1hsv.plots, l1hsv._figure_worker; "
            "print(sorted(m for m in ('numba', 'xarray', 'scipy', 'pandas', 'matplotlib') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "[]"


def test_figure_data_pickles_and_names_the_scenario():
    data = _data()
    back = pickle.loads(pickle.dumps(data))
    assert back.scenario == "gamma-step" and back.status == "ok"
    assert set(back.series) >= {"gamma", "gamma_cmd", "delta_e", "V", "h", "xi1"}
    np.testing.assert_array_equal(back.series["gamma"], data.series["gamma"])
    assert 50.0 <= back.zoom_s[0] < back.zoom_s[1] <= 120.0


def test_worker_draws_the_same_picture_as_the_main_process(worker, tmp_path):
    data = _data()
    worker.submit(data, tmp_path / "w", "fig")
    worker.submit(data, tmp_path / "w", "fig2")     # jobs are answered in order
    paths = worker.result()
    assert [p.name for p in paths] == ["fig.png", "fig.pdf"]
    assert [p.name for p in worker.result()] == ["fig2.png", "fig2.pdf"]
    here = render(data, tmp_path / "m", stem="fig")
    assert paths[0].read_bytes() == here[0].read_bytes()          # identical PNG
    assert paths[1].read_bytes()[:4] == b"%PDF" and paths[1].stat().st_size > 1000
    assert not [p for p in (tmp_path / "w").iterdir() if p.name.startswith(".")]


def test_a_drawing_error_comes_back_with_its_type_and_the_workers_traceback(worker, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    worker.submit(_data(), blocker, "fig")
    with pytest.raises(FileExistsError) as info:
        worker.result()
    assert any("raised in the figure worker process" in n for n in info.value.__notes__)
    worker.submit(_data(), tmp_path, "next")       # the worker goes on after an error
    assert worker.result()[0].is_file()


def test_typed_errors_keep_their_fields_across_the_process(tmp_path):
    with _start(formats=("png", "gif")) as w:
        w.submit(_data(), tmp_path, "fig")
        with pytest.raises(ParameterError) as info:
            w.result()
    assert info.value.field == "formats" and "'gif'" in str(info.value)


def test_a_job_for_a_dead_worker_raises_worker_error(worker, tmp_path):
    worker._process.kill()
    worker._process.join()
    worker.submit(_tiny(), tmp_path, "fig")        # returns at once: a thread sends
    with pytest.raises(WorkerError, match=r"exited \(-9\) before drawing 'fig'"):
        worker.result()
    with pytest.raises(WorkerError, match="closed"):
        worker.submit(_tiny(), tmp_path, "again")
    worker.close()
    worker.close()                                  # idempotent


def test_submit_does_not_wait_for_a_stopped_worker(worker, tmp_path):
    import threading

    os.kill(worker.pid, signal.SIGSTOP)             # it reads no job: the pipe's buffer fills
    done = threading.Event()

    def submit_three():
        for stem in ("a", "b", "c"):
            worker.submit(_data(), tmp_path, stem)  # each far larger than the buffer
        done.set()

    threading.Thread(target=submit_three, daemon=True).start()
    assert done.wait(10.0), "submit waited for the worker"
    with pytest.raises(WorkerError, match=r"did not answer within 0\.5 s while drawing 'a'"):
        worker.result(timeout_s=0.5)
    assert worker._process.exitcode == -signal.SIGKILL and worker._conn.closed
    with pytest.raises(WorkerError, match="closed"):
        worker.submit(_data(), tmp_path, "d")
    assert not list(tmp_path.iterdir())


def test_close_without_waiting_returns_at_once(tmp_path):
    import time

    idle = _start()
    idle.close(wait=False)                          # sent nothing: stopped now
    idle._process.join(timeout=5.0)
    assert idle._process.exitcode == -signal.SIGKILL
    busy = _start()
    try:
        os.kill(busy.pid, signal.SIGSTOP)
        busy.submit(_data(), tmp_path, "fig")
        t0 = time.monotonic()
        busy.close(wait=False)                      # waiting would take 5 s, then kill it
        assert time.monotonic() - t0 < 2.0 and busy._process.is_alive()
    finally:
        os.kill(busy.pid, signal.SIGKILL)
        busy._process.join()


def test_the_thread_check_counts_native_threads():
    # numpy's OpenBLAS starts native threads, which threading.active_count() does not see
    code = ("import os; import l1hsv._figure_worker as w; a = w._threads(); import numpy; "
            "print(a, w._threads(), len(os.listdir('/proc/self/task')), w.worker_wanted())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()
    before, after, tasks, wanted = int(out[0]), int(out[1]), int(out[2]), out[3]
    assert before == 1 and after == tasks
    if tasks == 1:
        pytest.skip("numpy started no native thread here")
    assert wanted == "False"


def test_a_worker_dying_with_a_job_raises_worker_error(worker, tmp_path):
    os.kill(worker.pid, signal.SIGSTOP)             # cannot finish the job before it dies
    worker.submit(_tiny(), tmp_path, "fig")
    worker._process.kill()
    worker._process.join()
    with pytest.raises(WorkerError, match=r"exited \(-9\) before drawing 'fig'"):
        worker.result()


def test_a_hung_worker_times_out_and_is_stopped(worker, tmp_path):
    os.kill(worker.pid, signal.SIGSTOP)
    worker.submit(_tiny(), tmp_path, "fig")
    with pytest.raises(WorkerError, match=r"did not answer within 0\.5 s"):
        worker.result(timeout_s=0.5)
    worker._process.join(timeout=5.0)
    assert worker._process.exitcode == -signal.SIGKILL


def test_the_worker_ends_when_the_main_process_does(tmp_path):
    # the worker must not hold the main process's end of the pipe: else it never sees EOF and
    # outlives a main process that was killed
    code = ("import sys, time; from l1hsv._figure_worker import FigureWorker; "
            "w = FigureWorker.start(check=False); print(w.pid, flush=True); time.sleep(60)")
    main = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    pid = None
    try:
        pid = int(main.stdout.readline())
        assert _alive(pid)
        main.kill()
        main.wait()
        assert _gone_within(pid, 10.0)
    finally:
        main.kill()
        if pid is not None and _alive(pid):
            os.kill(pid, signal.SIGKILL)            # leave no orphan when the test fails


def _alive(pid):
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def _gone_within(pid, seconds):
    import time

    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if not _alive(pid):
            return True
        time.sleep(0.05)
    return False


def test_result_without_a_job_is_an_error(worker):
    with pytest.raises(WorkerError, match="no figure job"):
        worker.result()


def test_environment_variable_turns_the_worker_off(monkeypatch):
    monkeypatch.setenv(ENV_VAR, "0")
    assert not worker_wanted() and FigureWorker.start() is None


def test_no_worker_where_another_thread_runs():
    import threading

    stop = threading.Event()
    t = threading.Thread(target=stop.wait)
    t.start()
    try:
        assert not worker_wanted()
    finally:
        stop.set()
        t.join()


def test_render_rejects_unknown_formats(tmp_path):
    with pytest.raises(ParameterError, match="formats"):
        render(_data(), tmp_path, formats=("svg",))
    with pytest.raises(ParameterError, match="formats"):
        render(_data(), tmp_path, formats=())
    assert list(tmp_path.iterdir()) == []
