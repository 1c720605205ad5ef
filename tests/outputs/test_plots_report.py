"""Figures and report files from synthetic results; netCDF and CSV round trips."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import xarray as xr

from l1hsv.plots import plot_scenario, zoom_window
from l1hsv.report import PAPER_RESPONSE_TIME_S, ReportEntry, save_dataset, write_report
from l1hsv.scenarios import BUILTIN, Scenario, Start, Step
from tests.outputs.synth import first_order, make_result

T = np.arange(0.0, 400.0 + 0.025, 0.05)


def _gamma_run(**attrs):
    s = BUILTIN["gamma-step"]
    flex = 1e-4 * np.sin(2 * np.pi * 2.0 * T) * np.exp(-np.clip(T - 120, 0, None)) * (T >= 120)
    ds = make_result(T, gamma=first_order(T, 50.0, math.radians(3), 40.0),
                     gamma_cmd=s.command("gamma", T), delta_e=0.2 + 50 * flex)
    ds.attrs.update(attrs)
    return s, ds


def test_plot_writes_png_and_pdf(tmp_path):
    s, ds = _gamma_run()
    paths = plot_scenario(ds, s, tmp_path / "fig")
    assert [p.suffix for p in paths] == [".png", ".pdf"]
    assert all(p.is_file() and p.stat().st_size > 1000 for p in paths)
    assert paths[0].read_bytes()[:4] == b"\x89PNG" and paths[1].read_bytes()[:4] == b"%PDF"
    assert not [p for p in (tmp_path / "fig").iterdir() if p.name.startswith(".")]


def test_plot_tolerates_missing_variables(tmp_path):
    s, ds = _gamma_run()
    paths = plot_scenario(ds.drop_vars(["xi1", "T"]), s, tmp_path, stem="partial")
    assert paths[0].name == "partial.png" and paths[0].stat().st_size > 0


def test_zoom_window_finds_the_oscillation():
    s, ds = _gamma_run(flex_frequency_hz=2.0)
    t0, t1 = zoom_window(ds, 50.0)
    assert t0 <= 120.5 <= t1 and t1 - t0 == 5.0


def test_report_has_paper_numbers_status_links_and_rtf(tmp_path):
    s, ds = _gamma_run(wall_time_s=8.0)
    figs = plot_scenario(ds, s, tmp_path / "figures")
    nc, csv = save_dataset(ds, tmp_path / "data", "gamma-step")
    custom = Scenario("custom", Start(2380, 25908), {"gamma": Step(10, 0.01)})
    ds2 = make_result(T, gamma=first_order(T, 10, 0.01, 5.0), gamma_cmd=custom.command("gamma", T),
                      status="diverged", message="boom at t = 300 s")
    path = write_report([ReportEntry(s, ds, figs, (nc, csv)), ReportEntry(custom, ds2)],
                        tmp_path)
    text = path.read_text()
    assert path.name == "report.md"
    assert "response time about 170 s" in text
    assert "## gamma-step" in text and "## custom" in text
    assert "**ok**" in text and "**diverged** boom at t = 300 s" in text
    assert "![gamma-step](figures/gamma-step.png)" in text
    assert "[gamma-step.pdf](figures/gamma-step.pdf)" in text
    assert "(data/gamma-step.nc)" in text
    assert "real-time factor 50" in text
    assert "steady_state_error_deg" in text
    # the custom scenario gets no paper number, the diverged run its reason, once (the
    # metrics' reason repeats the status line's message: not printed twice)
    custom_part = text.split("## custom", 1)[1]
    assert "about" not in custom_part and custom_part.count("boom at t = 300 s") == 1
    assert PAPER_RESPONSE_TIME_S == {"gamma-step": 170.0, "speed-step": 200.0,
                                     "altitude-step": 200.0}


def test_report_paper_number_only_for_the_unchanged_builtin(tmp_path):
    s = Scenario("speed-step", Start(2400, 25908), {"speed": Step(60, 2500.0)}, primary="speed")
    ds = make_result(T, V=2400 + first_order(T, 60, 100, 30), V_cmd=s.command("speed", T))
    text = write_report([ReportEntry(s, ds)], tmp_path).read_text()
    assert "about 200" not in text
    text = write_report([ReportEntry(BUILTIN["speed-step"], ds)], tmp_path).read_text()
    assert "response time about 200 s" in text


def test_save_dataset_round_trips(tmp_path):
    s, ds = _gamma_run(wall_time_s=1.5)
    ds["extra_2d"] = (("time", "k"), np.zeros((T.size, 2)))
    nc, csv = save_dataset(ds, tmp_path, "run")
    back = xr.open_dataset(nc)
    np.testing.assert_array_equal(back["gamma"].values, ds["gamma"].values)
    assert back["M_a"].attrs["units"] == "N m" and back.attrs["status"] == "ok"
    back.close()
    frame = pd.read_csv(csv)
    assert frame.columns[0] == "time_s"
    for col in ("gamma_rad", "V_m_s", "q_rad_s", "M_a_N_m", "T_N", "h_m", "xi1_m"):
        assert col in frame.columns
    assert not any(c.startswith("extra_2d") for c in frame.columns)
    np.testing.assert_allclose(frame["gamma_rad"].to_numpy(), ds["gamma"].values, rtol=1e-9)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_envelope_keeps_each_bins_extremes_in_time_order():
    from l1hsv.plots import envelope

    t = np.arange(20001) * 0.02
    y = np.sin(2 * np.pi * 2.3 * t) * (1 + t / 400)      # a flexible-band oscillation
    y[12345] = np.nan
    te, ye = envelope(t, y, max_points=4000)
    assert te.size <= 4000 + 20 and np.all(np.diff(te) >= 0)
    per = -(-t.size // 2000)
    for b in (0, 777, t.size // per - 1):                # per bin: its own min and max
        seg = y[b * per:(b + 1) * per]
        if np.all(np.isfinite(seg)):
            got = ye[2 * b:2 * b + 2]
            assert sorted(got) == sorted([seg.min(), seg.max()])
    assert np.isnan(ye).sum() >= 1                       # the gap stays a gap
    assert float(np.nanmax(ye)) == float(np.nanmax(y))
    short = np.arange(10.0)
    assert envelope(short, short)[0] is short            # short lines are drawn as they are
    import pytest

    from l1hsv.errors import ParameterError

    with pytest.raises(ParameterError, match="max_points"):
        envelope(t, y, max_points=1)


def test_remove_partial_removes_only_the_temporaries_of_that_file(tmp_path):
    from l1hsv._io import remove_partial

    names = ["fig.png", ".fig.png.k3j2_x.png", ".fig.png.abc.png", ".fig.pdf.abc.pdf",
             ".other.png.abc.png", "fig.png.abc.png"]
    for n in names:
        (tmp_path / n).write_text("x")
    remove_partial(tmp_path / "fig.png")
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        ["fig.png", ".fig.pdf.abc.pdf", ".other.png.abc.png", "fig.png.abc.png"])


def test_a_long_status_message_is_wrapped_inside_its_panel():
    """A diverged run's message ran off the figure's right edge in one line."""
    from l1hsv.plots import draw, figure_data

    message = "diverged at t = 2.65 s: V non-finite; " + "the adaptive laws reached a rate " * 30
    s, ds = _gamma_run(status="diverged", message=message)
    fig = draw(figure_data(ds, s))
    texts = [t.get_text() for ax in fig.axes for t in ax.texts if "status:" in t.get_text()]
    assert len(texts) == 1
    lines = texts[0].splitlines()
    i = next(k for k, ln in enumerate(lines) if ln.startswith("status:"))
    body = lines[i + 1:]                     # the message
    assert max(len(ln) for ln in lines) <= 80 and body[0].startswith("diverged at t = 2.65 s")
    assert len(body) <= 8 and body[-1].endswith("...")
    # the line styles are a legend of the figure, and the title says the run is not ok
    (legend,) = fig.legends
    assert [t.get_text() for t in legend.get_texts()][:2] == ["response", "command"]
    assert fig.get_suptitle().endswith("[diverged]")


def test_the_delay_margin_figure_when_every_point_fails_without_delay(tmp_path):
    """MRAC alone at a gain where it diverges undelayed: every high-frequency RMS is NaN, and
    the log axis of that panel raised from inside tight_layout (the campaign's report
    crashed, no report.md)."""
    import pandas as pd

    from l1hsv.plots import delay_margin_plot

    dm = pd.DataFrame({"controller": ["mrac", "mrac"], "gamma": [1e3, 1e4],
                       "margin_s": [0.0, 0.0], "bracket_hi_s": [0.0, 0.0],
                       "fails_undelayed": [True, True],
                       "delta_e_cmd_hf_rms_rad": [math.nan, math.nan],
                       "analytic_pitch_margin_s": [math.nan, math.nan]})
    path = delay_margin_plot(dm, tmp_path / "dm.png", 2.0)
    assert path.stat().st_size > 1000


def test_a_figure_says_what_flew_it():
    """Side by side, the printed and the corrected autopilot's figures differed only in their
    file names: the info box names the autopilot, its law, the modes and the atmosphere."""
    import l1hsv
    from l1hsv.plots import figure_data
    from l1hsv.scenarios import BUILTIN

    r = l1hsv.simulate(scenario="speed-step", t_final=5.0, autopilot="mrac")
    d = figure_data(r.dataset, BUILTIN["speed-step"], autopilot="mrac")
    assert d.flown_by == "autopilot mrac (mrac law), 1 mode(s), atmosphere us76"
    assert figure_data(r.dataset, BUILTIN["speed-step"]).flown_by.startswith("mrac law, 1 mode")


def test_an_untracked_altitude_is_not_drawn_as_a_command():
    """Under outer = "gamma" the logged h_cmd is the trim altitude: drawn dashed as a command
    that the climbing vehicle left 55,000 ft behind. Under outer = "altitude" it is drawn."""
    from l1hsv.plots import figure_data
    from l1hsv.scenarios import BUILTIN
    from l1hsv.sim.simulate import simulate

    r = simulate(scenario="gamma-step", t_final=2.0)
    assert "h_cmd" in r.dataset and "h_cmd" not in figure_data(r.dataset,
                                                               BUILTIN["gamma-step"]).series
    r = simulate(scenario="altitude-step", t_final=2.0)
    assert "h_cmd" in figure_data(r.dataset, BUILTIN["altitude-step"]).series


def test_a_figure_gives_the_primary_response_s_metrics_and_marks_its_settling():
    """The figure's text gave the status but none of the metrics the command line printed: it
    now gives them in the same words, and the primary panel marks where the response settles
    to the command (no mark where it does not, no metrics where the run has no event)."""
    import l1hsv
    from l1hsv.metrics import scenario_metrics
    from l1hsv.plots import draw, figure_data
    from l1hsv.scenarios import BUILTIN

    s = BUILTIN["speed-step"]
    r = l1hsv.simulate(scenario=s, autopilot="paper-corrected")
    m = scenario_metrics(r, s)
    d = figure_data(r.dataset, s)
    assert m["reaches_command"] and d.primary_var == "V"
    assert d.settled_at_s == m["t_step_s"] + m["settling_time_to_command_s"]
    assert f"settles to the command in {m['settling_time_to_command_s']:.3g} s (5 % band)" \
        in d.metrics_text and f"overshoot {m['overshoot_pct']:.3g} %" in d.metrics_text
    fig = draw(d)
    speed_panel = fig.axes[4]
    marks = [ln for ln in speed_panel.get_lines() if ln.get_linestyle() == "-."]
    assert len(marks) == 1 and marks[0].get_xdata()[0] == d.settled_at_s
    assert any(d.metrics_text[:40] in t.get_text() for t in fig.axes[9].texts)
    # the printed gamma loop does not follow its command: said, and no mark
    g = BUILTIN["gamma-step"]
    d = figure_data(l1hsv.simulate(scenario=g, autopilot="paper-printed").dataset, g)
    assert "does not reach the command" in d.metrics_text and math.isnan(d.settled_at_s)
    assert not [ln for ln in draw(d).axes[0].get_lines() if ln.get_linestyle() == "-."]
    # a run that ends before its event has no metrics
    d = figure_data(l1hsv.simulate(scenario=g, t_final=10.0).dataset, g)
    assert d.metrics_text == "" and math.isnan(d.settled_at_s)
    # nor has a doublet, nor a run that diverged: said as such (both had read "does not reach
    # the command (nor settle)", a diverged one "after 50 s" for a run that ended at 2.7 s)
    from l1hsv.scenarios import Doublet

    dbl = Scenario("dbl", g.start, {"gamma": Doublet(20.0, math.radians(1.0), 2.0)},
                   t_final_s=40.0)
    d = figure_data(l1hsv.simulate(scenario=dbl, autopilot="baseline").dataset, dbl)
    assert d.metrics_text.startswith("gamma after 20 s: no settling time: ") and \
        "no net step to measure" in d.metrics_text and "n/a" not in d.metrics_text
    d = figure_data(l1hsv.simulate(scenario=g, autopilot="mrac").dataset, g)
    assert d.metrics_text == "gamma after 50 s: no metrics: the run diverged"


def test_a_report_of_a_run_ending_before_its_event_gives_the_event_s_time(tmp_path):
    """`reproduce --t-final 30` wrote "event at nan s" in each section."""
    import l1hsv
    from l1hsv.report import ReportEntry, write_report
    from l1hsv.scenarios import BUILTIN

    s = BUILTIN["gamma-step"]
    r = l1hsv.simulate(scenario=s, t_final=30.0)
    text = write_report([ReportEntry(s, r.dataset, metrics={})], tmp_path).read_text()
    assert "nan" not in text
    assert "event at 50 s (after the run's end), run 30 s" in text
