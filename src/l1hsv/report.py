"""The run report (``report.md``) and result files (netCDF, CSV), written atomically.

The paper states one number per manoeuvre, a "response time" (Section V), without defining it;
the report shows it beside our 5 % settling time and our 10-90 % rise time so the reader can judge.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from l1hsv._io import atomic_write, write_csv, write_netcdf
from l1hsv.metrics import reason_beyond_status, scenario_metrics
from l1hsv.scenarios import BUILTIN, Scenario
from l1hsv.units import DEG

if TYPE_CHECKING:
    import xarray as xr

#: The paper's response times, Section V (text: "about 170 s", "about 200 s", "about 200 s").
PAPER_RESPONSE_TIME_S = {"gamma-step": 170.0, "speed-step": 200.0, "altitude-step": 200.0}

#: metric-name suffix -> (display suffix, factor) for the report's tables.
_DISPLAY = (("_rad", "_deg", 1.0 / DEG), ("_N_m", "_kN_m", 1e-3), ("_N", "_kN", 1e-3))


@dataclass(frozen=True)
class ReportEntry:
    """One run for the report: its scenario, result, figure files and (optional) metrics,
    computed with :func:`~l1hsv.metrics.scenario_metrics` when left out."""

    scenario: Scenario
    dataset: xr.Dataset = field(repr=False)
    figures: Sequence[Path] = ()
    data_files: Sequence[Path] = ()
    metrics: dict | None = None
    title: str | None = None


def save_dataset(ds, out_dir, stem: str, csv: bool = True) -> tuple[Path, ...]:
    """Write ``<stem>.nc`` (netCDF4, every variable and attribute) of ``ds``, an
    ``xarray.Dataset`` or a :class:`~l1hsv.sim.simulate.SimResult` (written from its log,
    :func:`l1hsv._io.write_netcdf`), and, with ``csv``,
    ``<stem>.csv`` (the variables along ``time`` only, one column each named ``<name>_<unit>``,
    e.g. ``gamma_rad``, ``V_m_s``, ``M_a_N_m``; first column ``time_s``). Returns the paths."""
    from l1hsv._io import check_stem, write_file

    out_dir = Path(out_dir)
    stem = check_stem(stem, "stem")       # never outside out_dir ("../escape"), never hidden
    nc = write_file(lambda p: write_netcdf(ds, p), out_dir / f"{stem}.nc", "out_dir")
    if not csv:
        return (nc,)
    return nc, write_file(lambda p: write_csv(ds, p), out_dir / f"{stem}.csv", "out_dir")


def _fmt(value) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return "NaN" if math.isnan(value) else f"{value:.5g}"
    return str(value)


def _display(key: str, value):
    if isinstance(value, float) and not isinstance(value, bool):
        for suffix, new, factor in _DISPLAY:
            if key.endswith(suffix):
                return key[: -len(suffix)] + new, value * factor
    return key, value


def _paper_time(scenario: Scenario) -> float | None:
    """The paper's number, only for a scenario identical to the built-in of that name."""
    builtin = BUILTIN.get(scenario.name)
    if builtin is not None and builtin == scenario:
        return PAPER_RESPONSE_TIME_S.get(scenario.name)
    return None


def _section(entry: ReportEntry, out_dir: Path) -> list[str]:
    s, ds = entry.scenario, entry.dataset
    m = entry.metrics if entry.metrics is not None else scenario_metrics(ds, s)
    paper = _paper_time(s)
    lines = [f"## {entry.title or s.name}", ""]
    if s.description:
        lines += [s.description, ""]
    status = f"- status: **{ds.attrs.get('status', 'ok')}** {ds.attrs.get('message', '')}"
    t_run = float(ds.attrs.get("t_final_s", s.t_final_s))
    # the event from the scenario (a run ending before it had read "event at nan s")
    t_event = m.get("t_step_s", s.event_time_s())
    event = ("no event (no command moves)" if math.isnan(t_event) else
             f"event at {t_event:g} s" + (" (after the run's end)" if t_event >= t_run else ""))
    lines += [status.rstrip(),
              f"- primary channel: {s.primary}, outer loop: {s.outer}, {event}, run "
              f"{t_run:g} s"]
    wall = ds.attrs.get("wall_time_s")
    if wall is not None:
        sim = float(ds["time"].values[-1] - ds["time"].values[0])
        rtf = sim / float(wall) if float(wall) > 0 else math.inf
        lines.append(f"- wall time {float(wall):.3g} s for {sim:g} s simulated: "
                     f"real-time factor {rtf:.3g}")
    if not m:
        lines += ["- no command change inside the run: no step metrics", ""]
        return lines + _links(entry, out_dir)
    # the run's status line gives its message: the note adds what the metrics say beyond it
    note = reason_beyond_status(m.get("reason"), str(ds.attrs.get("status", "ok")),
                                str(ds.attrs.get("message", "")))
    if note:
        lines.append(f"- note: {note}")
    lines += ["", "| metric | this run | paper (Section V) |", "| --- | --- | --- |"]
    paper_cell = "-" if paper is None else f"response time about {paper:g} s"
    to_cmd = m.get("settling_time_to_command_s")
    cell = (_fmt(to_cmd) if m.get("reaches_command")
            else "does not reach the command")
    lines.append(f"| settling_time_to_command_s | {cell} | {paper_cell} |")
    for key in ("settling_time_s", "rise_time_s"):
        label = "settling_time_own_final_s" if key == "settling_time_s" else key
        lines.append(f"| {label} | {_fmt(m.get(key))} | - |")
    skip = {"settling_time_s", "settling_time_to_command_s", "rise_time_s", "scenario",
            "primary", "channel", "reason"}
    for key, value in m.items():
        if key in skip:
            continue
        k, v = _display(key, value)
        lines.append(f"| {k} | {_fmt(v)} | - |")
    lines.append("")
    return lines + _links(entry, out_dir)


def _links(entry: ReportEntry, out_dir: Path) -> list[str]:
    s = entry.scenario
    lines = []
    links = [Path(os.path.relpath(Path(p), out_dir)).as_posix() for p in entry.figures]
    for link in links:
        if link.endswith(".png"):
            lines += [f"![{s.name}]({link})", ""]
    if links:
        lines.append("Figures: " + ", ".join(f"[{Path(x).name}]({x})" for x in links))
    data = [Path(os.path.relpath(Path(p), out_dir)).as_posix() for p in entry.data_files]
    if data:
        lines.append("Data: " + ", ".join(f"[{Path(x).name}]({x})" for x in data))
    lines.append("")
    return lines


def write_report(entries: Iterable[ReportEntry], out_dir, *,
                 title: str = "l1hsv: the paper's Section V manoeuvres", links_to=None) -> Path:
    """Write ``out_dir/report.md``: per entry its status, metrics beside the paper's response
    time, wall time and real-time factor (from ``ds.attrs["wall_time_s"]``), links to figures and
    data (relative to ``links_to``, default ``out_dir``: where the report will be read), and
    which runs it covers. Returns the path."""
    out_dir = Path(out_dir)
    link_dir = Path(links_to) if links_to is not None else out_dir
    entries = list(entries)
    lines = [f"# {title}", "",
             "The paper (Section V) gives one \"response time\" per manoeuvre without defining "
             "it; it is shown beside our 5 % settling time to the command (band: 5 % of the "
             "command step around the final command); the settling time to the response's own "
             "final value (the mean of the last 5 % of the run) is listed too. Definitions: "
             "`docs/scenarios.md`. Angles in deg, forces in kN in these tables.", ""]
    covered = "; ".join(e.title or e.scenario.name for e in entries)
    lines += [f"This report covers the runs written with it: {covered}. `manifest.json` "
              "beside it names every file of the run with its size and SHA-256.", ""]
    for entry in entries:
        lines += _section(entry, link_dir)
    text = "\n".join(lines)
    return atomic_write(out_dir / "report.md", lambda p: Path(p).write_text(text))
