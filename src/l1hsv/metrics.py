"""Step-response metrics of a simulation result (a :class:`~l1hsv.sim.simulate.SimResult`, its
``log``, or its ``xarray.Dataset``, read back from netCDF too; see ``docs/scenarios.md``).

Definitions (``t_s`` the step time, ``y`` the response, ``r`` the command, run ``[t0, t_end]``):

- **initial value** ``y0``: ``y`` at the last sample at or before ``t_s``; **command before**
  ``r0``: ``r`` at the last sample before ``t_s`` (the first sample if none); **command after**
  ``r_f``: ``r`` at the last sample; **step size** ``S = r_f - r0``.
- **final value** ``y_f``: the mean of ``y`` over the last ``final_fraction`` (default 5 %) of the
  run's duration (the last 20 s of a 400 s run).
- **steady-state error**: ``r_f - y_f`` (channel SI unit) and ``100 (r_f - y_f) / S`` [%].
- **rise time** (10-90 %): from the first time ``y - y0`` reaches 10 % of ``y_f - y0`` to the
  first time it reaches 90 %, crossings linearly interpolated between samples.
- **settling time** (5 %), measured from ``t_s``: the last time ``|y - y_f|`` leaves the band
  ``band * |S|`` (default 5 % of the step size), interpolated. The response counts as settled only
  if it is inside the band for the whole final window and steady there (its least-squares
  trend over the window moves it by at most ``STEADY_DRIFT`` = 2/3 of the band's half-width:
  beyond that it would leave the band within one more window, and its mean is no final value;
  nor, outside the band around the final command, may that trend close the gap to the command
  in less time than has passed since ``t_s``: such a response is still approaching it; nor,
  there, may it move on, away from ``y0``, at more than ``STILL_GOING`` = half its mean rate
  since ``t_s``: it is not slowing down; nor, within the band of ``y0`` (and never out of it
  before the final window), may it move towards the command, over the final window and the
  one before, at a rate that would take it out of that band in less time than has passed since
  ``t_s``: it has only started to answer);
  otherwise the settling time is NaN with a reason (and so is every metric that needs it: rise
  time and overshoot too when the response is still moving). A response that never leaves the
  band and ends within it of where it started has no transient: no settling time either.
- **overshoot** [%]: ``100 max(0, (peak - y_f) / (y_f - y0))``, with ``peak`` the extreme of ``y``
  after ``t_s`` in the direction of the step and before the final window (a peak the response
  came back from). Rise time and overshoot need a command that moves one way, from ``r0`` to
  ``r_f`` (a step or a ramp); a run whose final window starts before ``t_s`` is too short to
  measure.
- **control effort**: for ``delta_e`` [rad], ``T`` [N] and ``M_a`` [N m], the peak and the RMS of
  the deviation from the first sample, over ``[t_s, t_end]``.
- **xi1 peak-to-peak** [m]: ``max - min`` of ``xi1`` over ``[t_s, t_end]``.
- **settling time to the command** (5 %): the same, with the band around the final command
  ``r_f`` instead of ``y_f``; NaN when the response ends outside it (``reaches_command`` False).
  This is the number to set beside a "response time" of the paper.
- **flexible oscillation left on gamma** [rad]: the RMS, over ``[t_s + settling time, t_end]``,
  of ``gamma`` minus its centred moving average over one period of the flexible mode
  ``1 / f_flex``. A moving average over ``P = 1/f_flex`` has gain ``sinc(f P)``, so this
  high-pass has gain ``|1 - sinc(f P)|``: exactly 1 at ``f_flex`` and its harmonics, within
  0.78-1.22 for every ``f >= f_flex``, 0.36 at ``f_flex / 2`` and ``(pi f P)^2 / 6`` for the slow
  manoeuvre (``f << f_flex``), which it removes. ``f_flex`` is
  ``ds.attrs["flex_frequency_hz"]`` if present, else 1.9 Hz (the paper's text, Section II).

Nothing here raises for a run that does not settle or diverged: the numbers are NaN and
``reason`` says why. Bad input (a missing variable, a non-monotonic time) raises
:class:`~l1hsv.errors.ParameterError`.
"""

from __future__ import annotations

import dataclasses
import math
import os
from typing import TYPE_CHECKING, Any

import numpy as np

from l1hsv._signal import DEFAULT_FLEX_FREQUENCY_HZ, as_log, moving_average_residual
from l1hsv.errors import ParameterError
from l1hsv.scenarios import CHANNEL_UNIT, CHANNELS, Scenario
from l1hsv.scenarios.scenario import lengthened

if TYPE_CHECKING:
    import xarray as xr

    from l1hsv.sim.simulate import Log, SimResult

    Result = SimResult | Log | xr.Dataset
else:
    Result = Any

#: channel -> (response variable, command variable) in a result Dataset.
#: The settling band's default half-width, a fraction of the step (5 %).
SETTLING_BAND = 0.05
CHANNEL_VARS = {"gamma": ("gamma", "gamma_cmd"), "speed": ("V", "V_cmd"),
                "altitude": ("h", "h_cmd")}
#: How a unit of the metric names (``m_s``) is written in a sentence.
_SHOWN_UNIT = {"m_s": "m/s"}
#: Control-effort variables and the units in their metric names.
EFFORT_VARS = {"delta_e": "rad", "T": "N", "M_a": "N_m"}


def _time(log) -> np.ndarray:
    if log.time is None:
        raise ParameterError("ds.time", "the result has no 'time' coordinate")
    t = np.asarray(log.time, dtype=float)
    if t.ndim != 1 or t.size < 2 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0.0):
        raise ParameterError("ds.time", "must be 1-D, finite, strictly increasing, >= 2 samples")
    return t


def _var(log, name: str) -> np.ndarray:
    if name not in log:
        raise ParameterError(f"ds.{name}", f"the result has no variable {name!r}")
    return np.ascontiguousarray(log[name], dtype=float)


def _first_crossing(t: np.ndarray, y: np.ndarray, level: float) -> float:
    """First time ``y`` reaches ``level`` from below (linear interpolation), NaN if never."""
    above = np.flatnonzero(y >= level)
    if above.size == 0:
        return math.nan
    i = int(above[0])
    if i == 0:
        return float(t[0])
    return float(t[i - 1] + (level - y[i - 1]) * (t[i] - t[i - 1]) / (y[i] - y[i - 1]))


def _nan_metrics(channel: str) -> dict:
    u = CHANNEL_UNIT[channel]
    keys = [f"initial_value_{u}", f"final_value_{u}", f"command_final_{u}", f"step_size_{u}",
            f"peak_value_{u}", "rise_time_s", "settling_time_s", "settling_time_to_command_s",
            "overshoot_pct",
            f"steady_state_error_{u}", "steady_state_error_pct", "xi1_peak_to_peak_m",
            "gamma_flex_rms_rad"]
    for name, unit in EFFORT_VARS.items():
        keys += [f"{name}_peak_dev_{unit}", f"{name}_rms_dev_{unit}"]
    return dict.fromkeys(keys, math.nan)


def step_metrics(ds: Result, channel: str, t_step_s: float, *, band: float = SETTLING_BAND,
                 final_fraction: float = 0.05, flex_frequency_hz: float | None = None,
                 command_before: float | None = None) -> dict:
    """Step-response metrics of ``channel`` ("gamma", "speed", "altitude") for a command change
    at ``t_step_s``. Definitions in the module docstring. ``command_before`` [SI]: the command
    before the change, for a change at the log's first sample (otherwise the logged command
    just before ``t_step_s`` is it).

    Returns a dict with the units in the keys (channel SI unit: rad, m_s, m), plus ``channel``,
    ``t_step_s``, ``status`` (the result's), ``settled`` (bool) and ``reason`` (None, or why some
    numbers are NaN). ``ds``: the result, its log or its dataset (:func:`l1hsv._signal.as_log`).
    """
    ds = as_log(ds)
    if channel not in CHANNELS:
        raise ParameterError("channel", f"unknown channel {channel!r}; channels are {CHANNELS}")
    for name, value, lo, hi in (("band", band, 0.0, 1.0),
                                ("final_fraction", final_fraction, 0.0, 0.5)):
        if not (isinstance(value, int | float) and lo < value <= hi):
            raise ParameterError(name, f"must be in ({lo}, {hi}], got {value!r}")
    import numbers

    def real(value, name: str) -> float:      # None had raised a TypeError, "50" was taken
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise ParameterError(name, f"must be a number, got {value!r:.60}")
        return float(value)

    t_step = real(t_step_s, "t_step_s")
    if flex_frequency_hz is not None:
        f = real(flex_frequency_hz, "flex_frequency_hz")
        if not (math.isfinite(f) and f > 0.0):      # 0 had divided by zero, nan given nan
            raise ParameterError("flex_frequency_hz", f"must be a frequency > 0 Hz, got {f!r}")
    t = _time(ds)
    y_name, r_name = CHANNEL_VARS[channel]
    u = CHANNEL_UNIT[channel]
    out = {"channel": channel, "t_step_s": t_step, "status": str(ds.attrs.get("status", "ok")),
           "settled": False, "reaches_command": False, "reason": None}
    out.update(_nan_metrics(channel))
    if out["status"] == "diverged" and math.isfinite(t_step) and t_step >= t[-1]:
        # it failed before the command changed: nothing to measure, and no error of the
        # caller's (it raised "t_step_s must lie in the run")
        out["reason"] = (f"run diverged at {t[-1]:.6g} s, before the event at {t_step:g} s: "
                         f"{ds.attrs.get('message', '')}").strip()
        return out
    if not math.isfinite(t_step) or not t[0] <= t_step < t[-1]:
        raise ParameterError("t_step_s", f"must lie in the run [{t[0]:g}, {t[-1]:g}) s, got "
                                         f"{t_step:g}")
    y, r = _var(ds, y_name), _var(ds, r_name)

    # t increases: the samples at or after a time are a tail of the arrays, taken as a slice
    after = slice(int(np.searchsorted(t, t_step, side="left")), None)
    out.update(_effort(ds, after))      # effort and structure need no settling
    if out["status"] == "diverged":
        out["reason"] = f"run {out['status']}: {ds.attrs.get('message', '')}".strip()
        return out
    if out["status"] != "ok":     # ran to the end, with a warning: the metrics hold, noted
        out["reason"] = f"run {out['status']}: {ds.attrs.get('message', '')}".strip()
    if not (np.all(np.isfinite(y)) and np.all(np.isfinite(r))):
        out["reason"] = f"{y_name} or {r_name} has non-finite samples"
        return out

    i_step = int(np.flatnonzero(t <= t_step)[-1])
    before = np.flatnonzero(t < t_step)
    y0 = float(y[i_step])
    if before.size:
        r0 = float(r[before[-1]])
    else:               # a change at the first sample: the log holds only the value after it
        r0 = float(r[0] if command_before is None else command_before)
    r_f = float(r[-1])
    final = slice(int(np.searchsorted(t, t[-1] - final_fraction * (t[-1] - t[0]),
                                      side="left")), None)
    y_f = float(np.mean(y[final]))
    step = r_f - r0
    t_window = t[final][0]
    out.update({f"initial_value_{u}": y0, f"final_value_{u}": y_f, f"command_final_{u}": r_f,
                f"step_size_{u}": step, f"steady_state_error_{u}": r_f - y_f})
    scale = max(abs(r0), abs(r_f), 1.0)
    if abs(step) <= 1e-12 * scale:
        moved = np.any(np.abs(r[after] - r0) > 1e-12 * scale)
        out["reason"] = (f"the {r_name} command returns to its value before t = {t_step} s (a "
                         f"pulse or a doublet): no net step to measure" if moved else
                         f"the {r_name} command does not change after t = {t_step} s")
        return out
    out["steady_state_error_pct"] = 100.0 * (r_f - y_f) / step
    if f"{y_name}_reference" in ds:     # the L1 promise: how far from the ideal closed loop
        ref = _var(ds, f"{y_name}_reference")
        ok = np.isfinite(ref)
        if np.any(ok):
            out["reference_error_pct"] = float(100.0 * np.max(np.abs(y[ok] - ref[ok]))
                                               / abs(step))

    ta, ya = t[after], y[after]
    width = band * abs(step)
    if t_window <= t_step:
        # the final window reaches back before the change: its mean is mostly the value before
        # it ("settled 3 deg away from the command" for a run ending 0.01 s after the step)
        _note(out, f"the run ends {t[-1] - t_step:.4g} s after the event at {t_step:g} s, "
                   f"inside the final {100 * final_fraction:g} % window ({t[-1] - t_window:.4g} "
                   f"s): too short to measure a response (a longer run tells)")
        out[f"final_value_{u}"] = out[f"steady_state_error_{u}"] = \
            out["steady_state_error_pct"] = math.nan
        out[f"peak_value_{u}"] = _peak(ya, y0, step)
        return out
    t_exit = _band_exit(ta, ya, y_f, width, t_window)
    drift = _drift(t[final], y[final])
    # still closing on the command: outside its band, the final window's trend would reach it
    # sooner than the time since the event (the speed step cut to 120 s read "settled 26.22 m/s
    # away from the command" at 0.5 m/s per second towards it)
    gap = r_f - y_f
    moving = abs(drift) > STEADY_DRIFT * width
    closing = (drift * gap > 0 and abs(gap) > width
               and abs(gap) * (t[-1] - t_window) < abs(drift) * (t[-1] - t_step))
    # not slowing down: away from the command, still moving on at more than STILL_GOING of its
    # mean rate since the event (a speed step at t = 0 in a 30 s run, 1.5 s windows, read
    # "settled" with 56 % error while rising at 0.56 m/s per second, 0.74 of its mean rate)
    rate = abs(drift) / max(t[-1] - t_window, 1e-300)
    mean_rate = abs(y_f - y0) / max(0.5 * (t_window + t[-1]) - t_step, 1e-300)
    going = (abs(gap) > width and abs(y_f - y0) > width and drift * (y_f - y0) > 0
             and rate > STILL_GOING * mean_rate)     # (a response back where it started
    # has no mean rate to compare with: the baseline's gamma step in the standard atmosphere)
    # only starting: still near where it began, far from the command, but moving towards it
    # fast enough to leave the band in less time than has passed since the event (a slow
    # altitude step cut at 80 s read "settled 874.7 m away" while climbing at 5.4 m/s, faster
    # and faster)
    starting = False
    # (never out of that band between the event and the final window: a response back from a
    # peak, creeping on to its own equilibrium, is no start; paper-l1's gamma step cut at 250 s
    # had read as one)
    early = ya[ta < t_window]
    if abs(gap) > width and abs(y_f - y0) <= width and drift * gap > 0 and (
            early.size == 0 or np.max(np.abs(early - y0)) <= width):
        # the way left to the edge of that band, towards the command; and the window before
        # the final one moving towards it too (not a slow swing caught at one phase)
        left = width - math.copysign(1.0, gap) * (y_f - y0)
        span = t[-1] - t_window
        prev = (t >= t_window - span) & (t < t_window)
        starting = (rate * (t[-1] - t_step) > left and np.count_nonzero(prev) >= 2
                    and _drift(t[prev], y[prev]) * gap > 0)
    if not math.isnan(t_exit) and (moving or closing or going or starting):
        out[f"peak_value_{u}"] = _peak(ya, y0, step)
        shown = _SHOWN_UNIT.get(u, u)
        if starting and not moving:
            _note(out, f"{y_name} has only started to answer the command at the run's end: "
                       f"{abs(gap):.4g} {shown} from it and {abs(y_f - y0):.4g} {shown} from "
                       f"where it began, moving towards it at {rate:.4g} {shown} per s over "
                       f"the final {100 * final_fraction:g} % window (at that rate it would "
                       f"leave the +-{100 * band:g} % band sooner than the {t[-1] - t_step:.4g} "
                       f"s since the event): no final value to settle on (a longer run tells)")
        elif going and not moving:
            _note(out, f"{y_name} is still moving at the run's end, {abs(gap):.4g} {shown} from "
                       f"the command: {rate:.4g} {shown} per s over the final "
                       f"{100 * final_fraction:g} % window, {rate / mean_rate:.2g} of its mean "
                       f"rate since the event (a settled response moves far slower: no final "
                       f"value to settle on; a longer run tells)")
        elif moving:
            _note(out, f"{y_name} is still moving at the run's end: it drifts {drift:+.4g} "
                       f"{shown} over the final {100 * final_fraction:g} % window, a trend that "
                       f"would leave the +-{100 * band:g} % band around its mean within one "
                       f"more such window: no final value to settle on (a longer run tells)")
        else:
            eta = abs(gap) * (t[-1] - t_window) / abs(drift)
            _note(out, f"{y_name} is still closing on the command at the run's end: {abs(gap):.4g}"
                       f" {shown} from it, its trend over the final {100 * final_fraction:g} % "
                       f"window would reach it in {eta:.4g} s, less than the {t[-1] - t_step:.4g}"
                       f" s since the event: no final value to settle on (a longer run tells)")
        out[f"steady_state_error_{u}"] = out["steady_state_error_pct"] = math.nan
        return out
    shape = _shape(ta, ya, y0, y_f, step, band, scale, y_name, u, ta < t_window, r[after],
                   r0, r_name)
    _note(out, shape.pop("reason", None))
    out.update(shape)
    if math.isnan(t_exit):
        j = int(np.flatnonzero(np.abs(ya - y_f) > width)[-1])
        _note(out, f"{y_name} does not settle: it is outside +-{100 * band:g} % of the step "
                   f"around its final value at t = {ta[j]:.6g} s, inside the final "
                   f"{100 * final_fraction:g} % window")
        return out
    t_settle = max(t_exit, t_step)
    out["settled"] = True
    if t_exit == -math.inf and abs(y_f - y0) <= band * abs(step):
        # it never leaves the band around its final value and ends where it started: no
        # transient, nothing that settles (it read "settles on its own final value in 0 s"
        # beside "it does not follow the command")
        _note(out, f"{y_name} never leaves +-{100 * band:g} % of the step around its final "
                   f"value: no transient, no settling time")
    else:
        out["settling_time_s"] = t_settle - t_step
    # settling to the command: from when on the response stays within the band around it
    t_cmd = _band_exit(ta, ya, r_f, width, t_window)
    out["reaches_command"] = not math.isnan(t_cmd)
    why = None
    if not math.isnan(t_cmd):
        out["settling_time_to_command_s"] = max(t_cmd, t_step) - t_step
    elif abs(r_f - y_f) > width:
        off = abs(r_f - y_f)
        shown = (f"{off:.4g} rad ({math.degrees(off):.4g} deg)" if u == "rad"
                 else f"{off:.4g} {_SHOWN_UNIT.get(u, u)}")
        why = f"{y_name} settled {shown} away from the command, more than the {100 * band:g} % band"
    else:
        j = int(np.flatnonzero(np.abs(ya - r_f) > width)[-1])
        why = (f"{y_name}'s final mean is within +-{100 * band:g} % of the step around the "
               f"command, but {y_name} is outside that band at t = {ta[j]:.6g} s, inside the "
               f"final {100 * final_fraction:g} % window: it does not settle on the command")
    _note(out, why)

    f_flex = flex_frequency_hz
    if f_flex is None:
        f_flex = float(ds.attrs.get("flex_frequency_hz", DEFAULT_FLEX_FREQUENCY_HZ))
    if "gamma" in ds:
        keep = slice(int(np.searchsorted(t, t_settle, side="left")), None)
        tc, res = moving_average_residual(t[keep], _var(ds, "gamma")[keep], 1.0 / f_flex)
        if res.size:
            out["gamma_flex_rms_rad"] = float(np.sqrt(np.mean(res ** 2)))
    return out


#: A response is steady in the final window when its linear trend there moves it by at most this
#: fraction of the band's half-width (``band |S|``) over the window (chosen: with a drift ``D``
#: per window, the response leaves the band around the window's mean ``(band |S| / D - 1/2)``
#: windows after the run's end; past this fraction it would leave within one more window, so
#: the window's mean is no final value. The paper's manoeuvres drift at most 0.17 of it, the
#: speed step cut to 55-100 s 0.77-1.02).
STEADY_DRIFT = 2.0 / 3.0
#: Away from the command, a response whose final trend continues its movement at more than this
#: fraction of its mean rate since the event has not settled (chosen: a first-order response
#: is at this fraction at t = 1.26 tau, 72 % of its way, and at 0.16 inside its 5 % band; the
#: built-in manoeuvres flown by paper-l1, paper-corrected and the baseline end at 0.17 at most,
#: 0.017 at most of those away from the command and moving on).
STILL_GOING = 0.5


def reason_beyond_status(reason: str | None, status: str, message: str) -> str:
    """A metrics ``reason`` without its leading ``run <status>: <message>`` (for a display that
    shows the run's status and message already: the stiff note had been printed twice)."""
    if not reason:
        return ""
    prefix = f"run {status}: {message}".strip()
    if reason.startswith(prefix):
        return reason[len(prefix):].lstrip("; ").strip()
    return reason


def _drift(t: np.ndarray, y: np.ndarray) -> float:
    """The change of ``y`` over ``[t[0], t[-1]]`` along its least-squares line (0 for fewer than
    two samples): an oscillation that spans the window adds little, a trend all of itself."""
    if t.size < 2:
        return 0.0
    tc = t - np.mean(t)
    return float(np.dot(tc, y - np.mean(y)) / np.dot(tc, tc) * (t[-1] - t[0]))


def _note(out: dict, why: str | None) -> None:
    """Add ``why`` to the metrics' ``reason`` (after what is there: the run's status first)."""
    if why is not None:
        out["reason"] = why if out["reason"] is None else f"{out['reason']}; {why}"


def _effort(ds, after) -> dict:
    """Peak and RMS deviation of the effort variables after the event; the beam's peak-to-peak."""
    out = {}
    for name, unit in EFFORT_VARS.items():
        if name in ds:
            x = _var(ds, name)
            dev = x[after] - x[0]
            if np.all(np.isfinite(dev)):
                out[f"{name}_peak_dev_{unit}"] = float(np.max(np.abs(dev)))
                out[f"{name}_rms_dev_{unit}"] = float(np.sqrt(np.mean(dev ** 2)))
    if "xi1" in ds:
        xi = _var(ds, "xi1")[after]
        if np.all(np.isfinite(xi)):
            out["xi1_peak_to_peak_m"] = float(np.max(xi) - np.min(xi))
    return out


def _shape(ta, ya, y0, y_f, step, band, scale, y_name, u, before_window, ra, r0,
           r_name) -> dict:
    """Peak, and the 10-90 % rise time and overshoot when the response follows the step: an
    overshoot is a peak the response has come back from, so the extreme before the final window
    (``before_window`` marks those samples); and they need a command that moves one way, from
    ``r0`` to its final value (``ra``: the command from the event on)."""
    change = y_f - y0
    peak = _peak(ya, y0, step)
    out = {f"peak_value_{u}": peak}
    shown = _SHOWN_UNIT.get(u, u)
    zr = (ra - r0) / step              # the command: 0 -> 1 for a step or a ramp
    tol = 1e-9
    if abs(change) > band * abs(step) and change * step > 0 and \
            (np.max(zr) > 1.0 + tol or np.min(zr) < -tol):
        # a command that goes beyond its final value (up, then back down) is not one step: a
        # 2 deg plateau before a final 1 deg read as a 93 % overshoot
        beyond = np.max(zr) if np.max(zr) > 1.0 + tol else np.min(zr)
        out["reason"] = (f"the {r_name} command does not move one way from its value before "
                         f"the event to its final one (it reaches {r0 + step * beyond:.4g}"
                         f" {shown} on the way to {r0 + step:.4g} {shown}): rise time and "
                         f"overshoot are defined for a step or a ramp")
    elif abs(change) <= band * abs(step):
        out["reason"] = (f"{y_name} ends within +-{100 * band:g} % of the step of where it "
                         f"started (peak {peak:.4g} {shown}): it does not follow the command, "
                         f"so rise time and overshoot are not defined")
    elif change * step < 0:
        out["reason"] = (f"{y_name} moves against the command (from {y0:.4g} to {y_f:.4g} "
                         f"{shown} for a step of {step:+.4g} {shown}): it does not follow it, "
                         f"so rise time and overshoot are not defined")
    elif abs(change) > 1e-12 * scale:
        z = (ya - y0) / change          # 0 -> 1 in the direction of the response
        t10, t90 = _first_crossing(ta, z, 0.1), _first_crossing(ta, z, 0.9)
        out["rise_time_s"] = t90 - t10
        # the extreme before the final window: one inside it is where a response still
        # approaching its final value ends (its last samples above the window's mean read as a
        # 1.3 % overshoot of a speed that only rose)
        z_peak = float(np.max(z[before_window])) if np.any(before_window) else 0.0
        # beyond the final mean by round-off alone is no overshoot (a settled response's last
        # samples before the window and the window's mean differ in their last bits: 2.2e-14 %)
        over = z_peak - 1.0
        out["overshoot_pct"] = 100.0 * over if over > OVERSHOOT_ROUNDOFF else 0.0
    return out


#: The part of the response's own movement a peak must pass its final value by to be an
#: overshoot (chosen: far above the round-off of the normalised response, about 1e-16, far
#: below any overshoot a metric reports: 1e-10 %).
OVERSHOOT_ROUNDOFF = 1e-12


def _peak(ya, y0, step) -> float:
    """The extreme of ``ya`` in the direction of the step."""
    return float(np.max((ya - y0) * np.sign(step))) * np.sign(step) + y0


def _band_exit(ta, ya, target, width, t_window) -> float:
    """The time from which ``ya`` stays within ``+-width`` of ``target`` (interpolated between
    samples); ``-inf`` if it never leaves the band, NaN if it is still outside it in the final
    window (from ``t_window``) or at the last sample."""
    outside = np.flatnonzero(np.abs(ya - target) > width)
    if outside.size == 0:
        return -math.inf
    j = int(outside[-1])
    if j == ta.size - 1 or ta[j] >= t_window:
        return math.nan
    e0, e1 = abs(ya[j] - target) - width, abs(ya[j + 1] - target) - width
    return float(ta[j] + e0 / (e0 - e1) * (ta[j + 1] - ta[j]))


def held_deviation(ds: Result, channel: str, t_from_s: float = 0.0) -> float:
    """Peak ``|response - command|`` of ``channel`` from ``t_from_s`` on (SI), NaN if not finite."""
    ds = as_log(ds)
    t = _time(ds)
    y_name, r_name = CHANNEL_VARS[channel]
    e = np.abs(_var(ds, y_name) - _var(ds, r_name))[t >= t_from_s]
    return float(np.max(e)) if e.size and np.all(np.isfinite(e)) else math.nan


def _flown_commands(ds) -> tuple[str, dict] | None:
    """(name, channel -> (t, v)) of the commands a run flew: its result's scenario, or the
    record a dataset of it holds (``scenario_json``); None when neither is there."""
    import json

    sc = getattr(ds, "scenario", None)
    if sc is not None and hasattr(sc, "breakpoints"):
        return sc.name, {ch: sc.breakpoints(ch) for ch in CHANNELS}
    raw = getattr(ds, "attrs", {}).get("scenario_json")
    try:
        spec = json.loads(raw)
        return str(spec.get("name", "?")), {ch: tuple(np.asarray(a, dtype=float) for a in tv)
                                            for ch, tv in spec["commands"].items()}
    except (TypeError, ValueError, KeyError, AttributeError):
        return None


def _check_flown_on(flown, scenario, t_end: float) -> None:
    """Refuse to measure a run on a scenario whose commands are not the ones it flew
    (``flown``, :func:`_flown_commands`): compared by value, on each side of every breakpoint
    of either up to the run's end ``t_end`` (the arrays differ where the scenario is lengthened
    to another end, or written in another form). A speed step measured as the gamma step had
    read "the gamma_cmd command does not change after t = 50 s"."""
    from l1hsv.scenarios.signals import _eval_left, _eval_right

    if flown is None:
        return                  # a dataset of one's own, without the record: taken as it is
    name, commands = flown
    for ch, (t, v) in commands.items():
        tb, vb = scenario.breakpoints(ch)
        t, v = np.asarray(t, dtype=float), np.asarray(v, dtype=float)
        if np.array_equal(t, tb) and np.array_equal(v, vb):
            continue                    # the same breakpoints (a run of the scenario's length)
        times = np.unique(np.concatenate([t, tb, [0.0, t_end]]))
        times = times[(times >= 0.0) & (times <= t_end)]
        scale = max(1.0, float(np.max(np.abs(v))), float(np.max(np.abs(vb))))
        for at in times:
            for ev in (_eval_left, _eval_right):
                if abs(ev(t, v, float(at)) - ev(tb, vb, float(at))) > 1e-9 * scale:
                    raise ParameterError("scenario", f"the run flew {name!r}, whose {ch} "
                                                     f"command differs from {scenario.name!r}'s "
                                                     f"at t = {at:g} s: measure it on the "
                                                     f"scenario it flew")


def scenario_metrics(ds: Result, scenario: Scenario, **kwargs) -> dict:
    """:func:`step_metrics` of the scenario's primary channel at its event time, plus
    ``scenario``, ``primary`` and, for each other tracked channel that holds, the peak
    deviation from its command ``<channel>_peak_deviation_<unit>`` over the run (e.g. the speed
    lost in the gamma step). ``kwargs`` go to :func:`step_metrics`. A run longer than the
    scenario (``simulate(..., t_final=...)``) is measured on the scenario lengthened to it, as
    it was flown (:func:`~l1hsv.scenarios.scenario.lengthened`)."""
    if isinstance(scenario, str | os.PathLike):     # a built-in's name or a TOML path
        from l1hsv.scenarios import load_scenario

        scenario = load_scenario(scenario)
    if not all(hasattr(scenario, a) for a in ("event_time_s", "primary", "breakpoints",
                                               "initial_value", "outer", "name")):
        raise ParameterError("scenario", f"must be a Scenario, a built-in's name or a TOML "
                                         f"path, got {type(scenario).__name__}")
    flown = _flown_commands(ds)
    ds = as_log(ds)
    t = _time(ds)
    if t.size and dataclasses.is_dataclass(scenario):
        scenario = lengthened(scenario, float(t[-1]))
    if t.size:
        _check_flown_on(flown, scenario, float(t[-1]))
    t_step = scenario.event_time_s()
    if math.isnan(t_step):
        raise ParameterError("scenario.primary",
                             f"the {scenario.primary!r} command of {scenario.name!r} never moves")
    if t.size and t_step >= t[-1] and str(ds.attrs.get("status", "ok")) != "diverged":
        # the scenario's own event at (or after) the run's end: said as such (it raised
        # "t_step_s: must lie in the run [0, 100)" for a valid file with a step at its end)
        raise ParameterError("t_final", f"the {scenario.primary!r} command of "
                                        f"{scenario.name!r} changes at {t_step:g} s, at or "
                                        f"after the run's end ({float(t[-1]):g} s): there is no "
                                        f"response to measure (a longer run tells)")
    out = {"scenario": scenario.name, "primary": scenario.primary}
    kwargs.setdefault("command_before", scenario.initial_value(scenario.primary))
    out.update(step_metrics(ds, scenario.primary, t_step, **kwargs))
    tracked = ("speed", scenario.outer)
    for channel in tracked:
        # a channel commanded to move as well has no deviation from a hold to report (a speed
        # step beside the altitude step read as a 30.48 m/s "peak deviation": the step itself)
        if channel != scenario.primary and all(v in ds for v in CHANNEL_VARS[channel]) and \
                np.ptp(np.asarray(scenario.breakpoints(channel)[1], dtype=float)) == 0.0:
            out[f"{channel}_peak_deviation_{CHANNEL_UNIT[channel]}"] = held_deviation(ds, channel)
    return out
