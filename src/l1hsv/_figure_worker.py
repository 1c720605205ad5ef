"""A process that draws the CLI's figures while the CLI simulates and writes its data files.

Before ``l1hsv simulate`` has anything to draw it has spent about 1.1 s importing numba, scipy and
xarray and simulating; drawing then needs matplotlib (0.3 s to import) and about 0.6 s per
figure pair, all on one core. Forked at the start of the command, before any heavy import (the
fork copies a small interpreter with one thread), the worker imports matplotlib and draws a small
figure to load the fonts and the mathtext parser while the main process works on the other core;
then it draws each :class:`~l1hsv.plots.FigureData` it is sent, in order, while the main process
writes the netCDF and CSV files or simulates the next scenario. A thread in the worker takes jobs
off the pipe as they come, so the main process never waits to send one.

:meth:`FigureWorker.start` returns ``None`` where that is not safe or gains nothing: not Linux,
fewer than two CPUs in the process's affinity mask, more than one thread in the process (native
ones included: forking copies only the calling thread, and a lock another thread holds stays
held in the child), or ``L1HSV_FIGURE_WORKER=0`` in the environment; the caller then draws in
its own process (same files). An error raised while drawing is sent back and raised again by
:meth:`FigureWorker.result` (typed l1hsv errors keep their type and fields; others that do not
pickle become a :class:`RuntimeError` naming the original type), with the worker's traceback as
a note. A worker that dies, or does not answer within ``timeout_s``, raises
:class:`~l1hsv.errors.WorkerError`. The worker ends after its current job on
:meth:`FigureWorker.close`, or when the main process ends (the worker holds no copy of the main
process's end of the pipe, so it sees the end of file), whichever comes first.
"""

from __future__ import annotations

import io
import os
import pickle
import sys
import threading
import traceback
from pathlib import Path

from l1hsv.errors import WorkerError

#: Environment variable: "0" draws the figures in the main process.
ENV_VAR = "L1HSV_FIGURE_WORKER"
#: Longest wait for one figure [s] before the worker counts as hung (a figure takes about 0.6 s).
RESULT_TIMEOUT_S = 120.0


def _threads() -> int:
    try:
        return len(os.listdir("/proc/self/task"))   # every thread, native ones included
    except OSError:
        return threading.active_count()


def worker_wanted() -> bool:
    """Whether a worker process is safe and would help here (see the module docstring)."""
    if os.environ.get(ENV_VAR, "1").strip() == "0" or not sys.platform.startswith("linux"):
        return False
    try:
        cpus = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        cpus = os.cpu_count() or 1
    return cpus >= 2 and _threads() == 1


class FigureWorker:
    """A forked process drawing :class:`~l1hsv.plots.FigureData` jobs in order."""

    def __init__(self, conn, process, formats):
        self.formats = formats
        self._conn = conn
        self._process = process
        self._pending: list[str] = []   # stems submitted and not yet answered, oldest first

    @classmethod
    def start(cls, formats: tuple[str, ...] = ("png", "pdf"), *,
              check: bool = True) -> FigureWorker | None:
        """A running worker writing ``formats`` of each figure, or ``None`` where one should not
        be used (:func:`worker_wanted`; ``check=False`` skips that test, but never forks where
        ``os.fork`` does not exist)."""
        if (check and not worker_wanted()) or not hasattr(os, "fork"):
            return None
        import multiprocessing

        ctx = multiprocessing.get_context("fork")
        parent, child = ctx.Pipe(duplex=True)
        process = ctx.Process(target=_serve, args=(child, parent, tuple(formats)),
                              name="l1hsv-figures", daemon=True)
        process.start()
        child.close()
        return cls(parent, process, tuple(formats))

    @property
    def pid(self) -> int | None:
        return self._process.pid

    def submit(self, data, out_dir, stem: str) -> None:
        """Queue one figure: ``<out_dir>/<stem>.<format>`` for each of the worker's formats."""
        if self._conn.closed:
            raise WorkerError(f"the figure worker is closed; cannot draw {stem!r}")
        try:
            self._conn.send((data, str(out_dir), stem))
        except (BrokenPipeError, ConnectionResetError, EOFError, OSError) as exc:
            raise self._died(stem) from exc
        self._pending.append(stem)

    def result(self, timeout_s: float = RESULT_TIMEOUT_S) -> list[Path]:
        """The written paths of the oldest unanswered job; raises what drawing it raised."""
        if not self._pending:
            raise WorkerError("no figure job is pending")
        stem = self._pending.pop(0)
        try:
            if not self._conn.poll(timeout_s):
                self._process.kill()
                raise WorkerError(f"the figure worker did not answer within {timeout_s:g} s "
                                  f"while drawing {stem!r}; it was stopped")
            kind, payload = self._conn.recv()
        except (EOFError, ConnectionResetError, OSError) as exc:
            raise self._died(stem) from exc
        if kind == "ok":
            return [Path(p) for p in payload]
        raise pickle.loads(payload)

    def close(self, *, wait: bool = True) -> None:
        """Ask the worker to exit after its current job; with ``wait``, wait for it (up to 5 s,
        then stop it). Without, return at once: the worker finishes on its own. Idempotent."""
        if self._conn.closed:
            return
        try:
            self._conn.send(None)
        except OSError:
            pass
        self._conn.close()
        if not wait:
            return
        self._process.join(timeout=5.0)
        if self._process.is_alive():
            self._process.kill()
            self._process.join()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _died(self, stem: str) -> WorkerError:
        self._process.join(timeout=1.0)
        if self._process.is_alive():       # alive but unreachable: stop it
            self._process.kill()
            self._process.join()
        self._conn.close()
        return WorkerError(f"the figure worker process exited ({self._process.exitcode}) "
                           f"before drawing {stem!r}")


def _error_payload(exc: BaseException) -> bytes:
    """``exc`` pickled to be raised in the main process (a RuntimeError if it does not pickle),
    with this process's traceback as a note."""
    tb = "".join(traceback.format_exception(exc))
    try:
        payload = pickle.dumps(exc)
        pickle.loads(payload)
    except Exception:
        exc = RuntimeError(f"{type(exc).__name__}: {exc}")
    exc.add_note(f"raised in the figure worker process:\n{tb}")
    return pickle.dumps(exc)


def _warm_up(formats) -> None:
    """Draw one small axes with the figure's kinds of text into memory, in ``formats``: imports
    matplotlib and its backends, loads the fonts and builds the mathtext parser once, before the
    first real figure is sent."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(2.0, 2.0))
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    ax.plot([0.0, 1.0], [0.0, 1e-4], "--")
    ax.set_ylabel(r"$\gamma$ $\theta$ $\delta_e$ $\xi_1$ [deg]")
    ax.set_xlabel("t [s]")
    ax.ticklabel_format(axis="y", style="sci", scilimits=(-2, 3))
    fig.suptitle("warm-up")
    for fmt in formats:
        fig.savefig(io.BytesIO(), format=fmt, dpi=10)


def _serve(conn, parent_end, formats) -> None:  # pragma: no cover - runs in the worker
    parent_end.close()     # else the main process's end stays open here and no EOF ever comes
    try:
        import queue

        from l1hsv import plots

        jobs: queue.SimpleQueue = queue.SimpleQueue()

        def read():        # take jobs off the pipe as they come: the sender never waits
            while True:
                try:
                    job = conn.recv()
                except (EOFError, OSError):
                    job = None
                jobs.put(job)
                if job is None:
                    return

        threading.Thread(target=read, name="l1hsv-figure-jobs", daemon=True).start()
        try:
            _warm_up(formats)
        except Exception:   # a real job will raise the same error and report it
            pass
        while (job := jobs.get()) is not None:
            data, out_dir, stem = job
            try:
                paths = plots.render(data, out_dir, stem=stem, formats=formats)
                reply = ("ok", [str(p) for p in paths])
            except Exception as exc:
                reply = ("error", _error_payload(exc))
            conn.send(reply)
    except KeyboardInterrupt:   # Ctrl-C reaches the whole process group: the main process reports
        return
    except (BrokenPipeError, OSError):
        return
