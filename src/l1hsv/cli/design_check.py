"""``l1hsv design-check``: the design checks of the paper's four L1 loops (Section IV B-E)."""

from __future__ import annotations

import dataclasses

from l1hsv.cli import _common


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "design-check",
        help="L1 design checks of the paper's loops (L1 norm, condition, C(0), delay margin)",
        description=__doc__,
    )
    parser.add_argument("--loop", default="all", metavar="NAME",
                        help="which loop of the design file to check: the paper's are "
                             "pitch, gamma, velocity, altitude; a file of one's own names its "
                             "own (default: all)")
    _common.add_json(parser, "JSON: an object for --loop NAME, an array for --loop all")
    parser.add_argument("--file", default=None,
                        help="an L1 design TOML file instead of the packaged paper designs")
    parser.add_argument("--strict", action="store_true",
                        help="exit 1 when a loop fails its L1 stability condition (for scripts "
                             "and CI; the report is printed either way)")
    parser.set_defaults(run=run)


def _fmt(v: float) -> str:
    return f"{v:.6g}"          # inf and nan as "inf", "nan"


def run(args) -> int:
    from l1hsv.autopilot.l1_designs import load_check_assumptions, load_l1_designs
    from l1hsv.errors import DesignError
    from l1hsv.l1.analysis import design_check

    try:
        designs = load_l1_designs(args.file)
        checks = load_check_assumptions(args.file)
    except DesignError as exc:          # the file itself: the option that names it
        if exc.field == "path":
            raise DesignError("--file", exc.message) from None
        if args.file is None:
            raise
        # a key of the file: say which file, and what it should be
        raise DesignError(f"--file {args.file}: {exc.field}",
                          f"{exc.message} (an L1 design file: a table per loop, as "
                          f"l1hsv's paper_l1.toml)") from None
    names = list(designs) if args.loop == "all" else [args.loop]
    results = []
    for name in names:
        if name not in designs:
            raise DesignError("--loop", f"loop {name!r} is not in the design file: its loops "
                                        f"are {', '.join(designs)} (or all)")
        chk = checks.get(name, {})
        try:
            res = design_check(designs[name], L2=chk.get("L2"), r_max=chk.get("r_max"),
                               x0=chk.get("x0"), gamma_margin=chk.get("gamma_margin", 0.1))
        except DesignError as exc:      # a system built from the loop's design: name the loop
            where = name if args.file is None else f"--file {args.file}: {name}"   # and file
            raise DesignError(where, f"its checks failed: {exc}") from None
        # the fields as they are (inf a float, printed as null by --json and "inf" in the
        # table), not to_dict's strings
        results.append(dataclasses.asdict(res))
    # --strict: the L1 stability condition ||G||_L1 L < 1 is what the design must meet
    code = 1 if args.strict and not all(r["lambda_condition"]["satisfied"] for r in results) \
        else 0
    if args.json:
        # one shape per form of the call: a one-loop file's --loop all had printed an object
        _common.print_json(results if args.loop == "all" else results[0], indent=2)
        return code
    # lambda at omega = 1 and its worst over the omega set, where the condition must hold
    # (the nominal one alone had shown 0.34 beside a warning of a failure at omega_l)
    header = (f"{'loop':9s} {'k_g':>10s} {'C(0)':>8s} {'||G||_L1':>10s} {'L1':>8s} "
              f"{'lambda':>8s} {'lam worst':>9s} {'TDM nom [s]':>12s} {'TDM worst [s]':>14s} "
              f"{'rho_r':>10s}")
    print(header)
    print("-" * len(header))
    for r in results:
        lam = r["lambda_condition"]
        rho = r["bounds"]["rho_r"] if r["bounds"] else float("nan")
        print(f"{r['name']:9s} {_fmt(r['k_g']):>10s} {_fmt(r['C0']):>8s} "
              f"{_fmt(r['G_l1_norm']):>10s} {_fmt(lam['theta_bound_L1']):>8s} "
              f"{_fmt(lam['value']):>8s} {_fmt(lam['value_worst']):>9s} "
              f"{_fmt(r['time_delay_margin_s']):>12s} "
              f"{_fmt(r['time_delay_margin_worst_s']):>14s} {_fmt(rho):>10s}")
    for r in results:
        for w in r["warnings"]:
            print(f"warning [{r['name']}]: {w}")
    return code
