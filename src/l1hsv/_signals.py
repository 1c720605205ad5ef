"""Interrupts (SIGINT, SIGTERM) that stop a run cleanly at any moment.

The command line installs :func:`install`: a signal then raises :class:`Interrupted` (a
``KeyboardInterrupt``) in the main thread, except while compiled code is loaded or compiled, or
a file is written (:func:`held`): there it is recorded and raised when the section ends; a
second signal while one waits (Ctrl-C twice during a long first compile) undoes what the run
started (:func:`on_abort`) and exits at once. The compiled loop itself runs in a thread the
main thread waits for (:func:`run_abandonable`): a signal stops the wait at once and the loop's
result is abandoned, nothing of it written (it waited for the loop before: 23 s after Ctrl-C
for a run at dt = 1e-5 s, a second Ctrl-C included, since a signal's Python handler runs only
when the main thread runs Python). A signal that lands in llvmlite's
code outside those sections (its C callbacks, where an exception is printed and dropped), or in
importlib's module-lock callback (the same), is delivered again 10 ms later. Raising inside those
sections is what broke runs before (measured on ``l1hsv reproduce``: a ``SystemError`` from
numba's dispatcher returning with the exception set, segfaults inside the compiled simulator,
a netCDF write that never returned, temporary files left behind). Without :func:`install`
(the Python API) :func:`held` does nothing and Ctrl-C behaves as Python's default.
"""

from __future__ import annotations

import signal
from contextlib import contextmanager


class Interrupted(KeyboardInterrupt):
    """The process received ``signum`` (SIGINT or SIGTERM)."""

    def __init__(self, signum: int):
        self.signum = int(signum)
        super().__init__(f"interrupted by signal {self.signum}")

    @property
    def exit_code(self) -> int:
        """The shell's convention: 128 + the signal number (130 for SIGINT, 143 for SIGTERM)."""
        return 128 + self.signum


_state = {"installed": False, "held": 0, "pending": None, "waiting": 0}
#: What to undo before an immediate exit (a second signal while one waits): callables.
_cleanups: list = []


def _in_llvm(frame) -> bool:
    """Whether the signal landed where an exception is printed and dropped instead of raised:
    llvmlite's Python code, e.g. the object-cache callbacks it runs from C while numba compiles
    or loads ("Exception ignored on calling ctypes callback function"), or the weak-reference
    callback of importlib's module locks (``_get_module_lock.<locals>.cb``, run when an import
    lock is released: "Exception ignored in ... cb", seen once in a CI run)."""
    while frame is not None:
        if frame.f_globals.get("__name__", "").startswith("llvmlite"):
            return True
        code = frame.f_code
        if code.co_name == "cb" and code.co_filename == "<frozen importlib._bootstrap>":
            return True
        frame = frame.f_back
    return False


def _handler(signum, frame):
    if _state["waiting"]:
        # the main thread waits for a loop in another thread (run_abandonable): a safe place
        # to raise, held or not; the loop is abandoned
        raise Interrupted(signum)
    if not _state["held"] and _in_llvm(frame):
        # cannot raise here: deliver the signal again a moment later, outside the callback
        import os
        import threading

        t = threading.Timer(0.01, os.kill, args=(os.getpid(), signum))
        t.daemon = True
        t.start()
        return
    if _state["held"]:
        if _state["pending"] is None:
            _state["pending"] = signum
            return
        # a second signal while the first waits (e.g. Ctrl-C twice during a long compile):
        # undo what this run started and leave at once
        import os
        import sys

        for fn in list(_cleanups):
            try:
                fn()
            except Exception:
                pass
        try:
            sys.stderr.write("l1hsv: interrupted twice; stopped at once, no partial file "
                             "left\n")
            sys.stderr.flush()
        except (OSError, ValueError):
            pass
        os._exit(128 + signum)
    raise Interrupted(signum)


def on_abort(fn) -> None:
    """Register ``fn`` to run before an immediate exit (see :func:`forget`)."""
    _cleanups.append(fn)


def forget(fn) -> None:
    """Unregister a function of :func:`on_abort`."""
    if fn in _cleanups:
        _cleanups.remove(fn)


def install() -> None:
    """Handle SIGINT and SIGTERM as :class:`Interrupted` (main thread only)."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _handler)
    _state["installed"] = True


@contextmanager
def held():
    """Hold the signals for the duration (nestable); one that arrived is raised at the end."""
    _state["held"] += 1
    try:
        yield
    finally:
        _state["held"] -= 1
        if not _state["held"] and _state["pending"] is not None:
            signum, _state["pending"] = _state["pending"], None
            raise Interrupted(signum)


def interrupted_by(exc: BaseException) -> Interrupted | KeyboardInterrupt | None:
    """The interrupt behind ``exc`` (itself, or its cause or context: numba's dispatcher wraps a
    signal raised while it converts a result in a ``SystemError``), else None."""
    seen = 0
    while exc is not None and seen < 8:
        if isinstance(exc, KeyboardInterrupt):
            return exc
        exc = exc.__cause__ or exc.__context__
        seen += 1
    return None


def run_abandonable(fn, *args):
    """``fn(*args)``: compiled code that releases the GIL and touches no file (the closed loop).
    With the handlers installed (the command line) it runs in a thread, the main thread waiting
    for it: a signal, one already waiting included, raises :class:`Interrupted` at once, held or
    not, and the loop's result is abandoned (the command line leaves without the interpreter's
    teardown, the thread with it). Without them (the Python API) it is a plain call."""
    if not _state["installed"]:
        return fn(*args)
    import threading

    if _state["pending"] is not None:          # arrived while the run was prepared
        signum, _state["pending"] = _state["pending"], None
        raise Interrupted(signum)
    out = {}

    def target():
        try:
            out["value"] = fn(*args)
        except BaseException as exc:           # raised again in the caller's thread
            out["error"] = exc

    worker = threading.Thread(target=target, name="l1hsv-loop", daemon=True)
    _state["waiting"] += 1
    try:
        worker.start()
        while worker.is_alive():
            worker.join(0.5)                   # a signal's handler runs in this wait
    finally:
        _state["waiting"] -= 1
    if "error" in out:
        raise out["error"]
    return out["value"]
