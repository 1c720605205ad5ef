"""``l1hsv simulate`` and ``l1hsv reproduce``.

``simulate SCENARIO_OR_TOML`` runs one scenario (a built-in name or a TOML file) and writes its
figures (PNG, PDF) and data (netCDF, CSV) to ``--out``; ``reproduce`` runs the paper's three
manoeuvres and writes ``report.md`` beside them. Only argparse is imported at module level.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

from l1hsv._io import RESERVED_STEMS, RunFolder, check_stem
from l1hsv._signals import held
from l1hsv.cli import _common

#: simulate's keywords that are options of these commands, by option.
OPTIONS = {"dt": "--dt", "t_final": "--t-final", "max_steps": "--max-steps"}


def _common_options(p, reproduce=False):
    p.add_argument("--dt", type=float, default=None, metavar="S",
                   help="integration step [s] (default 0.002)")
    p.add_argument("--out", default="out", metavar="DIR", help="output folder (default ./out)")
    if reproduce:
        _common.add_autopilot(p, None, "; default: paper-corrected and paper-printed, side by "
                                       "side")
        _common.add_modes(p)
        _common.add_atmosphere(p, None, "; default: frozen for paper-corrected's flight-path "
                                        "step, as the paper's Fig. 2 requires, us76 otherwise")
    else:
        _common.add_autopilot(p)
        _common.add_modes(p)
        _common.add_ei_scale(p)
        _common.add_atmosphere(p)
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--max-steps", type=int, default=None, metavar="N",
                   help="refuse a run of more steps than this (default 100000000: 70 s of "
                        "compiled loop at 0.7 us a step, more on a loaded machine)")
    p.add_argument("--csv", action="store_true",
                   help="also write the time series as CSV (formatting 640,000 numbers costs "
                        "about 0.2 s a run; the netCDF file holds everything)")
    _common.add_json(p)


def add_parser(sub):
    p = sub.add_parser("simulate", help="simulate one scenario (built-in name or TOML file)")
    p.add_argument("scenario", metavar="SCENARIO_OR_TOML",
                   help="gamma-step, speed-step, altitude-step or a scenario TOML file")
    p.add_argument("--t-final", type=float, default=None, metavar="S",
                   help="run length [s] (default: the scenario's)")
    _common_options(p)
    p.set_defaults(run=run_simulate)
    p = sub.add_parser("reproduce", help="the paper's three manoeuvres, figures and report.md")
    p.add_argument("--t-final", type=float, default=None, metavar="S",
                   help="run length [s] of each manoeuvre (default 400)")
    _common_options(p, reproduce=True)
    p.set_defaults(run=run_reproduce)


def _run_one(scenario, args, autopilot, folder, stem=None, atmosphere=None, label=None):
    """Simulate ``scenario``, write its data files and figures (``<stem>.*``, default the
    scenario's name) into the run folder's staging area; returns (result, metrics, data files,
    figure files, JSON row), the paths final."""
    from l1hsv.errors import ParameterError
    from l1hsv.metrics import scenario_metrics
    from l1hsv.report import save_dataset
    from l1hsv.scenarios.scenario import lengthened
    from l1hsv.sim.simulate import DEFAULT_DT, simulate

    dt = DEFAULT_DT if args.dt is None else args.dt
    stem = stem or scenario.name
    if args.t_final is not None and math.isfinite(args.t_final):
        # flown, drawn and measured as lengthened: a step after the file's own t_final_s had
        # been flown but read "no command change inside the run", no metrics
        scenario = lengthened(scenario, args.t_final)
    vehicle = _common.vehicle(args, scenario.start.altitude_m, atmosphere)
    t0 = time.perf_counter()
    limit = {} if args.max_steps is None else {"max_steps": args.max_steps}
    try:
        with held():    # compiled code (loaded, compiled, run) is never interrupted midway
            result = simulate(vehicle, autopilot, scenario, dt=dt, t_final=args.t_final, **limit)
    except ParameterError as exc:       # the option's name, not the keyword's
        if exc.field not in OPTIONS:
            raise
        if exc.field == "t_final" and args.t_final is None:   # the scenario's own length
            raise ParameterError(f"{scenario.name}: t_final_s", exc.message) from None
        raise ParameterError(OPTIONS[exc.field], exc.message) from None
    wall = time.perf_counter() - t0
    # a run that diverged after the step check marked it: is it the step? The same whole run
    # at a shorter step (half of it, and no longer than the default) answers it (it costs a run
    # only when one failed; up to a little past the failure only, a run that diverged later at
    # the shorter step too had been advised that step, and at that one the next)
    halved, dt_check = None, min(dt / 2, DEFAULT_DT)
    if (result.t_fail_s is not None and result.t_stiff_s is not None
            and result.t_stiff_s <= result.t_fail_s):
        # twice the steps at half the step: the limit scaled alike (a --max-steps the run met
        # refused the recheck with an error about a run never asked for)
        again_limit = {k: v * dt / dt_check for k, v in limit.items()}
        with held():
            again = simulate(vehicle, autopilot, scenario, dt=dt_check, t_final=args.t_final,
                             **again_limit)
        # it survives only if it does not diverge at all in its window: diverging later is
        # what a growing mode of the loop itself does at any step (a loop made unstable by a
        # slow servo was blamed on its step, and at each step the next one was advised)
        halved = again.t_fail_s is None
        result.message += (f"; at dt = {dt_check:g} s the whole run completes: the step, not "
                           f"the loop, diverged" if halved else
                           f"; at dt = {dt_check:g} s it diverges as well: most likely the "
                           f"closed loop itself, not the step (a run at a shorter step still "
                           f"tells)")
        # before the files are written: they, the figure and the metrics had kept the
        # question this answers
        result.log.attrs["message"] = result.message
    # the files and the metrics from the result's log; the labelled dataset (xarray, pandas)
    # is built only for the figures or the report
    log = result.log
    metrics = scenario_metrics(result, scenario) if _has_event(scenario, log) else {}
    data_files = save_dataset(result, folder.stage, stem, csv=args.csv)
    figure_files = []
    if not args.no_figures:
        from l1hsv.plots import figure_data, render  # matplotlib only inside render

        # the metrics above, computed once (none: the figure finds why, e.g. a divergence
        # before the event)
        figure_files = render(figure_data(result.dataset, scenario,
                                          autopilot=label or args.autopilot or "paper-l1",
                                          metrics=metrics or None), folder.stage, stem=stem)
    data_files = [folder.final(f) for f in data_files]
    figure_files = [folder.final(f) for f in figure_files]
    row = {
        "name": scenario.name, "stem": stem, "status": str(result.status),
        "cause": None if result.cause is None else str(result.cause),
        "t_fail_s": result.t_fail_s, "failed_state": result.failed_state,
        "t_stiff_s": result.t_stiff_s, "safe_dt_s": result.safe_dt_s,
        "t_mach_out_s": result.t_mach_out_s,
        "t_event_s": _num(scenario.event_time_s()),
        "message": result.message,
        "autopilot": label or args.autopilot, "law": autopilot.controller,
        "atmosphere": vehicle.atmosphere.name,
        # settling to the command: None when the response does not reach it (then the time it
        # takes to settle to its own final value is settling_time_own_final_s)
        "settling_time_s": _num(metrics.get("settling_time_to_command_s")),
        "settling_time_own_final_s": _num(metrics.get("settling_time_s")),
        "reaches_command": metrics.get("reaches_command"),
        "overshoot_pct": _num(metrics.get("overshoot_pct")),
        "rise_time_s": _num(metrics.get("rise_time_s")),
        "steady_state_error_pct": _num(metrics.get("steady_state_error_pct")),
        "metrics": {k: _num(v) for k, v in metrics.items()},
        "figure_files": [str(f) for f in figure_files],
        "data_files": [str(f) for f in data_files],
        # the compiled loop's time, as the dataset's attribute and report.md give it; the
        # whole call (checks, trim, design, packing, the loop, the dataset) beside it
        "wall_time_s": result.wall_time_s, "call_time_s": wall,
        "real_time_factor": (float(log.attrs["t_simulated_s"]) / result.wall_time_s
                             if result.wall_time_s > 0 else None),
        "dt_s": dt, "projection_clips": int(log.attrs["projection_clips"]),
        "survives_at_dt_checked": halved,
        "dt_checked_s": None if halved is None else dt_check,
    }
    return result, metrics, data_files, figure_files, row


def _fmt_rtf(rtf) -> str:
    if rtf is None:
        return "n/a"
    return f"{rtf:,.0f}x" if rtf >= 100 else f"{rtf:.3g}x"


def _has_event(scenario, log) -> bool:
    t = scenario.event_time_s()
    return math.isfinite(t) and float(log.time[0]) <= t < float(log.time[-1])


def _num(v):
    if isinstance(v, bool) or v is None:
        return v
    if isinstance(v, (int, float)):
        return None if isinstance(v, float) and not math.isfinite(v) else v
    return v


def _setup(args):
    from l1hsv.autopilot.config import load_autopilot
    from l1hsv.errors import ParameterError
    from l1hsv.vehicle.modes import MAX_MODES

    _common.check_dt(args.dt)
    if args.max_steps is not None and args.max_steps < 1:
        raise ParameterError("--max-steps", f"must be >= 1, got {args.max_steps}")
    if args.t_final is not None and not (math.isfinite(args.t_final) and args.t_final > 0):
        raise ParameterError("--t-final", f"must be a finite positive time in s, got "
                                          f"{args.t_final:g}")
    out_dir = _common.out_folder(args.out)
    if args.modes is not None and not 1 <= args.modes <= MAX_MODES:
        raise ParameterError("--modes", f"must be from 1 to {MAX_MODES}, got {args.modes}")
    autopilot = load_autopilot(args.autopilot) if args.autopilot is not None else None
    return autopilot, RunFolder(out_dir, " ".join(["l1hsv", *sys.argv[1:]]), field="--out")


def _file_names(stem: str, args) -> list[str]:
    """The files a run of ``stem`` writes (:func:`_run_one`): its netCDF, and its CSV and
    figure when asked for."""
    return [f"{stem}.nc"] + ([f"{stem}.csv"] if args.csv else []) + \
        ([] if args.no_figures else [f"{stem}.png"])


def _open(folder) -> None:
    """Create the staging folder, now that every input is valid: called first thing inside
    ``with folder:``, whose exit removes what it made on any error or interrupt."""
    from l1hsv.errors import ParameterError

    try:
        folder.open()
    except OSError as exc:
        raise ParameterError("--out", f"cannot write to {str(folder.path)!r}: "
                                      f"{exc.strerror}") from exc


def _print_row(row):
    sse = row["steady_state_error_pct"]
    own = row["settling_time_own_final_s"]
    if not row["metrics"] and row["status"] == "diverged" and row.get("t_event_s") is not None \
            and row["t_fail_s"] is not None and row["t_fail_s"] <= row["t_event_s"]:
        settle = f"diverged before the command changed at {row['t_event_s']:g} s"
    elif not row["metrics"]:
        settle = "no command change inside the run"
    elif row.get("reaches_command"):
        settle = f"settling {_fmt(row['settling_time_s'], ' s'):>8}"
    elif own is None and row["status"] != "diverged" and row["metrics"].get("reason"):
        settle = "no settling time (why below)"
    elif own is None:
        settle = "does not reach the command (nor settle)"
    else:
        settle = f"does not reach the command (settles on its own final value in {own:.3g} s)"
    print(f"{row['name']:15s} {row['status']:9s} {settle}"
          f"  overshoot {_fmt(row['overshoot_pct'], ' %')}"
          f"  steady-state error {_fmt(sse, ' %')}"
          f"  wall {row['wall_time_s']:.3g} s ({_fmt_rtf(row['real_time_factor'])} real time)")
    # a note on the run (a limited command, the Mach range left, a stiff step) is printed with
    # it: a gamma command flown limited to 0.5 deg had read as a clean 3 deg step
    shown = row["status"] != "ok" or row.get("t_mach_out_s") is not None or \
        "; " in row["message"]
    if shown:
        print(f"  {row['message']}")
    why = row["metrics"].get("reason")
    if shown:           # the run's message once (the stiff note had been printed twice)
        from l1hsv.metrics import reason_beyond_status

        why = reason_beyond_status(why, row["status"], row["message"])
    if row["metrics"] and own is None and row["status"] != "diverged" and why:
        print(f"  {why}")      # why there is no settling time (a doublet, a run too short)


def _fmt(v, unit=""):
    """``v`` to 3 digits with its unit, or n/a (no unit)."""
    return "n/a" if v is None else f"{v:.3g}{unit}"


def _step_too_long(rows, dt) -> None:
    """A run that diverged after the step check marked it, and that does not diverge at the
    shorter step it was flown again at (``dt_checked_s``), died of its step: say so as the one
    error of the command, advising that step (its files are written: they show what happened).
    One that diverges there too is reported as the loop's own (exit 1)."""
    from l1hsv.errors import ParameterError

    for row in rows:
        if row["status"] == "diverged" and row.get("survives_at_dt_checked"):
            raise ParameterError("--dt", f"{dt:g} s is too long for this closed loop: from "
                                         f"t = {row['t_stiff_s']:.4g} s its adaptive laws "
                                         f"outran the step, and {row['name']} diverged at "
                                         f"t = {row['t_fail_s']:.4g} s; at --dt "
                                         f"{row['dt_checked_s']:g} the whole run completes: "
                                         f"run again with that step")


def _in_file(exc, scenario: str):
    """``exc`` naming the scenario file it is about (a built-in, or a message that names the
    file already, as it is)."""
    from l1hsv.errors import ParameterError
    from l1hsv.scenarios import BUILTIN

    if scenario in BUILTIN or str(scenario) in exc.message:
        return exc
    return ParameterError(exc.field, f"{exc.message} (in {scenario})")


def run_simulate(args) -> int:
    from l1hsv.errors import ParameterError
    from l1hsv.scenarios import load_scenario

    _common.announce_compiles()
    scenario = load_scenario(args.scenario)
    try:                                      # its files are named after it
        check_stem(scenario.name, "name", RESERVED_STEMS)
    except ParameterError as exc:             # a file's name named with the file
        raise _in_file(exc, args.scenario) from None
    autopilot, folder = _setup(args)
    folder.preflight(_file_names(scenario.name, args))    # before the run, not after it
    with folder:
        _open(folder)
        try:
            result, _, data_files, figure_files, row = _run_one(scenario, args, autopilot,
                                                                folder)
        except ParameterError as exc:
            # a scenario file's command refused at the run (outside the envelope) names the
            # file, as its other errors do
            if exc.field.startswith(("commands.", "start")):
                raise _in_file(exc, args.scenario) from None
            raise
        folder.commit()
    if args.json:
        _common.print_json(row)
    else:
        _print_row(row)
        for f in [*figure_files, *data_files]:
            print(f"  wrote {f}")
    _step_too_long([row], row["dt_s"])
    return 0 if result.ok else 1


def run_reproduce(args) -> int:
    from l1hsv.autopilot.config import SHIPPED, load_autopilot
    from l1hsv.errors import ParameterError
    from l1hsv.report import ReportEntry, write_report
    from l1hsv.scenarios import BUILTIN

    _common.announce_compiles()
    chosen, folder = _setup(args)
    if chosen is None:          # both, side by side, the corrected one first
        plan = [("paper-corrected", load_autopilot("paper-corrected")),
                ("paper-printed", load_autopilot("paper-printed"))]
    elif args.autopilot in SHIPPED:
        plan = [("paper-printed" if args.autopilot == "paper-l1" else args.autopilot, chosen)]
    else:       # a file: its stem, marked as a file's where it is a shipped name (a file
        stem = Path(args.autopilot).stem    # paper-corrected.toml had been labelled, and
        plan = [(f"{stem}-file" if stem in SHIPPED else stem, chosen)]  # flown, as the shipped)
    for label, _ in plan:                     # the files are named after the label
        check_stem(label, "--autopilot")
    rows, entries = [], []
    runs = []                   # (label, autopilot, scenario name, atmosphere, file stem)
    for label, autopilot in plan:
        for name in ("gamma-step", "speed-step", "altitude-step"):
            atm = args.atmosphere or ("frozen" if label == "paper-corrected"
                                      and name == "gamma-step" else "us76")
            runs.append((label, autopilot, name, atm,
                         f"{label}-{name}" + ("-frozen" if atm == "frozen" else "")))
    # what the folder would refuse at the end, refused before the six runs are flown
    folder.preflight([n for *_, stem in runs for n in _file_names(stem, args)] + ["report.md"])
    with folder:
        _open(folder)
        for label, autopilot, name, atm, stem in runs:
            scenario = BUILTIN[name]
            try:
                result, metrics, data_files, figure_files, row = _run_one(
                    scenario, args, autopilot, folder, stem=stem, atmosphere=atm,
                    label=label)
            except ParameterError as exc:   # which of the six runs refused it
                raise ParameterError(exc.field, f"{label} on {name}: {exc.message}") \
                    from None
            rows.append(row)
            entries.append(ReportEntry(scenario, result.dataset, figures=figure_files,
                                       data_files=data_files, metrics=metrics,
                                       title=f"{label}: {name} ({atm} atmosphere)"))
            if not args.json:
                print(f"{label:16s}", end=" ")
                _print_row(row)
        report = folder.final(write_report(entries, folder.stage, links_to=folder.path))
        folder.commit()
    if args.json:
        _common.print_json({"scenarios": rows, "report": str(report)})
    else:
        print(f"report: {report}")
    _step_too_long(rows, rows[0]["dt_s"])
    return 0 if all(r["status"] != "diverged" for r in rows) else 1
