"""Figures like the paper's Figs. 2-4, drawn from a result Dataset only (command dashed, response
solid).

Two steps: :func:`figure_data` takes what a figure shows out of a result into a
:class:`FigureData` (numpy arrays and strings: picklable, no matplotlib), and :func:`render` draws
it and writes the files; :func:`plot_scenario` does both. This module imports matplotlib only
inside :func:`render` and nothing heavier than numpy at its top, so a command that draws no
figure never pays for matplotlib's import.

Drawing uses ``matplotlib.figure.Figure`` directly (Agg canvas, no pyplot, no global state, no
``show``); files are written to a temporary name in the target directory and renamed, so a
reader never sees a half-written figure.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from l1hsv._io import atomic_write_file
from l1hsv._signal import DEFAULT_FLEX_FREQUENCY_HZ, moving_average_residual
from l1hsv.errors import L1HSVError, ParameterError
from l1hsv.metrics import CHANNEL_VARS, SETTLING_BAND, scenario_metrics
from l1hsv.units import DEG, FT

if TYPE_CHECKING:
    import xarray as xr
    from matplotlib.figure import Figure

    from l1hsv.scenarios import Scenario

_DEG = 1.0 / DEG
#: (response, command or None, scale to display unit, label) per panel, the paper's order.
PANELS = (
    ("gamma", "gamma_cmd", _DEG, r"$\gamma$ [deg]"),
    ("theta", "theta_cmd", _DEG, r"$\theta$ [deg]"),
    ("q", None, _DEG, "q [deg/s]"),
    ("delta_e", "delta_e_cmd", _DEG, r"$\delta_e$ [deg]"),
    ("V", "V_cmd", 1.0, "V [m/s]"),
    ("T", None, 1e-3, "T [kN]"),
    ("h", "h_cmd", 1.0 / FT, "h [ft]"),
    ("xi1", None, 1.0, r"$\xi_1$ [m]"),
)


#: Most points a drawn line keeps (min/max per bin beyond that; see :func:`envelope`).
MAX_LINE_POINTS = 4000


def envelope(t: np.ndarray, y: np.ndarray, max_points: int = MAX_LINE_POINTS):
    """``(t, y)`` thinned to about ``max_points`` (at most one more) for drawing without changing
    the picture:
    the samples are cut into ``max_points // 2`` bins and each bin keeps its minimum and its
    maximum, in time order. The drawn envelope of an oscillation faster than a bin (the
    flexible mode over a 400 s run) is kept; plain decimation would alias it. A bin holding a NaN
    keeps it (``argmin``/``argmax`` return a NaN's index), so the line still breaks there."""
    if not (isinstance(max_points, int) and max_points >= 2):
        raise ParameterError("max_points", f"must be an integer >= 2, got {max_points!r}")
    n = t.size
    if n <= max_points:
        return t, y
    per = -(-n // (max_points // 2))      # samples per bin, rounded up
    m = n // per * per
    tb, yb = t[:m].reshape(-1, per), y[:m].reshape(-1, per)
    i_lo, i_hi = np.argmin(yb, axis=1), np.argmax(yb, axis=1)
    idx = np.stack([np.minimum(i_lo, i_hi), np.maximum(i_lo, i_hi)], axis=1)
    tt = np.take_along_axis(tb, idx, axis=1).ravel()
    yy = np.take_along_axis(yb, idx, axis=1).ravel()
    return np.concatenate([tt, t[m:]]), np.concatenate([yy, y[m:]])


def _savefig_named(fig: Figure, path: Path) -> Path:
    """``fig`` written atomically to ``path`` (its format from the suffix), a failure to write
    (a full disk) a :class:`~l1hsv.errors.ParameterError` naming the file (``out_dir``)."""
    path = Path(path)
    return atomic_write_file(path, lambda tmp: fig.savefig(tmp, format=path.suffix.lstrip("."),
                                                           dpi=150), "out_dir")


def zoom_window(ds: xr.Dataset, t_step_s: float, width_s: float = 5.0) -> tuple[float, float]:
    """A ``width_s`` window after ``t_step_s`` around the largest flexible oscillation of
    ``delta_e`` (its residual about a one-period moving average; see :mod:`l1hsv.metrics`),
    starting 1 s before that peak; ``[t_step_s, t_step_s + width_s]`` if it cannot be found."""
    t = np.asarray(ds["time"].values, float)
    delta_e = np.asarray(ds["delta_e"].values, float) if "delta_e" in ds else None
    f = float(ds.attrs.get("flex_frequency_hz", DEFAULT_FLEX_FREQUENCY_HZ))
    return _zoom(t, delta_e, f, t_step_s, width_s)


def _zoom(t, delta_e, f_flex_hz, t_step_s, width_s=5.0):
    t_end = float(t[-1])
    default = (t_step_s, min(t_step_s + width_s, t_end))
    if delta_e is None:
        return default
    keep = t >= t_step_s
    tc, res = moving_average_residual(t[keep], delta_e[keep], 1.0 / f_flex_hz)
    if res.size == 0 or not np.all(np.isfinite(res)) or np.max(np.abs(res)) == 0.0:
        return default
    t0 = max(t_step_s, float(tc[int(np.argmax(np.abs(res)))]) - 1.0)
    t0 = min(t0, max(t_step_s, t_end - width_s))
    return t0, min(t0 + width_s, t_end)


@dataclass(frozen=True)
class FigureData:
    """What one scenario figure shows, as plain data (SI units; :func:`render` converts to the
    display units of :data:`PANELS`).

    ``series`` maps the result variables the panels draw (responses and commands present in the
    result) to arrays along ``time_s``; ``zoom_s`` is the zoom panel's window [s]."""

    time_s: np.ndarray = field(repr=False)
    series: Mapping[str, np.ndarray] = field(repr=False)
    scenario: str
    title: str
    status: str = "ok"
    message: str = ""
    flex_frequency_hz: float = DEFAULT_FLEX_FREQUENCY_HZ
    zoom_s: tuple[float, float] = (0.0, 5.0)
    #: what flew it: autopilot (and law), modes, atmosphere ("" if the result does not say)
    flown_by: str = ""
    #: the primary response's metrics in one line ("" when it has none: no event in the run)
    metrics_text: str = ""
    #: the panel variable of the primary response and the time [s] it settles to the command
    #: (NaN if it does not), marked on that panel
    primary_var: str = ""
    settled_at_s: float = math.nan


def figure_data(ds: xr.Dataset, scenario: Scenario,
                zoom: tuple[float, float] | None = None,
                autopilot: str | None = None, metrics: dict | None = None) -> FigureData:
    """The :class:`FigureData` of a result ``ds`` of ``scenario``. ``zoom`` is the zoom panel's
    time window [s] (default :func:`zoom_window` after the scenario's event, or after the run's
    start when the event is not inside the run); ``autopilot``: its name, shown with the law,
    the modes and the atmosphere the result records (side by side, the printed and the
    corrected autopilot's figures had differed only in their file names); ``metrics``: the
    run's :func:`~l1hsv.metrics.scenario_metrics` when the caller has them (computed here
    otherwise; ``{}``: none)."""
    if "time" not in ds.coords:
        raise ParameterError("ds.time", "the result has no 'time' coordinate")
    t = np.asarray(ds["time"].values, float)
    t_step = scenario.event_time_s()
    if math.isnan(t_step) or not t[0] <= t_step < t[-1]:
        t_step = float(t[0])   # no event inside the run: zoom on its start
    if zoom is None:
        zoom = zoom_window(ds, t_step)
    names = {n for panel in PANELS for n in panel[:2] if n is not None}
    names |= {f"{panel[0]}_reference" for panel in PANELS}    # the L1 reference, where logged
    if scenario.outer == "gamma":
        # the altitude is not tracked: its logged "command" is the trim altitude, drawn dashed as
        # a command the vehicle climbed 55,000 ft away from
        names.discard("h_cmd")
    a = ds.attrs
    law = f"{a['controller']} law" if "controller" in a else ""
    flown = ", ".join(x for x in (
        f"autopilot {autopilot}" + (f" ({law})" if law else "") if autopilot else law,
        f"{a['n_modes']} mode(s)" if "n_modes" in a else "",
        f"atmosphere {str(a['atmosphere']).split('(')[0].strip()}" if "atmosphere" in a
        else "") if x)
    text, settled_at = _metrics_text(ds, scenario, metrics)
    return FigureData(
        flown_by=flown, metrics_text=text, settled_at_s=settled_at,
        primary_var=CHANNEL_VARS[scenario.primary][0],
        time_s=t, series={n: np.asarray(ds[n].values, float) for n in sorted(names) if n in ds},
        scenario=scenario.name, title=scenario.description or scenario.name,
        status=str(ds.attrs.get("status", "ok")), message=str(ds.attrs.get("message", "")),
        flex_frequency_hz=float(ds.attrs.get("flex_frequency_hz", DEFAULT_FLEX_FREQUENCY_HZ)),
        zoom_s=(float(zoom[0]), float(zoom[1])))


def _metrics_text(ds, scenario, m=None) -> tuple[str, float]:
    """The primary response's metrics ``m`` (computed if None) as one line (the words of
    ``l1hsv simulate``'s line), and the time [s] it settles to the command (NaN if it does
    not); ("", NaN) when the run has no metrics (its command does not move inside it)."""
    if m is None:
        try:
            m = scenario_metrics(ds, scenario)
        except L1HSVError:
            m = {}
    if not m:
        return "", math.nan

    def pct(key):
        v = m.get(key)
        return "n/a" if v is None or not math.isfinite(v) else f"{v:.3g} %"

    import textwrap

    to_cmd, own = m.get("settling_time_to_command_s"), m.get("settling_time_s")
    at = math.nan
    if m.get("reaches_command") and to_cmd is not None and math.isfinite(to_cmd):
        settle, at = f"settles to the command in {to_cmd:.3g} s", m["t_step_s"] + to_cmd
    elif own is not None and math.isfinite(own):
        settle = (f"does not reach the command (settles on its own final value in "
                  f"{own:.3g} s)")
    elif m.get("status") == "diverged":      # (a run that diverged before its event included)
        settle = "no metrics: the run diverged"
    elif m.get("reason"):                    # a doublet, a run cut short, still moving: why
        settle = "no settling time: " + textwrap.shorten(m["reason"], 140, placeholder=" ...")
    else:
        settle = "does not reach the command (nor settle)"
    head = f"{scenario.primary} after {m['t_step_s']:g} s: {settle}"
    if not (math.isfinite(at) or (own is not None and math.isfinite(own))):
        return head, at           # nothing measured: the reason alone, no n/a figures
    return (f"{head} ({100 * SETTLING_BAND:g} % band), overshoot {pct('overshoot_pct')}, "
            f"steady-state error {pct('steady_state_error_pct')}"), at


def plot_scenario(ds: xr.Dataset, scenario: Scenario, out_dir, *, stem: str | None = None,
                  zoom: tuple[float, float] | None = None) -> list[Path]:
    """Draw the eight response panels and a zoom on the flexible oscillation; write
    ``<stem>.png`` and ``<stem>.pdf`` (stem defaults to the scenario name) into ``out_dir``.

    ``zoom`` is the zoom panel's time window [s] (default :func:`zoom_window` after the
    scenario's event). Missing variables leave their panel empty with a note. Returns the paths.
    """
    return render(figure_data(ds, scenario, zoom), out_dir, stem=stem)


def render(data: FigureData, out_dir, *, stem: str | None = None,
           formats: tuple[str, ...] = ("png", "pdf")) -> list[Path]:
    """Draw ``data`` and write ``<stem>.<format>`` for each of ``formats`` (stem defaults to the
    scenario name) into ``out_dir``, each atomically. Returns the paths."""
    bad = [f for f in formats if f not in ("png", "pdf")]
    if bad or not formats:
        raise ParameterError("formats", f"must be a non-empty selection of 'png' and 'pdf', got "
                             f"{formats!r}")
    from l1hsv._io import check_stem

    stem = check_stem(data.scenario if stem is None else stem, "stem")   # never outside, hidden
    out_dir = Path(out_dir)
    fig = draw(data)
    return [_savefig_named(fig, out_dir / f"{stem}.{ext}") for ext in formats]


def draw(data: FigureData) -> Figure:
    """The figure of ``data`` (an Agg-backed ``matplotlib.figure.Figure``), not yet written."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    t, series = data.time_s, data.series
    zoom = data.zoom_s
    # a fixed layout: constrained layout measured every tick label again for each file
    # (1 s of the 2.5 s a figure took)
    fig = Figure(figsize=(11.0, 11.0))
    fig.subplots_adjust(left=0.09, right=0.92, bottom=0.05, top=0.945, wspace=0.32, hspace=0.35)
    FigureCanvasAgg(fig)
    axes = fig.subplots(5, 2).ravel()
    for ax, (name, cmd, scale, label) in zip(axes, PANELS, strict=False):
        if name in series:
            ax.plot(*envelope(t, series[name] * scale), "-", lw=1.0, color="C0")
        else:
            ax.text(0.5, 0.5, f"{name}: not in result", ha="center", va="center",
                    transform=ax.transAxes)
        if cmd is not None and cmd in series:
            ax.plot(*envelope(t, series[cmd] * scale), "--", lw=1.0, color="C3")
        if f"{name}_reference" in series:
            ref = series[f"{name}_reference"]
            ok = np.isfinite(ref)
            ax.plot(*envelope(t[ok], ref[ok] * scale), ":", lw=1.2, color="k")
        if name == data.primary_var and math.isfinite(data.settled_at_s):
            ax.axvline(data.settled_at_s, ls="-.", lw=0.8, color="0.4")
            ax.annotate("settled", (data.settled_at_s, 0.04), xycoords=("data", "axes fraction"),
                        xytext=(3, 0), textcoords="offset points", fontsize=7, color="0.3")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        ax.ticklabel_format(axis="y", useOffset=False)
    # one time axis for the eight panels, labelled on their bottom row (fewer tick labels to lay
    # out: 13 % of the drawing time)
    for ax in axes[1:8]:
        ax.sharex(axes[0])
    for ax in axes[:6]:
        ax.tick_params(labelbottom=False)
    for ax in axes[6:8]:
        ax.set_xlabel("t [s]")

    # zoom: the flexible-band part of gamma and delta_e (each minus its moving average over one
    # flexible period), so that the oscillation is visible beside the manoeuvre's trend
    ax = axes[8]
    f_flex = data.flex_frequency_hz
    pad = 1.0 / f_flex
    win = (t >= zoom[0] - pad) & (t <= zoom[1] + pad)
    drawn = False
    if "gamma" in series and np.count_nonzero(win) > 3:
        tc, rg = moving_average_residual(t[win], series["gamma"][win], 1.0 / f_flex)
        keep = (tc >= zoom[0]) & (tc <= zoom[1])
        if np.any(keep):
            ax.plot(tc[keep], rg[keep] * _DEG, "-", lw=1.0, color="C0")
            ax.set_ylabel(r"$\gamma$, flexible part [deg]", color="C0")
            ax.ticklabel_format(axis="y", style="sci", scilimits=(-2, 3))
            drawn = True
        if "delta_e" in series:
            tc, rd = moving_average_residual(t[win], series["delta_e"][win], 1.0 / f_flex)
            keep = (tc >= zoom[0]) & (tc <= zoom[1])
            if np.any(keep):
                ax2 = ax.twinx()
                ax2.plot(tc[keep], rd[keep] * _DEG, "-", lw=0.8, color="C2")
                ax2.set_ylabel(r"$\delta_e$, flexible part [deg]", color="C2")
                ax2.ticklabel_format(axis="y", style="sci", scilimits=(-2, 3))
    if not drawn:
        ax.text(0.5, 0.5, "no flexible-band data in the window", ha="center",
                transform=ax.transAxes, fontsize=8)
    ax.set_xlabel(f"t [s], zoom {zoom[0]:.1f}-{zoom[1]:.1f} s (minus a {pad:.2f} s moving "
                  "average)")
    ax.grid(True, alpha=0.3)
    axes[9].axis("off")
    # the message wrapped to the panel (a diverged run's ran off its right edge), at most
    # eight lines
    import textwrap

    lines = textwrap.wrap(data.message, width=72)
    if len(lines) > 8:
        lines = [*lines[:7], textwrap.shorten(" ".join(lines[7:]), width=72, placeholder=" ...")]
    flown = f"{data.flown_by}\n" if data.flown_by else ""
    metrics = "".join(f"{ln}\n" for ln in textwrap.wrap(data.metrics_text, width=72))
    axes[9].text(0.0, 0.95, f"scenario: {data.scenario}\n{flown}{metrics}status: "
                 f"{data.status}\n" + "\n".join(lines),
                 va="top", transform=axes[9].transAxes, fontsize=8)
    # the line styles as one legend under the title (they had been a sentence in the text)
    from matplotlib.lines import Line2D

    fig.legend(handles=[
        Line2D([], [], ls="-", lw=1.0, color="C0", label="response"),
        Line2D([], [], ls="--", lw=1.0, color="C3", label="command"),
        Line2D([], [], ls=":", lw=1.2, color="k", label="L1 reference system of the loop's "
                                                         "design (its promise, whichever law "
                                                         "flew)")],
        loc="upper center", bbox_to_anchor=(0.5, 0.972), ncol=3, fontsize=8, frameon=False)
    # a run that is not plainly ok says so in its title, not only in the small text (a stiff
    # run's figure had read as a clean one)
    fig.suptitle(data.title if data.status == "ok" else f"{data.title} [{data.status}]",
                 y=0.993)
    return fig


def _campaign_panels(df, width: float, height: float):
    """A figure with one panel per scenario of a campaign table: (figure, [(axes, scenario,
    the scenario's runs that completed stable)])."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    scenarios = sorted(df["scenario"].unique())
    fig = Figure(figsize=(width * len(scenarios), height))
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(scenarios), squeeze=False)[0]
    done = df["status"].isin(["ok", "stiff"])
    return fig, [(ax, sc, df[(df["scenario"] == sc) & done])
                 for ax, sc in zip(axes, scenarios, strict=True)]


def _shown(name: str) -> str:
    """A campaign's controller or scenario as a figure names it: a file by its stem
    (``../autopilots/narrow_notch.toml`` -> ``narrow_notch``), a shipped name as it is."""
    return Path(name).stem if str(name).endswith(".toml") else str(name)


def campaign_histograms(df, metric: str, path, label: str | None = None) -> Path:
    """Histograms of ``metric`` (a column of a campaign table; ``label`` its axis label,
    default the column's name) per controller, side by side, one panel per scenario, the runs
    that failed left out; written atomically to ``path``."""
    from matplotlib.ticker import MaxNLocator

    path = Path(path)
    fig, panels = _campaign_panels(df, 5.0, 3.6)
    for ax, sc, sub in panels:
        data = [sub[sub["controller"] == c][metric].dropna().to_numpy()
                for c in sorted(df["controller"].unique())]
        # each controller's count in its label (one without a value read as if it had some)
        labels = [f"{_shown(c)} ({d.size} runs)"
                  for c, d in zip(sorted(df["controller"].unique()), data, strict=True)]
        finite = [d for d in data if d.size]
        if finite:
            lo = min(float(d.min()) for d in finite)
            hi = max(float(d.max()) for d in finite)
            # a spread below a thousandth of the values is drawn as one bar at them: 149.8239 s
            # give or take 1e-6 had been cut into 20 bins, its ticks read "39.2, 40.0" beside
            # an offset "1e-6+1.498239e2" written over the axis label
            least = 1e-3 * max(abs(lo), abs(hi)) or 1.0
            edges = 21
            if hi - lo < least:          # one bin, a thousandth of the values wide, about them
                lo, hi, edges = 0.5 * (lo + hi) - 0.5 * least, 0.5 * (lo + hi) + 0.5 * least, 2
            ax.hist(data, bins=np.linspace(lo, hi, edges), label=labels, alpha=0.8)
        else:                   # no axes drawn around nothing (a 0-1 frame read as data)
            ax.set_axis_off()
            ax.text(0.5, 0.5, f"no successful run has a value\n({label or metric})",
                    ha="center", va="center", transform=ax.transAxes)
        ax.set_title(_shown(sc))
        ax.set_xlabel(label or metric)
        ax.set_ylabel("runs")
        # at most five ticks: values within 0.02 s of each other had run their labels together
        ax.xaxis.set_major_locator(MaxNLocator(nbins=5))
        ax.ticklabel_format(axis="x", useOffset=False)            # the values as they are
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))      # runs are counted
        if finite:
            ax.legend(fontsize=8, loc="best", framealpha=1.0)
    fig.tight_layout()
    return _savefig_named(fig, path)


def campaign_bands(df, dt_s: float, path, ylabels: dict[str, str] | None = None) -> Path:
    """The primary response's 5/50/95 % percentile band per controller against the command, one
    panel per scenario (``ylabels``: each one's axis label, with its unit), over the runs that
    completed; written atomically to ``path``."""
    path = Path(path)
    fig, panels = _campaign_panels(df, 5.5, 3.8)
    for ax, sc, sub in panels:
        cmd = None
        for c in sorted(df["controller"].unique()):
            rows = [np.asarray(v, dtype=float) for v in sub[sub["controller"] == c]["trajectory"]
                    if len(v)]
            if not rows:
                continue
            n = min(len(r) for r in rows)
            Y = np.stack([r[:n] for r in rows])
            t = np.arange(n) * dt_s
            lo, mid, hi = np.percentile(Y, [5, 50, 95], axis=0)
            line = ax.plot(t, mid, label=f"{_shown(c)} (median, {len(rows)} runs)")[0]
            ax.fill_between(t, lo, hi, color=line.get_color(), alpha=0.25, linewidth=0)
            if cmd is None:
                cmd = np.asarray(sub[sub["controller"] == c]["command"].iloc[0], dtype=float)[:n]
        if cmd is not None:
            ax.plot(np.arange(cmd.size) * dt_s, cmd, "k--", linewidth=0.8, label="command")
            ax.legend(fontsize=7)
        else:
            ax.text(0.5, 0.5, "no completed run", ha="center", va="center",
                    transform=ax.transAxes)
        ax.set_title(f"{_shown(sc)}: 5-95 % band")
        ax.set_xlabel("time [s]")
        if ylabels and sc in ylabels:
            ax.set_ylabel(ylabels[sc])
    fig.tight_layout()
    return _savefig_named(fig, path)


def delay_margin_plot(dm, path, hf_cutoff_hz: float) -> Path:
    """The delay-margin study (a ``[delay_margin]`` table's rows): the time-delay margin found
    by simulation against the adaptation gain per controller (a controller without adaptation:
    a horizontal line; the bracket as an error bar; the L1 reference system's analytic margin
    of the pitch loop dashed), and the elevator command's high-frequency RMS without delay;
    written atomically to ``path``."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    path = Path(path)
    fig = Figure(figsize=(10.0, 3.8))
    FigureCanvasAgg(fig)
    ax_m, ax_h = fig.subplots(1, 2)
    g_all = dm["gamma"].dropna()
    span = (float(g_all.min()), float(g_all.max())) if len(g_all) else (1.0, 10.0)
    top = 1.25e3 * max(float(dm["margin_s"].max()), 1e-6)
    marked = False
    for k, (c, sub) in enumerate(dm.groupby("controller", sort=True)):
        color = f"C{k}"
        sub = sub.sort_values("gamma")
        m_ms = 1e3 * sub["margin_s"].to_numpy()
        hi = 1e3 * sub["bracket_hi_s"].to_numpy()
        if sub["gamma"].isna().all():        # no adaptation: one margin
            ax_m.hlines(m_ms[0], *span, colors=color, label=f"{_shown(c)} (no adaptation)")
            ax_h.hlines(sub["delta_e_cmd_hf_rms_rad"].iloc[0] / DEG, *span, colors=color,
                        label=_shown(c))
            continue
        g = sub["gamma"].to_numpy()
        err = np.where(np.isfinite(hi), hi - m_ms, 0.0)
        ax_m.errorbar(g, m_ms, yerr=[np.zeros_like(err), err], marker="o", color=color,
                      capsize=3, label=_shown(c))
        bad = sub["fails_undelayed"].to_numpy(dtype=bool)
        if bad.any():
            ax_m.plot(g[bad], m_ms[bad], "x", color="k", ms=9,
                      label=None if marked else "fails without delay")
            marked = True
        ax_h.plot(g, sub["delta_e_cmd_hf_rms_rad"].to_numpy() / DEG, marker="o", color=color,
                  label=_shown(c))
        a = sub["analytic_pitch_margin_s"].dropna()
        if len(a):
            a_ms = 1e3 * float(a.iloc[0])
            if a_ms <= top:
                ax_m.hlines(a_ms, *span, colors=color, linestyles="--",
                            label=f"{_shown(c)}: reference system, pitch (analytic)")
            else:
                ax_m.plot([], [], ls="--", color=color,
                          label=f"{_shown(c)}: reference system, pitch: {a_ms:.3g} ms (off "
                                f"scale)")
    ax_m.set_ylim(0.0, top)
    for ax in (ax_m, ax_h):
        ax.set_xscale("log")
        ax.set_xlabel("adaptation gain of the pitch loop, Gamma")
        ax.grid(True, which="both", alpha=0.3)
    ax_m.set_ylabel("time-delay margin [ms]")
    ax_m.set_title("largest input delay that stays bounded and tracks")
    hf = dm["delta_e_cmd_hf_rms_rad"].to_numpy(dtype=float)
    if np.any(np.isfinite(hf) & (hf > 0)):
        ax_h.set_yscale("log")
    else:       # every point failed without delay (NaN): a log axis had nothing to scale
        ax_h.text(0.5, 0.5, "no run without delay completed:\nno high-frequency content",
                  ha="center", va="center", transform=ax_h.transAxes, fontsize=9)
    ax_h.set_ylabel(f"elevator command above {hf_cutoff_hz:g} Hz, RMS [deg]")
    ax_h.set_title("high-frequency control, no delay")
    ax_m.legend(fontsize=7)
    ax_h.legend(fontsize=7)
    fig.tight_layout()
    return _savefig_named(fig, path)
