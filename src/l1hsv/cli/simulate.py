"""``l1hsv simulate`` and ``l1hsv reproduce``.

``simulate SCENARIO_OR_TOML`` runs one scenario (a built-in name or a TOML file) and writes its
figures (PNG, PDF) and data (netCDF, CSV) to ``--out``; ``reproduce`` runs the paper's three
manoeuvres and writes ``report.md`` beside them. Only argparse is imported at module level.
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

from l1hsv._io import RunFolder
from l1hsv._signals import held
from l1hsv.cli import _common


def _common_options(p):
    p.add_argument("--dt", type=float, default=None, metavar="S",
                   help="integration step [s] (default 0.002)")
    p.add_argument("--out", default="out", metavar="DIR", help="output folder (default ./out)")
    _common.add_autopilot(p)
    _common.add_modes(p)
    _common.add_atmosphere(p)
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--max-steps", type=int, default=None, metavar="N",
                   help="refuse a run of more steps than this (default 1e8, about a minute)")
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
    _common_options(p)
    p.set_defaults(run=run_reproduce)


def _run_one(scenario, args, autopilot, folder):
    """Simulate ``scenario``, write its data files and figures into the run folder's staging
    area; returns (result, metrics, data files, figure files, JSON row), the paths final."""
    from l1hsv.metrics import scenario_metrics
    from l1hsv.report import save_dataset
    from l1hsv.sim.simulate import DEFAULT_DT, simulate

    dt = DEFAULT_DT if args.dt is None else args.dt
    vehicle = _common.vehicle(args, scenario.start.altitude_m)
    t0 = time.perf_counter()
    limit = {} if args.max_steps is None else {"max_steps": args.max_steps}
    with held():    # compiled code (loaded, compiled, run) is never interrupted midway
        result = simulate(vehicle, autopilot, scenario, dt=dt, t_final=args.t_final, **limit)
    wall = time.perf_counter() - t0
    ds = result.dataset
    data_files = save_dataset(ds, folder.stage, scenario.name, csv=args.csv)
    figure_files = []
    if not args.no_figures:
        from l1hsv.plots import figure_data, render  # matplotlib only inside render

        figure_files = render(figure_data(ds, scenario), folder.stage, stem=scenario.name)
    data_files = [folder.final(f) for f in data_files]
    figure_files = [folder.final(f) for f in figure_files]
    metrics = scenario_metrics(ds, scenario) if _has_event(scenario, ds) else {}
    row = {
        "name": scenario.name, "status": str(result.status),
        "cause": None if result.cause is None else str(result.cause),
        "t_fail_s": result.t_fail_s, "failed_state": result.failed_state,
        "t_stiff_s": result.t_stiff_s, "safe_dt_s": result.safe_dt_s,
        "message": result.message,
        "autopilot": autopilot.controller, "atmosphere": vehicle.atmosphere.name,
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
        "wall_time_s": wall, "engine_time_s": result.wall_time_s,
        "real_time_factor": float(ds.attrs["t_simulated_s"]) / wall if wall > 0 else None,
        "dt_s": dt, "projection_clips": int(ds.attrs["projection_clips"]),
    }
    return result, metrics, data_files, figure_files, row


def _has_event(scenario, ds) -> bool:
    t = scenario.event_time_s()
    return math.isfinite(t) and float(ds.time[0]) <= t < float(ds.time[-1])


def _num(v):
    if isinstance(v, bool) or v is None:
        return v
    if isinstance(v, (int, float)):
        return None if isinstance(v, float) and not math.isfinite(v) else v
    return v


def _setup(args):
    from l1hsv.autopilot.config import load_autopilot
    from l1hsv.errors import ParameterError

    _common.check_dt(args.dt)
    if args.t_final is not None and not (math.isfinite(args.t_final) and args.t_final > 0):
        raise ParameterError("--t-final", f"must be a positive time in s, got {args.t_final:g}")
    if not str(args.out).strip():
        raise ParameterError("--out", "must name a folder, got ''")
    out_dir = Path(args.out)
    if out_dir.exists() and not out_dir.is_dir():
        raise ParameterError("--out", f"{str(out_dir)!r} exists and is not a folder")
    if not 1 <= args.modes <= 8:
        raise ParameterError("--modes", f"must be 1..8, got {args.modes}")
    autopilot = load_autopilot(args.autopilot)
    folder = RunFolder(out_dir, " ".join(["l1hsv", *sys.argv[1:]]))
    try:
        folder.open()     # the staging folder, now that every input is valid
    except OSError as exc:
        folder.abandon()
        raise ParameterError("--out", f"cannot write to {str(out_dir)!r}: {exc.strerror}") from exc
    return autopilot, folder


def _print_row(row):
    sse = row["steady_state_error_pct"]
    own = _fmt(row["settling_time_own_final_s"])
    if not row["metrics"]:
        settle = "no command change inside the run"
    elif row.get("reaches_command"):
        settle = f"settling {_fmt(row['settling_time_s']):>6} s"
    else:
        settle = f"does not reach the command (settles on its own final value in {own} s)"
    print(f"{row['name']:15s} {row['status']:9s} {settle}"
          f"  overshoot {_fmt(row['overshoot_pct'])} %  steady-state error {_fmt(sse)} %"
          f"  wall {row['wall_time_s']:.2f} s ({row['real_time_factor']:.0f}x real time)")
    if row["status"] != "ok":
        print(f"  {row['message']}")


def _fmt(v):
    return "n/a" if v is None else f"{v:.3g}"


def _step_too_long(rows, dt) -> None:
    """A run that diverged after the step check marked it died of its step: say so as the one
    error of the command (its files are written: they show what happened)."""
    from l1hsv.errors import ParameterError

    for row in rows:
        if (row["status"] == "diverged" and row["t_stiff_s"] is not None
                and row["t_stiff_s"] <= row["t_fail_s"]):
            raise ParameterError("--dt", f"{dt:g} s is too long for this closed loop: from "
                                         f"t = {row['t_stiff_s']:.4g} s its adaptive laws "
                                         f"outran the step, and {row['name']} diverged at "
                                         f"t = {row['t_fail_s']:.4g} s; run again with a "
                                         f"shorter step (e.g. --dt {dt / 2:g})")


def run_simulate(args) -> int:
    from l1hsv.scenarios import load_scenario

    scenario = load_scenario(args.scenario)
    autopilot, folder = _setup(args)
    with folder:
        result, _, data_files, figure_files, row = _run_one(scenario, args, autopilot, folder)
        folder.commit()
    if args.json:
        print(json.dumps(row))
    else:
        _print_row(row)
        for f in [*figure_files, *data_files]:
            print(f"  wrote {f}")
    _step_too_long([row], row["dt_s"])
    return 0 if result.ok else 1


def run_reproduce(args) -> int:
    from l1hsv.report import ReportEntry, write_report
    from l1hsv.scenarios import BUILTIN

    autopilot, folder = _setup(args)
    rows, entries = [], []
    with folder:
        for name in ("gamma-step", "speed-step", "altitude-step"):
            scenario = BUILTIN[name]
            result, metrics, data_files, figure_files, row = _run_one(scenario, args,
                                                                      autopilot, folder)
            rows.append(row)
            entries.append(ReportEntry(scenario, result.dataset, figures=figure_files,
                                       data_files=data_files, metrics=metrics))
            if not args.json:
                _print_row(row)
        report = folder.final(write_report(entries, folder.stage, links_to=folder.path))
        folder.commit()
    if args.json:
        print(json.dumps({"scenarios": rows, "report": str(report)}))
    else:
        print(f"report: {report}")
    _step_too_long(rows, rows[0]["dt_s"])
    return 0 if all(r["status"] != "diverged" for r in rows) else 1
