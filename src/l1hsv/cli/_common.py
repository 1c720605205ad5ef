"""Options and checks shared by the commands (argparse only at import)."""

from __future__ import annotations

import math

#: The atmospheres a command may select (``--atmosphere``).
ATMOSPHERE_CHOICES = ("us76", "frozen")


def add_modes(p) -> None:
    p.add_argument("--modes", type=int, default=1, metavar="N",
                   help="number of cantilever modes (default 1, the paper's)")


def add_atmosphere(p) -> None:
    p.add_argument("--atmosphere", choices=ATMOSPHERE_CHOICES, default="us76",
                   help="us76 (default) or frozen: density, speed of sound and gravity held at "
                        "their values at the trim point")


def add_json(p) -> None:
    p.add_argument("--json", action="store_true", help="print one JSON object")


def add_autopilot(p) -> None:
    p.add_argument("--autopilot", default="paper-l1", metavar="NAME|TOML",
                   help="paper-l1 (default; also paper-printed), paper-corrected, mrac, "
                        "baseline, paper-l1-piecewise, or an autopilot TOML file")


def check_dt(dt) -> float | None:
    """``--dt`` checked once for every command that takes it."""
    from l1hsv.errors import ParameterError

    if dt is not None and not (math.isfinite(dt) and 0 < dt <= 0.02):
        raise ParameterError("--dt", f"must be in (0, 0.02] s, got {dt:g}")
    return dt


def vehicle(args, altitude_m: float | None = None):
    """The paper's vehicle with ``--modes`` modes in ``--atmosphere`` (frozen at
    ``altitude_m``)."""
    from l1hsv.vehicle.model import Vehicle

    v = Vehicle.paper(args.modes)
    if getattr(args, "atmosphere", "us76") == "frozen" and altitude_m is not None:
        v = v.with_atmosphere("frozen", altitude_m)
    return v
