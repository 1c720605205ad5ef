"""Time-delay margin by simulation: the largest input delay at which a run stays bounded and
tracks, found by bisection, for a grid of adaptation gains.

The L1 literature's claim (Cao and Hovakimyan): the time-delay margin of an L1 loop stays
bounded away from zero as the adaptation gain grows, where MRAC's goes to zero, and fast
adaptation does not bring high-frequency control. A campaign file's ``[delay_margin]`` table::

    [delay_margin]
    controllers = ["paper-corrected", "mrac", "baseline"]
    scenario = "altitude-step"
    gammas = [1e2, 1e3, 1e4, 1e5, 1e6]   # the pitch loop's Gamma; every loop scaled alike
    channels = ["thrust", "elevator"]     # optional: the delayed channels (default both)
    max_delay_s = 0.05                    # optional: the search's upper end
    resolution_s = 2e-4                   # optional: the bracket's final width
    dt_s = 2.5e-4                         # optional: the step (delays below it are not resolved)
    t_final_s = 60.0                      # optional (default: the scenario's)
    track_tol_pct = 10.0                  # optional: "tracks" (below)
    modes = 1                             # optional
    atmosphere = "us76"                   # optional: us76 or frozen

**Gamma.** A point of the grid sets the pitch loop's three adaptation gains to ``Gamma`` and
multiplies every other loop's by the same factor (``Gamma / Gamma_pitch`` of the controller's
design), so that the loops keep their design's ratios; a predictor gain
``K_sp = sqrt(Gamma_sigma b^T P b)`` (the corrected autopilot's rule) is scaled by the square
root of the factor so that the rule still holds. A controller without adaptation (the baseline)
has one margin for the whole grid.

**Pass or fail.** A run at delay tau passes (:func:`passes_at`) when it does not diverge, its
pitch rate's oscillation at the run's end is below :data:`DECAY` (half) of what it was right
after the command step (:func:`grows`: near the margin an unstable loop grows slowly, and a fast
one hardly shows in the tracked response; a loop that decays more slowly counts as failing, so
the margin errs on the safe side), and it tracks (:func:`tracks`): over the last
:attr:`DelayMarginSpec.final_fraction` of the run the primary response has settled
(peak-to-peak within ``track_tol_pct`` of the command step: a bounded limit cycle fails) and
its mean error from the command is within ``track_tol_pct`` of the step of the undelayed run's
(so that a loop that misses the command without delay, the non-adaptive baseline, is measured
by what the delay does to it, not by what it misses anyway). The search assumes that a run
passing at tau passes at every shorter delay (bisection); the evaluations are kept in the
result, so that a non-monotone case shows.

**Resolution.** The bracket [passes, fails] is halved until narrower than ``resolution_s``; a
delay is 0 or at least the step (the delay line interpolates between the steps' samples), so a
margin below ``dt_s`` is reported as the bracket [0, dt_s].
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from l1hsv._signal import as_log
from l1hsv.errors import ParameterError

#: Cut-off of the control signal's high-frequency part [Hz]: chosen above the pitch loop's
#: bandwidth and the rigid-body modes, so that what passes is the adaptation's chatter.
HF_CUTOFF_HZ = 5.0


@dataclass(frozen=True)
class Bisection:
    """A delay-margin search's result: the margin (the largest delay found to pass), the
    bracket [passes, fails] (fails = inf when even the largest delay passed) and every
    evaluation (delay, passed) in order."""

    margin_s: float
    bracket_s: tuple[float, float]
    evaluations: tuple[tuple[float, bool], ...]

    @property
    def fails_undelayed(self) -> bool:
        return bool(self.evaluations) and self.evaluations[0] == (0.0, False)


def bisect_delay(passes: Callable[[float], bool], *, max_delay_s: float, resolution_s: float,
                 min_delay_s: float = 0.0) -> Bisection:
    """The largest delay in [0, ``max_delay_s``] at which ``passes(delay)`` holds, to
    ``resolution_s``: 0 is tried first, then ``min_delay_s`` (the shortest non-zero delay the
    simulator resolves, if any), then the bracket is halved."""
    if not (math.isfinite(max_delay_s) and max_delay_s > 0):
        raise ParameterError("max_delay_s", f"must be a positive time in s, got {max_delay_s!r}")
    if not (math.isfinite(resolution_s) and 0 < resolution_s < max_delay_s):
        raise ParameterError("resolution_s", f"must be in (0, max_delay_s = {max_delay_s:g}) "
                                             f"s, got {resolution_s!r}")
    if not (math.isfinite(min_delay_s) and 0 <= min_delay_s < max_delay_s):
        raise ParameterError("min_delay_s", f"must be in [0, {max_delay_s:g}) s, got "
                                            f"{min_delay_s!r}")
    evals: list[tuple[float, bool]] = []

    def test(tau):
        ok = bool(passes(float(tau)))
        evals.append((float(tau), ok))
        return ok

    if not test(0.0):
        return Bisection(0.0, (0.0, 0.0), tuple(evals))
    lo = 0.0
    if min_delay_s > 0:
        if not test(min_delay_s):
            return Bisection(0.0, (0.0, min_delay_s), tuple(evals))
        lo = min_delay_s
    if test(max_delay_s):
        return Bisection(max_delay_s, (max_delay_s, math.inf), tuple(evals))
    hi = max_delay_s
    while hi - lo > resolution_s:
        mid = 0.5 * (lo + hi)
        if test(mid):
            lo = mid
        else:
            hi = mid
    return Bisection(lo, (lo, hi), tuple(evals))


def with_adaptation_gain(config, gamma: float):
    """``config`` with the pitch loop's adaptation gains at ``gamma`` and every loop's scaled
    by the same factor (predictor gains by its square root: see the module's docstring)."""
    from l1hsv.autopilot.config import AutopilotConfig

    if not isinstance(config, AutopilotConfig):
        raise ParameterError("config", f"must be an AutopilotConfig, got {config!r}")
    if isinstance(gamma, bool) or not isinstance(gamma, (int, float)) or \
            not (math.isfinite(gamma) and gamma > 0):
        raise ParameterError("gamma", f"must be a positive adaptation gain, got {gamma!r}")
    f = float(gamma) / config.designs["pitch"].gamma_theta
    designs = {k: dataclasses.replace(d, gamma_theta=d.gamma_theta * f,
                                      gamma_sigma=d.gamma_sigma * f,
                                      gamma_omega=d.gamma_omega * f,
                                      predictor_gain=d.predictor_gain * math.sqrt(f))
               for k, d in config.designs.items()}
    return config.replace(designs=designs)


@functools.lru_cache(maxsize=16)
def _highpass(wn: float):
    from scipy.signal import butter

    return butter(4, wn, btype="highpass", output="sos")


def control_hf_rms(ds, name: str = "delta_e_cmd", cutoff_hz: float = HF_CUTOFF_HZ) -> float:
    """RMS of the part of the logged signal ``name`` above ``cutoff_hz`` (4th-order
    Butterworth high-pass, forward and backward: no phase), in the signal's unit; NaN if the
    log is too short or too coarse (Nyquist at or below the cut-off). ``ds``: a result, its log
    or its dataset."""
    from scipy.signal import sosfiltfilt

    ds = as_log(ds)
    t, v = ds.time, ds[name]
    if t.size < 32 or not np.all(np.isfinite(v)):
        return math.nan
    dt = float(np.median(np.diff(t)))
    nyq = 0.5 / dt
    if cutoff_hz >= 0.9 * nyq:
        return math.nan
    sos = _highpass(round(cutoff_hz / nyq, 12))
    return float(np.sqrt(np.mean(sosfiltfilt(sos, v) ** 2)))


def settled_error(ds, scenario, final_fraction: float = 0.1) -> tuple[float, float]:
    """Over the last ``final_fraction`` of the run, the primary response's peak-to-peak and its
    mean error from the command, both as fractions of the command step (NaN when the step is
    zero or the response is not finite)."""
    from l1hsv.metrics import CHANNEL_VARS

    y_name, r_name = CHANNEL_VARS[scenario.primary]
    ds = as_log(ds)
    t, y, r = ds.time, ds[y_name], ds[r_name]
    step = float(np.max(np.abs(r - r[0])))
    if step == 0 or not np.all(np.isfinite(y)):
        return math.nan, math.nan
    tail = t >= t[-1] - final_fraction * (t[-1] - t[0])
    return (float(np.ptp(y[tail])) / step, float(np.mean(y[tail] - r[tail])) / step)


#: :func:`grows`: the pitch rate's oscillation at the run's end must be below this fraction of
#: its value right after the command step (chosen: a stable loop's transient has decayed by far
#: more over the tens of seconds between the windows; a limit cycle or a growing oscillation
#: has not; a loop this close to its margin, decaying at less than about 0.7 / (the time between
#: the windows), is counted as failing: the margin errs on the safe side).
DECAY = 0.5


def grows(ds, scenario, final_fraction: float = 0.1, name: str = "q") -> bool:
    """Whether the oscillation of ``name`` (the pitch rate: the fastest loop's) over the run's
    last ``final_fraction`` is above :data:`DECAY` times its value over a window as long right
    after the command step (largest deviation from the window's mean): a stable loop's
    transient has decayed by then, an unstable one has grown, however slowly, from what the
    step excited, and a limit cycle has stayed. Raises when the windows overlap (the run ends
    too soon after the step to tell). ``ds``: a result, its log or its dataset."""
    ds = as_log(ds)
    t, x = ds.time, ds[name]
    if not np.all(np.isfinite(x)):
        return True
    w = final_fraction * (t[-1] - t[0])
    t_step = scenario.event_time_s()
    early = (t >= t_step) & (t <= t_step + w)
    late = t >= t[-1] - w
    if not early.any() or t_step + w >= t[-1] - w:
        raise ParameterError("t_final_s", f"the run ends {t[-1] - t_step:g} s after the command "
                             f"step at {t_step:g} s: too soon to tell a decaying oscillation "
                             f"from a growing one (needs more than twice {w:g} s)")

    def amp(m):
        return float(np.max(np.abs(x[m] - np.mean(x[m]))))

    return amp(late) > DECAY * amp(early)


def tracks(ds, scenario, tol_pct: float, final_fraction: float = 0.1,
           undelayed_error: float = 0.0) -> bool:
    """Over the last ``final_fraction`` of the run the primary response has settled (its
    peak-to-peak within ``tol_pct`` of the command step) and its mean error from the command is
    at most ``tol_pct`` of the step beyond ``undelayed_error`` (the same run's without delay, a
    fraction of the step): it tracks as well as the loop does undelayed. A bounded limit cycle
    fails."""
    ptp, err = settled_error(ds, scenario, final_fraction)
    tol = tol_pct / 100.0
    return bool(ptp <= tol and abs(err) <= abs(undelayed_error) + tol)


def passes_at(ds, scenario, tol_pct: float, final_fraction: float = 0.1,
              undelayed_error: float = 0.0) -> bool:
    """A completed run passes: it :func:`tracks` and its pitch rate's oscillation does not
    :func:`grows`."""
    return tracks(ds, scenario, tol_pct, final_fraction, undelayed_error) and \
        not grows(ds, scenario, final_fraction)


@dataclass(frozen=True)
class DelayMarginSpec:
    """A validated ``[delay_margin]`` table (see the module's docstring)."""

    controllers: tuple[str, ...]
    scenario: str
    gammas: tuple[float, ...]
    channels: tuple[str, ...] = ("thrust", "elevator")
    max_delay_s: float = 0.05
    resolution_s: float = 2e-4
    dt_s: float = 2.5e-4
    t_final_s: float | None = None
    track_tol_pct: float = 10.0
    final_fraction: float = 0.1
    modes: int = 1
    atmosphere: str = "us76"
    base_dir: str = "."

    def points(self) -> list[tuple[str, float | None]]:
        """Every (controller, Gamma) to search; a controller without adaptation once
        (Gamma None)."""
        from l1hsv.studies import _inputs

        out = []
        for c in self.controllers:
            ap = _inputs.autopilot(c, self.base_dir)
            out += [(c, None)] if ap.law == "fixed" else [(c, g) for g in self.gammas]
        return out


_KEYS = {"controllers", "scenario", "gammas", "channels", "max_delay_s", "resolution_s",
         "dt_s", "t_final_s", "track_tol_pct", "final_fraction", "modes", "atmosphere"}


def delay_margin_from_dict(t: Mapping, base_dir=".") -> DelayMarginSpec:
    """A :class:`DelayMarginSpec` from a ``[delay_margin]`` table, every key checked."""
    from l1hsv.sim.engine import DELAY_CHANNELS

    where = "delay_margin"
    if not isinstance(t, dict):
        raise ParameterError(where, "must be a table")
    for k in t:
        if k not in _KEYS:
            raise ParameterError(f"{where}.{k}", "unknown key; known: " + ", ".join(sorted(_KEYS)))
    for k in ("controllers", "scenario", "gammas"):
        if k not in t:
            raise ParameterError(f"{where}.{k}", "missing")
    cs = t["controllers"]
    if not (isinstance(cs, list) and cs and all(isinstance(c, str) and c for c in cs)
            and len(set(cs)) == len(cs)):
        raise ParameterError(f"{where}.controllers", f"must be a list of distinct names, got "
                                                     f"{cs!r}")
    if not isinstance(t["scenario"], str) or not t["scenario"]:
        raise ParameterError(f"{where}.scenario", f"must be a scenario's name, got "
                                                  f"{t['scenario']!r}")
    gs = t["gammas"]
    if not (isinstance(gs, list) and gs and all(
            not isinstance(g, bool) and isinstance(g, (int, float)) and math.isfinite(g)
            and g > 0 for g in gs)):
        raise ParameterError(f"{where}.gammas", f"must be a list of positive gains, got {gs!r}")
    if len(set(gs)) != len(gs):
        raise ParameterError(f"{where}.gammas", f"names a gain twice: {gs!r}")
    ch = t.get("channels", list(DELAY_CHANNELS))
    if not (isinstance(ch, list) and ch and all(c in DELAY_CHANNELS for c in ch)):
        raise ParameterError(f"{where}.channels", f"must be a list of {list(DELAY_CHANNELS)}, "
                                                  f"got {ch!r}")
    if len(set(ch)) != len(ch):          # the report had read "delays on thrust, thrust"
        raise ParameterError(f"{where}.channels", f"names a channel twice: {ch!r}")

    def num(key, default, lo, hi, kind=float):
        v = t.get(key, default)
        if v is None:
            return None
        ok = not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v) and \
            lo < v <= hi and (kind is float or isinstance(v, int))
        if not ok:
            what = "a whole number" if kind is int else "a number"
            raise ParameterError(f"{where}.{key}", f"must be {what} in ({lo:g}, {hi:g}], got "
                                                   f"{v!r}")
        return kind(v)

    dt = num("dt_s", 2.5e-4, 0.0, 0.02)
    mx = num("max_delay_s", 0.05, dt, 1.0)
    res = num("resolution_s", 2e-4, 0.0, mx)
    if res >= mx:
        raise ParameterError(f"{where}.resolution_s", f"must be below max_delay_s = {mx:g} s, "
                                                      f"got {res!r}")
    atm = t.get("atmosphere", "us76")
    if atm not in ("us76", "frozen"):
        raise ParameterError(f"{where}.atmosphere", f"must be us76 or frozen, got {atm!r}")
    from l1hsv.studies import _inputs
    from l1hsv.vehicle.modes import MAX_MODES

    # each name loads, before any search runs (as the Monte Carlo part's names)
    _inputs.check_loads(f"{where}.controllers", cs, _inputs.autopilot, base_dir)
    from l1hsv.studies.campaign import _check_distinct

    _check_distinct({"controllers": cs}, base_dir, where)   # paper-l1 and paper-printed: one
    _inputs.check_loads(f"{where}.scenario", [t["scenario"]], _inputs.scenario, base_dir)
    tf, ff = num("t_final_s", None, 0.0, 1e5), num("final_fraction", 0.1, 0.0, 1.0)
    sc = _inputs.scenario(t["scenario"], base_dir)
    end, t_step = (sc.t_final_s if tf is None else tf), sc.event_time_s()
    # grows() compares a window right after the step with one as long at the end
    if not (math.isfinite(t_step) and t_step + 2.0 * ff * end < end):
        raise ParameterError(f"{where}.t_final_s", f"the runs end at {end:g} s: they must last "
                             f"past the command step at {t_step:g} s by more than twice the "
                             f"final window ({ff:g} of the run), to tell a decaying oscillation "
                             f"from a growing one")
    from l1hsv.sim.simulate import check_sampling

    for c in cs:
        check_sampling(_inputs.autopilot(c, base_dir), dt, f"{where}.dt_s", c)
    return DelayMarginSpec(tuple(cs), t["scenario"], tuple(float(g) for g in gs), tuple(ch),
                           mx, res, dt, tf, num("track_tol_pct", 10.0, 0.0, 100.0), ff,
                           num("modes", 1, 0, MAX_MODES, int), atm, str(base_dir))


def search_point(spec: DelayMarginSpec, controller: str, gamma: float | None) -> dict:
    """One point of the study: the delay margin of ``controller`` at adaptation gain ``gamma``
    (None: as designed), the control signal's high-frequency RMS without delay, the analytic
    margin of the pitch loop's design (the reference system's loop,
    :func:`l1hsv.l1.analysis.time_delay_margin`; NaN where the law has no such loop), and how
    many of the search's completed runs the step check marked stiff (``stiff_runs``: their
    adaptive laws outran the step somewhere, so their verdict is the integrator's as much as
    the loop's); ``message``: why the first run that could not be flown at all was refused
    (a step too long for the loop: a margin of 0 that is no margin), else ""."""
    import time

    from l1hsv.errors import L1HSVError
    from l1hsv.l1.analysis import time_delay_margin
    from l1hsv.sim.simulate import simulate
    from l1hsv.studies import _inputs

    t0 = time.perf_counter()
    sc = _inputs.scenario(spec.scenario, spec.base_dir)
    ap = _inputs.autopilot(controller, spec.base_dir)
    if gamma is not None:
        ap = with_adaptation_gain(ap, gamma)
    vehicle = _inputs.nominal_vehicle(spec.modes)
    atmosphere = None if spec.atmosphere == "us76" else spec.atmosphere
    hf = [math.nan]
    undelayed = [0.0]
    stiff = [0]
    refused: list[str] = []         # a run that could not be flown, not one that failed

    def passes(tau):
        delays = dict.fromkeys(spec.channels, tau) if tau > 0 else None
        try:
            r = simulate(vehicle, ap, sc, dt=spec.dt_s, t_final=spec.t_final_s,
                         atmosphere=atmosphere, input_delay_s=delays)
        except L1HSVError as exc:   # e.g. a step too long for the loop: said in the row
            if not refused:
                refused.append(f"the run with {1e3 * tau:g} ms of delay could not be flown: "
                               + " ".join(str(exc).split()))
            return False
        if not r.ok:
            return False
        stiff[0] += r.status.value == "stiff"
        if tau == 0:
            hf[0] = control_hf_rms(r)
            undelayed[0] = settled_error(r, sc, spec.final_fraction)[1]
        return passes_at(r, sc, spec.track_tol_pct, spec.final_fraction, undelayed[0])

    b = bisect_delay(passes, max_delay_s=spec.max_delay_s, resolution_s=spec.resolution_s,
                     min_delay_s=spec.dt_s)
    analytic = math.nan
    if ap.law == "l1":
        analytic = float(time_delay_margin(ap.designs["pitch"]).time_delay_margin_s)
    return {"controller": controller, "gamma": math.nan if gamma is None else float(gamma),
            "margin_s": b.margin_s, "bracket_lo_s": b.bracket_s[0],
            "bracket_hi_s": b.bracket_s[1], "fails_undelayed": b.fails_undelayed,
            "eval_delays_s": [e[0] for e in b.evaluations],
            "eval_passed": [e[1] for e in b.evaluations],
            "delta_e_cmd_hf_rms_rad": hf[0], "analytic_pitch_margin_s": analytic,
            "stiff_runs": stiff[0], "message": refused[0] if refused else "",
            "wall_s": time.perf_counter() - t0}
