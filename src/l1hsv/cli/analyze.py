"""``l1hsv analyze``: the closed loop linearised at trim, its poles with frequency, damping, the
dominant state and its loop, the unstable ones first (docs/autopilot.md)."""

from __future__ import annotations

import math

from l1hsv.cli import _common
from l1hsv.cli.vehicle import add_point_options


def add_parser(sub):
    p = sub.add_parser("analyze", help="the closed loop linearised at trim: poles, damping, "
                                       "dominant states, unstable ones first")
    add_point_options(p)
    _common.add_autopilot(p)
    p.add_argument("--outer", choices=("altitude", "gamma"), default="altitude",
                   help="altitude (default: all four loops closed) or gamma (the flight-path "
                        "loop takes the command)")
    _common.add_ei_scale(p)
    p.set_defaults(run=run)


def run(args) -> int:
    from l1hsv._signals import held
    from l1hsv.autopilot.config import load_autopilot
    from l1hsv.cli.vehicle import point_from_args
    from l1hsv.errors import ParameterError
    from l1hsv.sim.analysis import analyze
    from l1hsv.units import FT

    _common.announce_compiles()
    speed, h, gamma = point_from_args(args)
    autopilot = load_autopilot(args.autopilot)
    try:
        with held():    # compiled code is never interrupted midway
            a = analyze(_common.vehicle(args), autopilot, speed_m_s=speed, altitude_m=h,
                        gamma_rad=gamma, outer=args.outer,
                        atmosphere=None if args.atmosphere == "us76" else args.atmosphere)
    except ParameterError as exc:      # the options, not the function's argument names
        if exc.field != "gamma_rad":
            raise
        raise ParameterError("--gamma-deg", f"{exc.message.split('; got')[0]}; got "
                                            f"{math.degrees(gamma):g} deg (--outer gamma "
                                            f"analyses a climb)") from None
    if args.json:      # with what the text's header says: which autopilot, where, which EI
        out = a.to_dict()
        out.update({"autopilot": args.autopilot, "ei_scale": args.ei_scale,
                    "n_states": len(a.states),
                    "operating_point": {"speed_m_s": speed, "altitude_m": h,
                                        "altitude_ft": h / FT, "gamma_deg": math.degrees(gamma)},
                    "eigenvalues_form": "1/s; one of each complex pair (its upper half-plane "
                                        "member); n_states counts them all"})
        _common.print_json(out)
        return 0
    ei = "" if args.ei_scale == 1.0 else f", EI x {args.ei_scale:g}"
    print(f"Closed loop of {args.autopilot} ({a.controller} law) at V = {speed:g} m/s, "
          f"h = {h:.1f} m ({h / FT:,.0f} ft), gamma = {math.degrees(gamma):g} deg, "
          f"{a.n_modes} mode(s){ei}, "
          f"{a.atmosphere}, outer loop {a.outer}: {len(a.states)} states, "
          f"{len(a.unstable)} unstable pole(s)")
    print(f"{'eigenvalue [1/s]':>28s} {'f [Hz]':>9s} {'damping':>9s}  dominant state (loop); "
          f"one of each complex pair")
    for p in a.poles:
        e = p.eigenvalue
        zeta = "n/a" if math.isnan(p.damping) else f"{p.damping:.4g}"
        print(f"{e.real:13.5g} {e.imag:+13.5g}j {p.frequency_hz:9.4g} {zeta:>9s}  "
              f"{p.dominant_state} ({p.loop})")
    print("\nLoop at a time (broken at its command, the others closed)")
    print(f"{'loop':9s} {'GM [dB]':>9s} {'PM [deg]':>9s} {'delay margin [s]':>17s} "
          f"{'crossover [rad/s]':>18s}")
    for name, m in a.loops.items():
        print(f"{name:9s} {m.gain_margin_db:9.4g} {m.phase_margin_deg:9.4g} "
              f"{m.delay_margin_s:17.4g} {m.crossover_rad_s:18.4g}")
    for w in a.warnings:
        print(f"warning: {w}")
    return 0
