"""Command-line interface: ``l1hsv <command> [options]`` (the only package that imports argparse).

Each command lives in its own module of this package and registers itself through
``add_parser``; heavy imports (numba, scipy) happen only when a command runs, so
``l1hsv --help`` stays fast. Bad options and typed l1hsv errors exit non-zero with a one-line
message and no traceback.
"""

from __future__ import annotations

import argparse
import gc
import importlib
import os
import sys

from l1hsv.errors import L1HSVError, ParameterError

#: command name -> module of this package that provides ``add_parser(subparsers)``
COMMANDS = {
    "trim": "l1hsv.cli.vehicle",
    "linearize": "l1hsv.cli.vehicle",
    "calibrate": "l1hsv.cli.vehicle",
    "design-check": "l1hsv.cli.design_check",
    "analyze": "l1hsv.cli.analyze",
    "simulate": "l1hsv.cli.simulate",
    "reproduce": "l1hsv.cli.simulate",
    "campaign": "l1hsv.cli.campaign",
}


class OutputLost(Exception):
    """The terminal or pipe the output goes to cannot take it (a full disk; a closed pipe is a
    :class:`BrokenPipeError`, not this)."""


class _GuardedOutput:
    """``sys.stdout`` whose write errors are :class:`OutputLost` (one line and exit 120 from
    :func:`main`), not a traceback from the ``print`` that met them: unbuffered
    (``PYTHONUNBUFFERED``), or with more output than the buffer, the write fails inside the
    command."""

    def __init__(self, stream):
        self._stream = stream

    def _guarded(self, call, *args):
        try:
            return call(*args)
        except BrokenPipeError:
            raise
        except OSError as exc:
            raise OutputLost(exc) from None

    def write(self, text):
        return self._guarded(self._stream.write, text)

    def flush(self):
        return self._guarded(self._stream.flush)

    def __getattr__(self, name):
        return getattr(self._stream, name)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit code 2, no usage dump
        sys.stderr.write(f"{self.prog}: error: {message}\n")   # "l1hsv trim: error: ..."
        raise SystemExit(2)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="l1hsv", description="Flexible air-breathing hypersonic vehicle with "
                     "L1 adaptive control: model, trim, linearisation, L1 design checks and the "
                     "paper's manoeuvres. `l1hsv COMMAND --help` for each command.")
    from l1hsv import __version__

    parser.add_argument("--version", action="version", version=f"l1hsv {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    seen = set()
    for module_name in COMMANDS.values():
        if module_name in seen:
            continue
        seen.add(module_name)
        importlib.import_module(module_name).add_parser(sub)
    return parser


def _negative_values_joined(argv: list[str]) -> list[str]:
    """``--option -1e3`` as ``--option=-1e3``: argparse takes a value that starts with ``-`` and
    is not a plain negative decimal (``-1e3``, ``-inf``) for another option and refused it
    ("argument --altitude-m: expected one argument")."""
    out, i = [], 0
    while i < len(argv):
        a = argv[i]
        if a.startswith("--") and a != "--" and "=" not in a and i + 1 < len(argv) and \
                argv[i + 1].startswith("-") and _is_number(argv[i + 1]):
            out.append(f"{a}={argv[i + 1]}")
            i += 2
        else:
            out.append(a)
            i += 1
    return out


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


#: Keywords of the Python API that a command takes as an option of another name.
_API_OPTIONS = {"autopilot": "--autopilot"}


def main(argv: list[str] | None = None) -> int:
    command = None
    args = None
    argv = _negative_values_joined(sys.argv[1:] if argv is None else list(argv))
    try:        # the parser too: a signal may land while it imports the commands' modules
        args = build_parser().parse_args(argv)
        command = args.command
        return int(args.run(args) or 0)
    except L1HSVError as exc:
        # the Python API's keyword as the command's option (it read "autopilot: 'bogus' ...")
        if isinstance(exc, ParameterError) and exc.field in _API_OPTIONS and \
                hasattr(args, exc.field):
            exc = ParameterError(_API_OPTIONS[exc.field], exc.message)
        sys.stderr.write(f"l1hsv{'' if command is None else ' ' + command}: error: {exc}\n")
        return 2
    except BrokenPipeError:  # output piped into e.g. `head`: not an error of ours
        sys.stderr.close()
        return 0
    except OutputLost as exc:  # e.g. a full disk: the output is lost, say so
        sys.stderr.write(f"l1hsv: error: could not write the output: {exc}\n")
        return 120
    except BaseException as exc:     # an interrupt, possibly wrapped (see l1hsv._signals)
        from l1hsv._signals import interrupted_by

        intr = interrupted_by(exc)
        if intr is None:
            raise
        name = {2: "SIGINT", 15: "SIGTERM"}.get(getattr(intr, "signum", 2), "a signal")
        sys.stderr.write(f"l1hsv: interrupted ({name}); no partial file was left\n")
        return getattr(intr, "exit_code", 130)


def run() -> None:  # pragma: no cover - exercised by the CLI tests in subprocesses
    """Console entry point: :func:`main`, then exit without the interpreter's teardown.

    Finalising numba's, pandas' and xarray's module state took 0.22 s of a 1.56 s
    ``l1hsv simulate`` (measured). Nothing is lost by skipping it: every output file is written
    atomically and closed before ``main`` returns, and stdout and stderr are flushed here.

    The cyclic garbage collector runs less often in this short-lived process: the imports
    (numba, scipy, xarray) create hundreds of thousands of objects, and at the default
    generation-0 threshold of 700 the collector walked them 70 ms of a 1.35 s ``simulate`` and
    0.4 s of a 4.5 s ``reproduce``; peak memory is unchanged (364 MB in ``reproduce``)."""
    gc.set_threshold(50_000, 20, 100)
    from l1hsv._signals import install

    install()
    if sys.stdout is not None:
        sys.stdout = _GuardedOutput(sys.stdout)
    # one BLAS thread: the process's linear algebra is small (the mode shapes' Gauss-Legendre
    # nodes, 4 x 4 Lyapunov equations, a 30 x 30 eigenproblem), where a pool of threads costs
    # more than it gives: numpy's leggauss(256) took 0.04-0.14 s with two threads, 0.01 s with
    # one (measured). Set before numpy is imported; a value the user set wins.
    from l1hsv._blas import THREAD_VARIABLES

    for var in THREAD_VARIABLES:
        os.environ.setdefault(var, "1")
    code = main()
    try:
        if sys.stdout is not None:
            sys.stdout.flush()
    except BrokenPipeError:          # output piped into e.g. `head`: not an error of ours
        pass
    except (OSError, ValueError, OutputLost) as exc:   # e.g. a full disk: the output is lost
        if sys.stderr is not None and code != 120:      # (said once)
            sys.stderr.write(f"l1hsv: error: could not write the output: {exc}\n")
        code = code or 120
    try:
        if sys.stderr is not None:
            sys.stderr.flush()
    except (OSError, ValueError):
        pass
    os._exit(code)


if __name__ == "__main__":  # pragma: no cover
    run()
