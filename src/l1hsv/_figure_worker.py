"""A process that draws the CLI's figures while the CLI simulates and writes its data files.

Before ``l1hsv simulate`` has anything to draw it has spent about 1.1 s importing numba, scipy and
xarray and simulating; drawing then needs matplotlib (0.3 s to import) and about 0.6 s per
figure pair, all on one core. Forked at the start of the command, before any heavy import (the
fork copies a small interpreter with one thread), the worker imports matplotlib and draws a small
figure to load the fonts and the mathtext parser while the main process works on the other core;
then it draws each :class:`~l1hsv.plots.FigureData` it is sent, in order, while the main process
writes the netCDF and CSV files or simulates the next scenario. A thread of the main process
sends each job (a job is larger than the pipe's buffer), so submitting one never waits.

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
import time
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
        # (stem, its sending thread) of each job not yet answered, oldest first
        self._pending: list[tuple[str, threading.Thread]] = []
        self._last_sender: threading.Thread | None = None
        self._send_error: BaseException | None = None
        self._lock = threading.Lock()
        self._sending = 0          # sender threads that have not finished
        self._closing = False
        self._submitted = 0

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
        """Queue one figure: ``<out_dir>/<stem>.<format>`` for each of the worker's formats.

        Returns at once: a thread sends the job (a job is larger than the pipe's buffer, and
        the worker reads it only when it is done with the one before), one at a time in order.
        """
        if self._conn.closed or self._closing:
            raise WorkerError(f"the figure worker is closed; cannot draw {stem!r}")
        if self._send_error is not None:
            raise self._died(stem)
        job, before = (data, str(out_dir), stem), self._last_sender

        def send():
            try:
                if before is not None:
                    before.join()
                if self._send_error is None:
                    self._conn.send(job)
            except Exception as exc:   # a dead worker (OSError), or a job that does not pickle
                self._send_error = exc
            finally:
                with self._lock:
                    self._sending -= 1
                    if self._closing and self._sending == 0 and not self._conn.closed:
                        self._conn.close()

        sender = threading.Thread(target=send, name="l1hsv-figure-send", daemon=True)
        with self._lock:
            self._sending += 1
        sender.start()
        self._last_sender = sender
        self._pending.append((stem, sender))
        self._submitted += 1

    def result(self, timeout_s: float = RESULT_TIMEOUT_S) -> list[Path]:
        """The written paths of the oldest unanswered job; raises what drawing it raised, or
        :class:`~l1hsv.errors.WorkerError` if the worker died or took more than ``timeout_s``
        to take and answer the job (it is then stopped)."""
        if not self._pending:
            raise WorkerError("no figure job is pending")
        stem, sender = self._pending.pop(0)
        deadline = time.monotonic() + timeout_s
        sender.join(timeout_s)
        if sender.is_alive():
            raise self._hung(stem, timeout_s)
        if self._send_error is not None:
            if not isinstance(self._send_error, OSError):
                raise self._send_error
            raise self._died(stem) from self._send_error
        try:
            if not self._conn.poll(max(0.0, deadline - time.monotonic())):
                raise self._hung(stem, timeout_s)
            kind, payload = self._conn.recv()
        except (EOFError, OSError) as exc:
            raise self._died(stem) from exc
        if kind == "ok":
            return [Path(p) for p in payload]
        raise pickle.loads(payload)

    def close(self, *, wait: bool = True) -> None:
        """End the worker. With ``wait``: after every job sent, waiting for it (up to 5 s, then it
        is stopped). Without: return at once; a worker that was sent a job finishes the figure it
        is drawing (files are written atomically) and exits, one that was sent none is stopped
        now. Idempotent."""
        if self._conn.closed or self._closing:
            return
        if not wait:
            if self._submitted == 0:
                self._process.kill()
            with self._lock:           # the pipe closes when the last sender is done with it
                self._closing = True
                if self._sending == 0:
                    self._conn.close()
            return
        if self._last_sender is not None:
            self._last_sender.join(5.0)
        with self._lock:
            self._closing = True
            busy = self._sending > 0
        if not busy:
            try:
                self._conn.send(None)
            except OSError:
                pass
            self._conn.close()
        self._process.join(timeout=5.0)
        if self._process.is_alive():
            self._process.kill()
            self._process.join()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _stop(self) -> None:
        """Kill the worker and close the pipe: no late reply can be taken for another job."""
        if self._process.is_alive():
            self._process.kill()
        self._process.join()
        if self._last_sender is not None:   # its send fails now that the worker is gone
            self._last_sender.join(5.0)
        with self._lock:
            self._closing = True
            if self._sending == 0 and not self._conn.closed:
                self._conn.close()

    def _died(self, stem: str) -> WorkerError:
        self._process.join(timeout=1.0)
        self._stop()
        return WorkerError(f"the figure worker process exited ({self._process.exitcode}) "
                           f"before drawing {stem!r}")

    def _hung(self, stem: str, timeout_s: float) -> WorkerError:
        self._stop()
        return WorkerError(f"the figure worker did not answer within {timeout_s:g} s while "
                           f"drawing {stem!r}; it was stopped")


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
        from l1hsv import plots

        try:
            _warm_up(formats)
        except Exception:   # a real job will raise the same error and report it
            pass
        while True:
            try:
                job = conn.recv()
            except Exception:   # end of file, or a job cut off when the main process left
                return
            if job is None:
                return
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
