"""``l1hsv trim``, ``l1hsv linearize`` and ``l1hsv calibrate``.

Only argparse is imported at module level; the model is imported when a command runs.
"""

from __future__ import annotations

import math
import sys

from l1hsv.cli import _common


def add_point_options(p):
    """--speed, --altitude-ft | --altitude-m, --gamma-deg, --modes, --atmosphere, --json."""
    p.add_argument("--speed", type=float, default=None, metavar="M_PER_S",
                   help="speed [m/s] (default: the paper's trim, 2380)")
    alt = p.add_mutually_exclusive_group()
    alt.add_argument("--altitude-ft", type=float, default=None, metavar="FT",
                     help="altitude [ft] (default: the paper's trim, 85000)")
    alt.add_argument("--altitude-m", type=float, default=None, metavar="M",
                     help="altitude [m]")
    p.add_argument("--gamma-deg", type=float, default=0.0, metavar="DEG",
                   help="flight-path angle [deg] (default 0)")
    _common.add_modes(p)
    _common.add_atmosphere(p)
    _common.add_json(p)


def add_parser(sub):
    p = sub.add_parser("trim", help="trim the vehicle at a speed, altitude and flight-path angle")
    add_point_options(p)
    p.set_defaults(run=run_trim)
    p = sub.add_parser("linearize", help="linearise about a trim point; modal analysis")
    add_point_options(p)
    p.set_defaults(run=run_linearize)
    p = sub.add_parser("calibrate", help="fit the unpublished parameters to the paper's numbers")
    p.add_argument("--write", default=None, metavar="TOML",
                   help="write the fitted parameter set to this file (a parameter TOML, e.g. "
                        "src/l1hsv/vehicle/data/paper.toml in a source checkout)")
    _common.add_json(p)
    p.set_defaults(run=run_calibrate)


def point_from_args(args):
    """(speed [m/s], altitude [m], gamma [rad]) the point options name, checked in the units
    the user typed."""
    from l1hsv.errors import ParameterError
    from l1hsv.units import FT
    from l1hsv.vehicle.atmosphere import check_altitude
    from l1hsv.vehicle.reference import PAPER_ALTITUDE_FT, PAPER_SPEED_M_S
    from l1hsv.vehicle.trim import GAMMA_LIMIT_RAD

    speed = PAPER_SPEED_M_S if args.speed is None else args.speed
    if not math.isfinite(speed) or speed <= 0:
        raise ParameterError("--speed", f"must be a positive speed in m/s, got {speed:g}")
    # the trim's own test, on the angle it will get (29.999999999999996 deg passed a test in
    # degrees and was refused by trim, named gamma_rad and shown as 30 deg)
    if not (math.isfinite(args.gamma_deg) and abs(math.radians(args.gamma_deg)) <
            GAMMA_LIMIT_RAD):
        raise ParameterError("--gamma-deg", f"must be finite and strictly between -30 and "
                                            f"+30 deg, got {args.gamma_deg!r}")
    if args.altitude_m is not None:
        h = check_altitude(args.altitude_m, "--altitude-m")
    else:
        ft = PAPER_ALTITUDE_FT if args.altitude_ft is None else args.altitude_ft
        if not math.isfinite(ft):
            raise ParameterError("--altitude-ft", f"must be finite, got {ft!r}")
        try:
            h = check_altitude(ft * FT, "--altitude-ft")
        except ParameterError as exc:
            raise ParameterError("--altitude-ft", f"{ft:g} ft is outside the atmosphere table "
                                 f"({exc.message.split('(')[-1].rstrip(')')})") from None
    return speed, h, math.radians(args.gamma_deg)


def trim_from_args(args):
    """The trim point the point options name, in the chosen atmosphere."""
    from l1hsv._signals import held
    from l1hsv.vehicle.trim import trim

    speed, h, gamma = point_from_args(args)     # h in m, converted as trim would
    with held():    # compiled code is never interrupted midway
        return trim(_common.vehicle(args, h), speed_m_s=speed, altitude_m=h, gamma_rad=gamma)


def _fmt(v):
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, list):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return str(v)


def run_trim(args) -> int:
    from l1hsv.vehicle.reference import TRIM_PAPER

    op = trim_from_args(args)
    d = op.to_dict()
    if args.json:
        _common.print_json(d)
        return 0
    # the point as asked, to 10 digits (29.999999 deg had read "gamma = 30 deg")
    print(f"Trim at V = {d['speed_m_s']:.10g} m/s, h = {d['altitude_ft']:.0f} ft "
          f"({d['altitude_m']:.1f} m), gamma = {d['gamma_deg']:.10g} deg, Mach {d['mach']:.3f}, "
          f"{d['n_modes']} mode(s)")
    paper_point = _not_the_papers(args, d) is None
    print(f"{'quantity':22s} {'ours':>14s} {'paper':>10s}")
    for key in ("theta_deg", "alpha_deg", "delta_e_deg", "xi_m", "thrust_N",
                "actuator_moment_Nm", "residual_norm"):
        paper = ""
        if paper_point and key in TRIM_PAPER:
            paper = f"{TRIM_PAPER[key][0]:g}"
        print(f"{key:22s} {_fmt(d[key]):>14s} {paper:>10s}")
    return 0


def _not_the_papers(args, d) -> str | None:
    """Why the operating point ``d`` (:meth:`OperatingPoint.to_dict`) is not the paper's model
    at the paper's trim (None if it is): the paper's numbers compare with nothing else (with 3
    modes B[xi_dot, M_a] is +2.1e-5 beside the paper's one-mode -1e-4)."""
    from l1hsv.vehicle.reference import PAPER_ALTITUDE_FT, PAPER_SPEED_M_S

    if not (abs(d["speed_m_s"] - PAPER_SPEED_M_S) < 1e-9
            and abs(d["altitude_ft"] - PAPER_ALTITUDE_FT) < 1e-6 and d["gamma_deg"] == 0):
        return (f"the paper's numbers are at its trim point, V = {PAPER_SPEED_M_S:g} m/s, "
                f"h = {PAPER_ALTITUDE_FT:g} ft, gamma = 0")
    if d["n_modes"] != 1:
        return f"the paper's model has 1 mode, this one {d['n_modes']}"
    if getattr(args, "params", None) is not None:
        return "the paper's numbers are of its vehicle, not of a --params file's"
    return None


def run_linearize(args) -> int:
    from l1hsv.vehicle.compare import paper_comparison
    from l1hsv.vehicle.linearize import ZERO_RELATIVE, linearize

    op = trim_from_args(args)
    lm = linearize(op)
    # the paper's numbers belong to its trim point: beside another one they compare nothing
    why_not = _not_the_papers(args, op.to_dict())
    comparison = paper_comparison(op, lm) if why_not is None else None
    if args.json:
        out = lm.to_dict()
        out["operating_point"] = op.to_dict()
        out["paper_comparison"] = comparison
        _common.print_json(out)
        return 0
    d = op.to_dict()
    print(f"Linear model at V = {d['speed_m_s']:g} m/s, h = {d['altitude_ft']:.0f} ft, "
          f"gamma = {d['gamma_deg']:g} deg ({len(lm.states)} states: {', '.join(lm.states)})")
    print("\nModes of the full system")
    print(f"{'eigenvalue [1/s]':>26s} {'f [Hz]':>9s} {'zeta':>9s}  dominant state")
    modes = lm.modes()
    rigid = max((abs(m.eigenvalue) for m in modes if not m.dominant_state.startswith("xi")),
                default=0.0)
    zero = ZERO_RELATIVE * rigid
    tiny = 0
    for m in modes:
        e = m.eigenvalue
        if m.zero_within_round_off:
            tiny += 1
            print(f"{e.real:12.5g} {e.imag:+12.5g}j {'n/a':>9s} {'n/a':>9s}  {m.dominant_state} "
                  f"(zero within round-off)")
            continue
        zeta = "n/a" if math.isnan(m.damping_ratio) else f"{m.damping_ratio:.4g}"
        print(f"{e.real:12.5g} {e.imag:+12.5g}j {m.frequency_hz:9.4g} {zeta:>9s}"
              f"  {m.dominant_state}")
    if tiny:
        print(f"  ({tiny} row(s) below {zero:.2g} 1/s, {ZERO_RELATIVE:g} of the largest "
              f"rigid-body eigenvalue ({rigid:.3g} 1/s): zero within round-off, a multiple zero "
              f"split by the eigensolver, or a root too slow to tell from it, its time "
              f"constant above {1 / zero / 3600:.2g} h)")
    print("\nSubsystem blocks (Section IV-A)")
    for name, blk in lm.subsystems().items():
        if name == "flexible_modes":
            continue
        eigs = ", ".join(f"{e.real:.5g}{e.imag:+.5g}j" for e in blk.eigenvalues)
        print(f"  {name:9s} [{', '.join(blk.states)}]: {eigs}")
    if comparison is None:
        print(f"\n(Not compared with the paper: {why_not}.)")
        return 0
    print("\nOurs beside the paper's")
    print(f"{'quantity':32s} {'ours':>12s} {'paper':>12s} {'unit':>10s}  note")
    for row in comparison:
        if isinstance(row["ours"], list):
            continue
        print(f"{row['name']:32s} {row['ours']:12.5g} {row['paper']:12.5g} {row['unit']:>10s}"
              f"  {row['note']}")
    return 0


def run_calibrate(args) -> int:
    from l1hsv.errors import ParameterError
    from l1hsv.vehicle.calibrate import FREE, calibrate, write_params
    from l1hsv.vehicle.params import parameter_units

    if args.write is not None and not args.write.strip():
        raise ParameterError("--write", f"must name a file, got {args.write!r}")
    result = calibrate()
    try:
        path = write_params(result.params, args.write) if args.write else None
    except ParameterError as exc:           # the option's name, not the keyword's
        raise ParameterError("--write", exc.message) from None
    if args.json:
        _common.print_json({
            "fitted": {k: getattr(result.params, k) for k in FREE},
            "fitted_units": {k: parameter_units()[k] for k in FREE},
            "targets": [{"name": t.name, "paper": t.paper, "model": t.model,
                         "weight": t.weight, "source": t.source} for t in result.targets],
            "report": result.report, "cost": result.cost, "nfev": result.nfev,
            "message": result.message, "written": str(path) if path else None})
        return 0
    print(result.table())
    print(f"\ncost {result.cost:.6g} after {result.nfev} evaluations: {result.message}")
    print("\nfitted parameters:")
    for k in FREE:
        print(f"  {k:10s} = {getattr(result.params, k):.8g}")
    if path:
        print(f"\nwritten to {path}")
    else:
        print("\n(not written; pass --write FILE to store them)", file=sys.stderr)
    return 0
