"""The campaign's report: success rate per controller and scenario with a 95 % interval, the
spread of the metrics, and the dispersed parameters that most explain the failures and the
spread (Spearman rank correlation)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

#: A run counts as a success when it completes stable (the step check's "stiff" mark included).
SUCCESS = ("ok", "stiff")
#: The report's sensitivity table shows this many quantities per controller and scenario.
TOP_FACTORS = 5


def wilson_interval(k: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """The Wilson score interval of a proportion k/n (95 % with the default z)."""
    if n == 0:
        return (math.nan, math.nan)
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return (max(0.0, c - h), min(1.0, c + h))


def summary(df, dt_s: float | None = None) -> list[dict]:
    """One entry per (controller, scenario): runs, successes, rate and its 95 % interval, the
    runs flown at a step below the campaign's ``dt_s`` (default: the table's longest), and the
    5/50/95 percentiles of the settling time, overshoot, steady-state and reference errors
    over the successful runs that have a value, and (``<metric>_n``) how many have one."""
    out = []
    if dt_s is None and "dt_used_s" in df and len(df):
        dt_s = float(df["dt_used_s"].max())
    for (c, s), g in df.groupby(["controller", "scenario"], sort=True):
        ok = g[g["status"].isin(SUCCESS)]
        lo, hi = wilson_interval(len(ok), len(g))
        row = {"controller": c, "scenario": s, "runs": len(g), "success": len(ok),
               "rate": len(ok) / len(g), "rate_lo": lo, "rate_hi": hi,
               "reached": int(ok["settling_time_to_command_s"].notna().sum()),
               "smaller_step": int((g["dt_used_s"] < dt_s).sum())
               if "dt_used_s" in g else 0}
        for m in ("settling_time_to_command_s", "overshoot_pct", "steady_state_error_pct",
                  "reference_error_pct"):
            v = ok[m].dropna().to_numpy() if m in ok else np.array([])
            row[m] = tuple(float(x) for x in np.percentile(v, [5, 50, 95])) if v.size else None
            row[f"{m}_n"] = int(v.size)          # the runs with a value: the percentiles' own
        out.append(row)
    return out


def sensitivities(df) -> list[dict]:
    """Spearman rank correlation of each dispersed factor with failure (1 failed, 0 not) and
    with the settling time of the successful runs, per controller and scenario."""
    from scipy.stats import spearmanr

    factors = [c for c in df.columns if c.startswith(("factor_", "value_"))]
    out = []
    for (c, s), g in df.groupby(["controller", "scenario"], sort=True):
        fail = (~g["status"].isin(SUCCESS)).astype(float).to_numpy()
        ok = g[g["status"].isin(SUCCESS)]
        for f in factors:
            x = g[f].to_numpy()
            if np.ptp(x) == 0:              # not dispersed here (a fixed value)
                continue
            r_fail = (float(spearmanr(x, fail).statistic)
                      if len(g) > 2 and 0 < fail.sum() < len(g) else math.nan)
            st = ok["settling_time_to_command_s"].to_numpy()
            m = np.isfinite(st)
            r_set = (float(spearmanr(ok[f].to_numpy()[m], st[m]).statistic)
                     if m.sum() > 2 and np.ptp(st[m]) > 0 else math.nan)
            out.append({"controller": c, "scenario": s,
                        "factor": f.removeprefix("factor_").removeprefix("value_"),
                        "rho_failure": r_fail, "rho_settling": r_set})
    return out


def _f(v, fmt="{:.3g}"):
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else fmt.format(v)


def _delay_margin_lines(campaign, dm, out: Path, figures: bool) -> list[str]:
    from l1hsv.studies.delay_margin import HF_CUTOFF_HZ

    spec = campaign.delay_margin
    if dm.empty:                  # --only flies Monte Carlo draws alone (a KeyError before)
        return ["", "## Time-delay margin by simulation", "",
                "No point of the study is in this folder yet: `--only` flies Monte Carlo draws "
                "alone; a run without it (or `--resume`) flies the study."]
    lines = ["", "## Time-delay margin by simulation", "",
             f"Scenario {spec.scenario}, delays on {', '.join(spec.channels)}, dt = "
             f"{spec.dt_s:g} s, {spec.modes} mode(s), atmosphere {spec.atmosphere}: the largest "
             f"delay at which a run stays bounded (its pitch-rate oscillation at the end below "
             f"half of what it was after the step) and tracks (over its last "
             f"{100 * spec.final_fraction:g} % settled within {spec.track_tol_pct:g} % of the "
             f"command step, and no further from the command than without delay by more than "
             f"that), by bisection to {1e3 * spec.resolution_s:g} ms (bracket: [passes, fails]; "
             f"docs/campaigns.md). Gamma is the pitch "
             f"loop's adaptation gain, the other loops scaled alike. *Analytic*: the time-delay "
             f"margin of the pitch loop's L1 reference system (`l1hsv design-check`). *HF*: "
             f"RMS of the elevator command above {HF_CUTOFF_HZ:g} Hz without delay. *Marked "
             f"stiff*: the search's completed runs whose adaptive laws outran the step "
             f"somewhere (their verdict is the integrator's as much as the loop's).", "",
             "| controller | Gamma | margin [ms] | bracket [ms] | analytic, pitch [ms] | "
             "HF [deg] | runs | marked stiff |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    from l1hsv.units import DEG

    for _, r in dm.sort_values(["controller", "gamma"]).iterrows():
        g = "-" if math.isnan(r["gamma"]) else f"{r['gamma']:.3g}"
        hi = "inf" if math.isinf(r["bracket_hi_s"]) else f"{1e3 * r['bracket_hi_s']:.3g}"
        lines.append(f"| {r['controller']} | {g} | {1e3 * r['margin_s']:.3g} | "
                     f"[{1e3 * r['bracket_lo_s']:.3g}, {hi}] | "
                     f"{_f(1e3 * r['analytic_pitch_margin_s'])} | "
                     f"{_f(r['delta_e_cmd_hf_rms_rad'] / DEG)} | {len(r['eval_delays_s'])} | "
                     f"{int(r['stiff_runs'])} |")
    refused = [(r["controller"], r["gamma"], r["message"]) for _, r in dm.iterrows()
               if isinstance(r.get("message"), str) and r["message"]]
    if refused:
        lines += ["", "Runs that could not be flown (a margin found from them is none):", ""]
        lines += [f"- {c}, Gamma {'-' if math.isnan(g) else f'{g:.3g}'}: {m}"
                  for c, g, m in refused]
    if figures and len(dm):
        from l1hsv.plots import delay_margin_plot

        delay_margin_plot(dm, out / "delay_margin.png", HF_CUTOFF_HZ)
        lines += ["", "![delay margin against the adaptation gain](delay_margin.png)"]
    return lines


#: The axis label of a scenario's primary response (SI, as the table holds it).
_PRIMARY_LABEL = {"gamma": "flight-path angle gamma [rad]", "speed": "speed V [m/s]",
                  "altitude": "altitude h [m]"}


#: The figures a report may draw (removed when a report is written without them, so that none
#: of an earlier report's is left beside one that does not show it).
FIGURES = ("settling.png", "bands.png", "delay_margin.png")


def write_report(campaign, df, out_dir, figures: bool = True, dm=None) -> Path:
    """``report.md`` (and its figures, :data:`FIGURES`, with ``figures``) in ``out_dir``;
    returns the report's path."""
    from l1hsv._io import atomic_write_file

    out = Path(out_dir)
    lines = [f"# Campaign {campaign.name}"]
    if campaign.runs:
        lines += _monte_carlo_lines(campaign, df, out, figures)
    if dm is not None and campaign.delay_margin is not None:
        lines += _delay_margin_lines(campaign, dm, out, figures)
    text = "\n".join(lines) + "\n"
    path = atomic_write_file(out / "report.md", lambda tmp: Path(tmp).write_text(text),
                             "out_dir")
    for name in FIGURES:        # an earlier report's figure this one does not show
        if f"({name})" not in text:
            (out / name).unlink(missing_ok=True)
    return path


def _monte_carlo_lines(campaign, df, out: Path, figures: bool) -> list[str]:
    n_draws = df["run"].nunique() if len(df) else 0
    # a table completed with a larger --runs holds more draws than the campaign's count
    drawn = (f"{n_draws} of the campaign's {campaign.runs}" if n_draws <= campaign.runs else
             f"{n_draws} (the {campaign.runs} of this call's count and {n_draws - campaign.runs} "
             f"more flown by an earlier call with a larger one)")
    lines = ["",
             f"{drawn} parameter draws (seed {campaign.seed}) in the table, {len(df)} runs; "
             f"designed with {campaign.modes} mode(s)"
             + ("" if not any(d.quantity == "n_modes" for d in campaign.dispersions) else
                " (the flown vehicles' modes dispersed: n_modes below)")
             + f", dt = {campaign.dt_s:g} s, atmosphere "
             f"{campaign.atmosphere}"
             + "".join(f", {k} in {v}" for k, v in campaign.atmospheres.items()) + ".", "",
             "Dispersions (factors on the nominal value; delays, noise and modes: values):",
             ""]
    for d in campaign.dispersions:
        p = ", ".join(f"{k} = " + (f"{v:g}" if isinstance(v, float) else
                                    "[" + ", ".join(f"{x:g}" for x in v) + "]")
                      for k, v in d.params)
        lines.append(f"- `{d.quantity}`: {d.distribution} ({p}{_cut(d)})")
    if not campaign.dispersions:
        lines.append("- none (every run flies the nominal vehicle)")
    lines += ["", "## Success rate (completed stable) and spread", "",
              "A run that diverged after the step check marked it was flown again at half the "
              "step (twice at most): *smaller step* counts the runs whose result needed it. "
              "*Reached* counts the successful runs that settle to the command (the settling "
              "percentiles are over those); the other percentiles are over the successful "
              "runs that have a value, their number in brackets where it is fewer (a run "
              "too short or whose response does not move one way has no overshoot). The "
              "overshoot is measured against the response's own movement from its value at "
              "the command's step (docs/scenarios.md): a run that barely moves, or is still "
              "moving when the step comes, can read hundreds of percent.", "",
              "| controller | scenario | runs | success | rate [95 % interval] | smaller step | "
              "reached | settling to the command 5/50/95 % [s] | overshoot 5/50/95 % [%] | "
              "steady-state error 5/50/95 % [%] | reference error 5/50/95 % [%] |",
              "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    keys = ("settling_time_to_command_s", "overshoot_pct", "steady_state_error_pct",
            "reference_error_pct")
    for r in summary(df, campaign.dt_s):
        pct = {m: "-" if r[m] is None else " / ".join(_f(x) for x in r[m])
               + (f" ({r[m + '_n']} of {r['success']})"
                  if m != keys[0] and r[m + "_n"] < r["success"] else "")
               for m in keys}
        lines.append(f"| {r['controller']} | {r['scenario']} | {r['runs']} | {r['success']} | "
                     f"{r['rate']:.3f} [{r['rate_lo']:.3f}, {r['rate_hi']:.3f}] | "
                     f"{r['smaller_step']} | {r['reached']} | "
                     + " | ".join(pct[m] for m in keys) + " |")
    # the pairs with a correlation defined (an empty table under its heading before)
    sens = [r for r in sensitivities(df)
            if not (math.isnan(r["rho_failure"]) and math.isnan(r["rho_settling"]))]
    if sens:
        lines += ["", "## What explains the failures and the spread", "",
                  f"Spearman rank correlation of each dispersed quantity with failure and with "
                  f"the settling time (successful runs), the {TOP_FACTORS} largest per "
                  f"controller and scenario; `-` where it is undefined (no failure, or no "
                  f"spread), pairs with neither left out.",
                  "", "| controller | scenario | quantity | with failure | with settling |",
                  "| --- | --- | --- | --- | --- |"]

        def weight(r):
            return max(abs(np.nan_to_num(r["rho_failure"])),
                       abs(np.nan_to_num(r["rho_settling"])))

        shown: dict = {}
        for r in sorted(sens, key=lambda r: (r["controller"], r["scenario"], -weight(r))):
            key = (r["controller"], r["scenario"])
            if shown.get(key, 0) >= TOP_FACTORS:
                continue
            shown[key] = shown.get(key, 0) + 1
            rf, rs = _f(r["rho_failure"], "{:+.2f}"), _f(r["rho_settling"], "{:+.2f}")
            lines.append(f"| {r['controller']} | {r['scenario']} | `{r['factor']}` | {rf} | "
                         f"{rs} |")
    if figures and len(df):
        from l1hsv.plots import campaign_bands, campaign_histograms
        from l1hsv.studies.campaign import TRAJECTORY_DT_S

        campaign_histograms(df, "settling_time_to_command_s", out / "settling.png",
                            label="settling time to the command [s]")
        lines += ["", "![settling time per controller](settling.png)"]
        if "trajectory" in df:
            from l1hsv.studies import _inputs

            ylabels = {sc: _PRIMARY_LABEL[_inputs.scenario(sc, campaign.base_dir).primary]
                       for sc in df["scenario"].unique()}
            campaign_bands(df, TRAJECTORY_DT_S, out / "bands.png", ylabels=ylabels)
            lines += ["", "The primary response of the completed runs, 5-95 % band and median "
                      "per controller, against the command (SI units):", "",
                      "![percentile bands](bands.png)"]
    failed = df[~df["status"].isin(SUCCESS)]
    if len(failed):
        lines += ["", "## Failed runs (first 20)", "", "| run | controller | scenario | status | "
                  "message |", "| --- | --- | --- | --- | --- |"]
        for _, r in failed.head(20).iterrows():
            lines.append(f"| {r['run']} | {r['controller']} | {r['scenario']} | {r['status']} | "
                         f"{_short(str(r['message']))} |")
    return lines


def _cut(d) -> str:
    """How a normal dispersion is truncated, and the share of the normal the cut removes (a
    factor is drawn > 0, a value >= 0, even without a ``truncate``: a wide normal loses a
    part, and its draws' mean moves)."""
    if d.distribution != "normal":
        return ""
    p = dict(d.params)
    mean, sigma = p.get("mean", 1.0), p["sigma"]
    lo, hi = d.bounds

    def cdf(x):
        return 0.5 * math.erfc(-(x - mean) / (sigma * math.sqrt(2.0)))

    share = 1.0 - (cdf(hi) - cdf(lo))
    bounds = (f"[{lo:g}, {hi:g}]" if math.isfinite(hi)
              else "> 0" if d.is_factor else ">= 0")
    return f", truncated to {bounds}" + (f": the cut removes {100 * share:.3g} % of the normal"
                                         if share >= 1e-3 else "")


def _short(text: str, n: int = 200) -> str:
    """``text`` cut at a word before ``n`` characters, with an ellipsis, and with the table's
    separator escaped (the whole message is in the table's ``message`` column)."""
    text = text.replace("|", "\\|")
    if len(text) <= n:
        return text
    cut = text[:n].rsplit(" ", 1)[0]
    return cut + " ..."

