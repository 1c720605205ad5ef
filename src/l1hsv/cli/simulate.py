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


def _common(p):
    p.add_argument("--dt", type=float, default=None, metavar="S",
                   help="integration step [s] (default 0.002)")
    p.add_argument("--out", default="out", metavar="DIR", help="output folder (default ./out)")
    p.add_argument("--autopilot", default=None, metavar="TOML",
                   help="autopilot configuration file (default: the paper's)")
    p.add_argument("--modes", type=int, default=1, metavar="N",
                   help="number of cantilever modes (default 1)")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--json", action="store_true", help="print one JSON object")


def add_parser(sub):
    p = sub.add_parser("simulate", help="simulate one scenario (built-in name or TOML file)")
    p.add_argument("scenario", metavar="SCENARIO_OR_TOML",
                   help="gamma-step, speed-step, altitude-step or a scenario TOML file")
    p.add_argument("--t-final", type=float, default=None, metavar="S",
                   help="run length [s] (default: the scenario's)")
    _common(p)
    p.set_defaults(run=run_simulate)
    p = sub.add_parser("reproduce", help="the paper's three manoeuvres, figures and report.md")
    p.add_argument("--t-final", type=float, default=None, metavar="S",
                   help="run length [s] of each manoeuvre (default 400)")
    _common(p)
    p.set_defaults(run=run_reproduce)


def _start_workers(args) -> list:
    """The figure worker process, started before the heavy imports (none: draw here).

    One worker draws both files of a figure: a second one (PNG and PDF apart) measured no
    faster on two cores, where three processes share them."""
    if args.no_figures:
        return []
    from l1hsv._figure_worker import FigureWorker

    worker = FigureWorker.start()
    return [] if worker is None else [worker]


def _close(workers, *, failed: bool):
    # on an error, leave at once: the worker finishes its current figure (written atomically)
    # and exits on its own
    for w in workers:
        w.close(wait=not failed)


def _run_one(scenario, args, vehicle, autopilot, out_dir: Path, workers):
    """Simulate ``scenario`` and write its data files; its figures are drawn, or being drawn in
    the worker, when this returns (``_finish`` waits for them)."""
    from l1hsv.metrics import scenario_metrics
    from l1hsv.report import save_dataset
    from l1hsv.sim.simulate import DEFAULT_DT, simulate

    dt = DEFAULT_DT if args.dt is None else args.dt
    t0 = time.perf_counter()
    result = simulate(vehicle, autopilot, scenario, dt=dt, t_final=args.t_final)
    wall = time.perf_counter() - t0
    ds = result.dataset
    stem = scenario.name
    figures = None if args.no_figures else _Figures(ds, scenario, out_dir, stem,
                                                    workers[0] if workers else None)
    data_files = save_dataset(ds, out_dir, stem)
    if figures is not None and not workers:
        figures.paths()   # drawn here, now: each scenario's figures exist before the next runs
    metrics = scenario_metrics(ds, scenario) if _has_event(scenario, ds) else {}
    row = {
        "name": scenario.name, "status": result.status, "message": result.message,
        # settling to the command: None when the response does not reach it (then the time it
        # takes to settle to its own final value is settling_time_own_final_s)
        "settling_time_s": _num(metrics.get("settling_time_to_command_s")),
        "settling_time_own_final_s": _num(metrics.get("settling_time_s")),
        "reaches_command": metrics.get("reaches_command"),
        "overshoot_pct": _num(metrics.get("overshoot_pct")),
        "rise_time_s": _num(metrics.get("rise_time_s")),
        "steady_state_error_pct": _num(metrics.get("steady_state_error_pct")),
        "metrics": {k: _num(v) for k, v in metrics.items()},
        "figure_files": [], "figure_worker": False,   # filled in by _finish
        "data_files": [str(f) for f in data_files],
        "wall_time_s": wall, "engine_time_s": result.wall_time_s,
        "real_time_factor": float(ds.attrs["t_simulated_s"]) / wall if wall > 0 else None,
        "dt_s": dt, "projection_clips": int(ds.attrs["projection_clips"]),
    }
    return result, metrics, data_files, row, figures


class _Figures:
    """One scenario's figures, drawn in the worker when there is one, else here; ``paths()``
    returns them once written. A worker that dies, before or after the job reached it, is
    replaced by drawing here (nothing is lost; it says so on stderr)."""

    def __init__(self, ds, scenario, out_dir, stem, worker):
        from l1hsv.errors import WorkerError
        from l1hsv.plots import figure_data  # matplotlib itself only inside render

        self.data, self.out_dir, self.stem = figure_data(ds, scenario), out_dir, stem
        self.worker, self.in_worker, self._paths = worker, False, None
        if worker is not None:
            try:
                worker.submit(self.data, out_dir, stem)
                self.in_worker = True
            except WorkerError as exc:
                self._lost(exc)

    def paths(self) -> list[Path]:
        from l1hsv.errors import WorkerError
        from l1hsv.plots import render

        if self._paths is None and self.in_worker:
            try:
                self._paths = self.worker.result()
            except WorkerError as exc:
                self._lost(exc)
        if self._paths is None:
            self._paths = render(self.data, self.out_dir, stem=self.stem)
        return self._paths

    def _lost(self, exc):
        from l1hsv._io import remove_partial

        self.in_worker = False
        for fmt in self.worker.formats:
            remove_partial(Path(self.out_dir) / f"{self.stem}.{fmt}")
        try:     # a note only: a closed or broken stderr must not cost the files
            sys.stderr.write(f"l1hsv: {exc}; drawing its figures in the main process\n")
            sys.stderr.flush()
        except (OSError, ValueError, AttributeError):
            pass


def _finish(row, figures: _Figures | None):
    files = [] if figures is None else figures.paths()
    row["figure_files"] = [str(f) for f in files]
    row["figure_worker"] = figures is not None and figures.in_worker
    return files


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
    from l1hsv.vehicle.model import Vehicle

    if args.dt is not None and not (math.isfinite(args.dt) and 0 < args.dt <= 0.02):
        raise ParameterError("--dt", f"must be in (0, 0.02] s, got {args.dt:g}")
    if args.t_final is not None and not (math.isfinite(args.t_final) and args.t_final > 0):
        raise ParameterError("--t-final", f"must be a positive time in s, got {args.t_final:g}")
    out_dir = Path(args.out)
    if out_dir.exists() and not out_dir.is_dir():
        raise ParameterError("--out", f"{str(out_dir)!r} exists and is not a folder")
    vehicle = Vehicle.paper(args.modes)
    autopilot = load_autopilot(args.autopilot)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        probe = out_dir / ".l1hsv-write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise ParameterError("--out", f"cannot write to {str(out_dir)!r}: {exc.strerror}") from exc
    return vehicle, autopilot, out_dir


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


def run_simulate(args) -> int:
    workers = _start_workers(args)   # first, so that the fork copies a small process
    try:
        from l1hsv.scenarios import load_scenario

        scenario = load_scenario(args.scenario)
        vehicle, autopilot, out_dir = _setup(args)
        result, metrics, data_files, row, figures = _run_one(scenario, args, vehicle, autopilot,
                                                             out_dir, workers)
        figure_files = _finish(row, figures)
    except BaseException:
        _close(workers, failed=True)
        raise
    _close(workers, failed=False)
    if args.json:
        print(json.dumps(row))
    else:
        _print_row(row)
        for f in [*figure_files, *data_files]:
            print(f"  wrote {f}")
    return 0 if result.ok else 1


def run_reproduce(args) -> int:
    workers = _start_workers(args)
    try:
        from l1hsv.report import ReportEntry, write_report
        from l1hsv.scenarios import BUILTIN

        vehicle, autopilot, out_dir = _setup(args)
        runs = []
        for name in ("gamma-step", "speed-step", "altitude-step"):
            # each scenario's figures are drawn (in the worker) while the next one simulates
            scenario = BUILTIN[name]
            runs.append((scenario, *_run_one(scenario, args, vehicle, autopilot, out_dir,
                                             workers)))
            if not args.json:
                _print_row(runs[-1][4])
        rows, entries = [], []
        for scenario, result, metrics, data_files, row, figures in runs:
            rows.append(row)
            entries.append(ReportEntry(scenario, result.dataset, figures=_finish(row, figures),
                                       data_files=data_files, metrics=metrics))
    except BaseException:
        _close(workers, failed=True)
        raise
    _close(workers, failed=False)
    report = write_report(entries, out_dir)
    if args.json:
        print(json.dumps({"scenarios": rows, "report": str(report)}))
    else:
        print(f"report: {report}")
    return 0 if all(r["status"] == "ok" for r in rows) else 1
