"""Options and checks shared by the commands (argparse only at import)."""

from __future__ import annotations

import math

#: The atmospheres a command may select (``--atmosphere``).
ATMOSPHERE_CHOICES = ("us76", "frozen")


def announce_compiles() -> None:
    """Say on stderr when a run's compiled loop is compiled rather than loaded from the cache:
    minutes of silence otherwise, once per structure and machine (stdout stays the command's:
    its JSON with ``--json``)."""
    import sys

    from l1hsv.sim import simulate

    def say(text: str) -> None:
        print(f"l1hsv: {text}", file=sys.stderr, flush=True)

    simulate.compile_notice = say


def add_modes(p) -> None:
    p.add_argument("--modes", type=int, default=None, metavar="N",
                   help="number of cantilever modes, 1 to 8 (default: the --params file's "
                        "n_modes, else 1, the paper's)")
    p.add_argument("--params", default=None, metavar="TOML",
                   help="the vehicle's parameters from a file of one's own (the format of the "
                        "shipped paper.toml: [name] value, unit, provenance; docs/model.md), "
                        "with its own n_modes unless --modes says otherwise (default: the "
                        "paper's vehicle)")


def add_atmosphere(p, default="us76", extra="") -> None:
    p.add_argument("--atmosphere", choices=ATMOSPHERE_CHOICES, default=default,
                   help="us76 or frozen: density, speed of sound and gravity held at their "
                        "values at the trim point"
                        + (f" (default {default})" if default else "") + extra)


def add_ei_scale(p) -> None:
    p.add_argument("--ei-scale", type=float, default=1.0, metavar="FACTOR",
                   help="the beam's bending stiffness EI times FACTOR, which moves every "
                        "bending frequency by sqrt(FACTOR): the structural filters' "
                        "robustness (a factor in [0.2, 5]; default 1)")


def add_json(p, what="one JSON object") -> None:
    p.add_argument("--json", action="store_true",
                   help=f"print {what} (a number that is not finite, such as an unbounded "
                        "margin, as null)")


def _strict(obj):
    """``obj`` with every non-finite number (an unbounded margin, a value not reached) as None:
    JSON has no inf or nan, and Python's ``Infinity``/``NaN`` break other readers."""
    if isinstance(obj, dict):
        return {k: _strict(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_strict(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def print_json(obj, indent: int | None = None) -> None:
    """Print ``obj`` as strict JSON (non-finite numbers as null): every command's ``--json``."""
    import json

    print(json.dumps(_strict(obj), indent=indent, allow_nan=False))


def add_autopilot(p, default="paper-l1", extra="") -> None:
    p.add_argument("--autopilot", default=default, metavar="NAME|TOML",
                   help="paper-l1 (also paper-printed), paper-corrected, mrac, baseline, "
                        f"paper-l1-piecewise, or an autopilot TOML file{extra}")


def check_dt(dt) -> float | None:
    """``--dt`` checked once for every command that takes it."""
    from l1hsv.errors import ParameterError

    if dt is not None and not (math.isfinite(dt) and 0 < dt <= 0.02):
        raise ParameterError("--dt", f"must be in (0, 0.02] s, got {dt:g}")
    return dt


def out_folder(value):
    """``--out`` checked once for every command that writes a folder: a path that is not empty
    and not an existing file."""
    from l1hsv._io import usable_path
    from l1hsv.errors import ParameterError

    if not str(value).strip():
        raise ParameterError("--out", f"must name a folder, got {str(value)!r}")
    out = usable_path(value, "--out")
    if out.exists() and not out.is_dir():
        raise ParameterError("--out", f"{str(out)!r} exists and is not a folder")
    return out


def vehicle(args, altitude_m: float | None = None, atmosphere: str | None = None):
    """The paper's vehicle (or ``--params``'s) with ``--modes`` modes (and its bending
    stiffness times ``--ei-scale`` where the command has it) in ``atmosphere`` (default
    ``--atmosphere``; frozen at ``altitude_m``)."""
    from l1hsv.errors import ParameterError
    from l1hsv.vehicle.model import Vehicle

    path = getattr(args, "params", None)
    try:
        if path is None:
            v = Vehicle.paper(1 if args.modes is None else args.modes)
        else:
            from l1hsv.vehicle.params import load_params

            try:
                params = load_params(path)
            except ParameterError as exc:      # the file named, with its key
                if exc.field == "path":
                    raise ParameterError("--params", exc.message) from None
                raise ParameterError(f"--params {path}: {exc.field}", exc.message) from None
            # the file's own n_modes unless --modes is given (it was flown with 1 mode, the
            # option's default, whatever the file said)
            v = Vehicle(params if args.modes is None else params.with_modes(args.modes))
    except ParameterError as exc:          # the option's name, not the parameter's
        if exc.field != "n_modes":
            raise
        raise ParameterError("--modes", exc.message) from None
    scale = getattr(args, "ei_scale", 1.0)
    if not (math.isfinite(scale) and 0.2 <= scale <= 5.0):
        raise ParameterError("--ei-scale", f"must be a factor in [0.2, 5], got {scale:g}")
    if scale != 1.0:
        v = Vehicle(v.params.replace(EI=v.params.EI * scale), v.atmosphere)
    atmosphere = atmosphere or getattr(args, "atmosphere", None) or "us76"
    if atmosphere == "frozen" and altitude_m is not None:
        v = v.with_atmosphere("frozen", altitude_m)
    return v
