"""One entry point: ``simulate(vehicle, autopilot, scenario, dt=..., t_final=...)``.

It trims the vehicle at the scenario's start (in the run's atmosphere), synthesises the loop
gains from the trim linearisation, packs plant, controller and commands into plain arrays once
(the one boundary), checks the step against the closed loop, runs the compiled loop
(:mod:`l1hsv.sim.engine`) and returns a :class:`SimResult`: its :class:`Log` (the logged series
as plain arrays, with units), an ``xarray.Dataset`` of them built on first use, a :class:`Status`,
and in the dataset's attributes everything needed to run it again
(:meth:`SimResult.from_netcdf`).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import os
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

import numpy as np

from l1hsv._signals import run_abandonable
from l1hsv.autopilot.cascade import AUX_UNITS, pack_cascade
from l1hsv.autopilot.config import AutopilotConfig, load_autopilot
from l1hsv.autopilot.synthesis import AutopilotGains, synthesize
from l1hsv.errors import ParameterError, TrimError
from l1hsv.scenarios.scenario import lengthened
from l1hsv.sim import engine as E
from l1hsv.vehicle.atmosphere import H_MAX_M, H_MIN_M, Atmosphere
from l1hsv.vehicle.linearize import linearize
from l1hsv.vehicle.model import Vehicle
from l1hsv.vehicle.trim import OperatingPoint, trim

#: Default integration step [s]: chosen from the dt / dt/2 study (docs/autopilot.md, "Step size").
DEFAULT_DT = 2e-3
#: A stiff run's advice "run again with dt <= X" is given when X is at least dt over this
#: (chosen: a step ten times shorter is a run one can make and a rate it resolves; a rate far
#: beyond that, seen at 400-1e50 times in runs whose estimates sit on a projection bound, grew
#: when the step was shortened: 4.95e-6 s at dt 2 ms became 6.0e-7 s at 1 ms; beyond
#: :data:`OVERFLOW_RATE_DT` the run is no longer stiff but failed: a control signal wound up).
FAR_BEYOND = 10.0
#: Largest |lambda| dt allowed at the start (explicit RK4 is stable to about 2.8 on both axes).
RK4_STABILITY_MARGIN = E.STIFF_LIMIT
#: Default logging interval [s] (decimated logging; 20 samples per period of a 2.5 Hz mode).
DEFAULT_LOG_DT = 0.02
#: Largest number of steps a run may take unless told otherwise (``max_steps``): chosen, about
#: a minute of the compiled loop at 0.7 us per step, so that a mistyped step or run length is
#: refused at once instead of running for hours.
MAX_STEPS = 100_000_000
#: Largest memory the logged time series may take [bytes] (``max_log_bytes``): chosen, 2 GiB,
#: a tenth of this machine's memory.
MAX_LOG_BYTES = 2 * 1024**3
#: The compiled loop's cost per RK4 step used for the estimates in messages [s] (measured:
#: 0.67 us with 1 mode, 1.25 us with 5).
STEP_COST_S = 0.7e-6

#: Envelope outside which a run is declared diverged (SI, rad).
ENVELOPE = {"V_min": 500.0, "V_max": 6000.0, "h_min": H_MIN_M, "h_max": H_MAX_M,
            "angle_max": 1.2, "q_max": 10.0, "delta_e_max": 1.5, "xi_max": 10.0}


def _envelope_range(state: str) -> tuple[float, float]:
    """The range of a plant state inside :data:`ENVELOPE` (a state it does not bound: all)."""
    e = ENVELOPE
    half = {"gamma": e["angle_max"], "theta": e["angle_max"], "q": e["q_max"],
            "delta_e": e["delta_e_max"]}.get(state)
    if state.startswith("xi") and not state.endswith("_dot"):
        half = e["xi_max"]
    if half is not None:
        return -half, half
    return {"V": (e["V_min"], e["V_max"]), "h": (e["h_min"], e["h_max"])}.get(
        state, (-math.inf, math.inf))


CHANNELS = ("gamma", "speed", "altitude")
#: The range of the speed and altitude commands (SI, and the foot unit for the message): the
#: envelope's. (A flight-path command has none: the cascade holds it within the autopilot's
#: gamma_cmd_max of trim, well inside the envelope.)
_COMMAND_RANGE = {"speed": (ENVELOPE["V_min"], ENVELOPE["V_max"], "m/s", "ft/s"),
                  "altitude": (ENVELOPE["h_min"], ENVELOPE["h_max"], "m", "ft")}


def _check_commands(scenario, t_final: float) -> None:
    """Refuse a speed or altitude command that leaves the envelope before ``t_final``: a run
    would have to leave it to follow the command (and be stopped there as diverged)."""
    from l1hsv.units import FT

    for ch, (lo, hi, unit, ft_unit) in _COMMAND_RANGE.items():
        t, v = (np.asarray(a, dtype=float) for a in scenario.breakpoints(ch))
        if t.size == 0 or not (np.all(np.isfinite(t)) and np.all(np.isfinite(v))):
            continue                     # _command_tables says what is wrong with them
        # piecewise linear: its extremes up to t_final are breakpoints or the value there
        vt = np.append(v[t <= t_final], np.interp(t_final, t, v))
        tt = np.append(t[t <= t_final], t_final)
        out = np.flatnonzero(~((lo <= vt) & (vt <= hi)))
        if out.size:
            i = int(out[0])
            raise ParameterError(f"commands.{ch}",
                                 f"asks for {vt[i]:g} {unit} ({vt[i] / FT:g} {ft_unit}) at "
                                 f"t = {tt[i]:g} s, outside the envelope [{lo:g}, {hi:g}] {unit} "
                                 f"([{lo / FT:g}, {hi / FT:g}] {ft_unit}): the run would leave "
                                 f"it to follow the command, and be stopped as diverged")
_UNITS_AUX = dict(zip(E.AUX_NAMES, AUX_UNITS, strict=True))
_LONG = {"h": "altitude", "V": "speed", "gamma": "flight-path angle", "theta": "pitch angle",
         "q": "pitch rate", "delta_e": "elevator deflection",
         "delta_e_dot": "elevator deflection rate", "T": "thrust", "M_a": "actuator moment",
         "gamma_cmd": "flight-path command", "theta_cmd": "pitch command",
         "delta_e_cmd": "elevator command", "V_cmd": "speed command", "h_cmd": "altitude command",
         "u_altitude": "control signal, altitude loop", "u_gamma": "control signal, "
         "flight-path loop", "u_velocity": "control signal, speed loop",
         "u_pitch": "control signal, pitch loop",
         "adaptation_rate": "fastest adaptive-law rate (step check)"}


class Status(StrEnum):
    """How a run ended."""

    OK = "ok"                  #: ran to the end
    STIFF = "stiff"            #: ran to the end, but met a rate its step cannot resolve
    DIVERGED = "diverged"      #: stopped: a state became non-finite or left the envelope


class Cause(StrEnum):
    """Why a run diverged."""

    NON_FINITE = "non-finite"
    LEFT_ENVELOPE = "left-envelope"
    #: every state finite, but the adaptive laws' rate non-finite or beyond
    #: :data:`OVERFLOW_RATE_DT` of the step: a control signal wound up beyond any meaning
    CONTROLLER_OVERFLOW = "controller-overflow"


#: A run whose adaptive laws' rate times the step exceeds this (or is non-finite) has failed
#: though every state is finite (chosen: 1 / machine epsilon, 4.5e15: a rate the laws' step
#: misses by that much comes from a control signal or estimate that many times beyond its
#: scale, where adding it to a physical quantity absorbs the quantity entirely. Measured: the
#: largest of 250 stiff runs of the robustness campaign's sample, 5.9e3; a speed loop's
#: integrator wound up against the thrust limit, 3.5e150 and inf, its speed 200-500 m/s off
#: its command).
OVERFLOW_RATE_DT = 1.0 / np.finfo(float).eps


@dataclass(frozen=True, eq=False)
class Log:
    """A run's logged time series as plain arrays: ``time`` [s] and ``variables`` (name ->
    (samples, {"units", "long_name"}), along ``time``), with the run's ``attrs`` (status,
    message, step, flexible frequency, ...; the provenance that re-creates the run is added to
    the dataset's). ``name in log`` and ``log[name]`` (the samples) read it as it is: the
    metrics of a campaign's run use it, and no labelled dataset is built
    (:meth:`to_dataset`)."""

    time: np.ndarray
    variables: dict[str, tuple[np.ndarray, dict[str, str]]]
    attrs: dict[str, Any]

    def __contains__(self, name) -> bool:
        return name in self.variables

    def __getitem__(self, name: str) -> np.ndarray:
        return self.variables[name][0]

    def to_dataset(self, extra_attrs: dict | None = None):
        """The series as an ``xarray.Dataset`` (units and long names as attributes of every
        variable, ``time`` the coordinate), with ``attrs`` and ``extra_attrs``."""
        import xarray as xr

        return xr.Dataset({k: ("time", v, a) for k, (v, a) in self.variables.items()},
                          coords={"time": ("time", self.time, {"units": "s",
                                                               "long_name": "time"})},
                          attrs={**self.attrs, **(extra_attrs or {})})


@dataclass(eq=False)
class SimResult:
    """A simulation's labelled result: its :class:`Log`, the ``dataset`` (xarray, built from the
    log on first use), :class:`Status` and what produced it. For a diverged run, ``cause``,
    ``t_fail_s``, ``failed_state`` and ``last_state`` (the plant's state at the last logged
    sample, SI: the failing step's when the run left its envelope; for a non-finite state, the
    last logged finite one, up to ``log_dt_s`` before ``t_fail_s``) say what happened;
    ``t_stiff_s`` is the first time the step check found the step too long for the adaptive
    laws (the start of that step, None if never); ``t_mach_out_s`` the first time the flight
    left the aerodynamic model's Mach range (None if never)."""

    log: Log = field(repr=False)
    status: Status
    message: str
    gains: AutopilotGains = field(repr=False)
    cause: Cause | None = None
    t_fail_s: float | None = None
    failed_state: str | None = None
    last_state: dict[str, float] | None = None
    t_stiff_s: float | None = None
    #: the first logged time the flight is outside the aerodynamic model's Mach range (None if
    #: never): from then on the aerodynamics are extrapolated
    t_mach_out_s: float | None = None
    max_rate_dt: float = 0.0
    safe_dt_s: float | None = None
    wall_time_s: float = 0.0
    #: the attributes that re-create the run, computed when the dataset is built
    provenance: Callable[[], dict] | None = field(default=None, repr=False)
    #: the :class:`~l1hsv.scenarios.Scenario` the run flew (its commands, as flown)
    scenario: Any = field(default=None, repr=False)

    @functools.cached_property
    def dataset(self):
        """The log as an ``xarray.Dataset``, its attributes with the run's provenance (built on
        first use, then kept)."""
        return self.log.to_dataset(None if self.provenance is None else self.provenance())

    @property
    def ok(self) -> bool:
        """Ran to the end (:attr:`Status.OK` or :attr:`Status.STIFF`)."""
        return self.status is not Status.DIVERGED

    @property
    def real_time_factor(self) -> float:
        t = float(self.log.attrs["t_simulated_s"])
        return t / self.wall_time_s if self.wall_time_s > 0 else float("inf")

    def to_netcdf(self, path):
        """Write the dataset as netCDF4 (atomically; from the log, no dataset built); returns
        the path."""
        from l1hsv._io import write_file, write_netcdf

        return write_file(lambda p: write_netcdf(self, p), path)

    def to_csv(self, path):
        """Write the time series as CSV with units in the column names; returns the path."""
        from l1hsv._io import write_csv, write_file

        return write_file(lambda p: write_csv(self, p), path)

    @classmethod
    def from_netcdf(cls, path, *, max_steps: float = MAX_STEPS,
                    max_log_bytes: float = MAX_LOG_BYTES) -> SimResult:
        """Re-create the run a netCDF file of :meth:`to_netcdf` records and run it again (same
        vehicle, autopilot, scenario, step, atmosphere, initial offset, input delays, sensor
        noise, and the design vehicle with its atmosphere): the same numbers. ``max_steps`` and
        ``max_log_bytes`` are :func:`simulate`'s limits (a run recorded with them raised needs
        them raised again: the file does not hold them)."""
        import xarray as xr

        if not isinstance(path, str | os.PathLike):
            raise ParameterError("path", f"must be a netCDF file's path, got "
                                         f"{type(path).__name__}")
        if not os.path.isfile(path):
            raise ParameterError("path", f"{os.fspath(path)!r} is not a file (a folder, or "
                                         f"missing)")
        try:
            with xr.open_dataset(path) as ds:
                attrs = dict(ds.attrs)
        except (OSError, ValueError) as exc:     # not netCDF: xarray finds no engine for it
            first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise ParameterError("path", f"{os.fspath(path)!r} is not a netCDF file of a run "
                                         f"({first})") from None
        return rerun(attrs, max_steps=max_steps, max_log_bytes=max_log_bytes)

    def summary(self) -> dict[str, Any]:
        """The run's outcome, JSON-ready: scenario, status, cause, failure time and state, the
        stiff time, the message, the compiled loop's wall time and real-time factor."""
        return {"scenario": self.log.attrs.get("scenario"), "status": str(self.status),
                "cause": None if self.cause is None else str(self.cause),
                "t_fail_s": self.t_fail_s, "failed_state": self.failed_state,
                "t_stiff_s": self.t_stiff_s, "message": self.message,
                "wall_time_s": self.wall_time_s, "real_time_factor": self.real_time_factor}


@dataclass(frozen=True)
class Packed:
    """Everything the compiled loop takes, built once from validated objects."""

    z0: np.ndarray
    data: np.ndarray
    env: np.ndarray
    code: int
    nx: int
    cascade: Any


def _command_tables(scenario):
    ts, vs, co = [], [], [0]
    for ch in CHANNELS:
        t, v = (np.asarray(a, dtype=float) for a in scenario.breakpoints(ch))
        if t.ndim != 1 or t.shape != v.shape or t.size == 0:
            raise ParameterError(f"commands.{ch}", "breakpoints must be two 1-D arrays of one "
                                 "length")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(v)) and np.all(np.diff(t) >= 0)):
            raise ParameterError(f"commands.{ch}", "breakpoints must be finite, times "
                                 "non-decreasing")
        ts.append(t)
        vs.append(v)
        co.append(co[-1] + t.size)
    ct = np.concatenate(ts)
    # the times where a step is split: every breakpoint (a jump or a kink) after t = 0
    tb = np.unique(ct[ct > 0.0])
    return ct, np.concatenate(vs), np.array(co, dtype=float), tb


#: Sensor noise's default sample period [s] (chosen: a 100 Hz sensor, slower than the loop's
#: step so that the noise does not depend on dt).
NOISE_PERIOD_S = 0.01
#: Longest input delay a run takes [s] (chosen: far beyond any loop's delay margin).
MAX_DELAY_S = 1.0


def check_sampling(autopilot, dt: float, key: str = "dt", name: str | None = None) -> None:
    """A piecewise law samples every ``sample_time_s``: refuse a step ``dt`` that does not
    divide it, naming ``key`` (and the autopilot's ``name`` if given)."""
    if autopilot.law != "piecewise":
        return
    ratio = autopilot.sample_time_s / dt
    if round(ratio) < 1 or abs(ratio - round(ratio)) > 1e-9 * ratio:
        of = "" if name is None else f" of {name!r}"
        raise ParameterError(key, f"the piecewise law{of} samples every "
                                  f"{autopilot.sample_time_s:g} s: dt = {dt:g} s must divide it")


def _mapping(value, key: str, form: str) -> dict:
    """``value`` (None: empty) as a dict, or :class:`ParameterError` naming ``key``."""
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise ParameterError(key, f"must be a mapping {form} or None, got "
                                  f"{type(value).__name__} {value!r:.60}")
    return dict(value)


def check_delays(input_delay_s, dt) -> tuple[float, float]:
    """The input delays per :data:`l1hsv.sim.engine.DELAY_CHANNELS` from ``{"thrust": s,
    "elevator": s}`` (missing: 0); each 0 or in [dt, :data:`MAX_DELAY_S`]."""
    d = _mapping(input_delay_s, "input_delay_s", '{"thrust": s, "elevator": s}')
    out = []
    for key in d:
        if key not in E.DELAY_CHANNELS:
            raise ParameterError("input_delay_s", f"unknown channel {key!r}; channels: "
                                 + ", ".join(E.DELAY_CHANNELS))
    for ch in E.DELAY_CHANNELS:
        v = d.get(ch, 0.0)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or \
                not (v == 0 or dt * (1 - 1e-12) <= v <= MAX_DELAY_S):
            raise ParameterError(f"input_delay_s.{ch}", f"must be 0 or in [dt = {dt:g}, "
                                 f"{MAX_DELAY_S:g}] s (a delay shorter than the step is not "
                                 f"resolved), got {v!r}")
        out.append(max(float(v), dt) if v else 0.0)
    return out[0], out[1]


def check_noise(sensor_noise, noise_seed, noise_period_s) -> dict[str, float]:
    """The sensor noise's standard deviations per measured state (SI, rad), checked."""
    d = _mapping(sensor_noise, "sensor_noise", '{"theta": sigma, ...}')
    for key, v in d.items():
        if key not in E.MEASURED:
            raise ParameterError("sensor_noise", f"unknown measured state {key!r}; measured: "
                                 + ", ".join(E.MEASURED))
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                or v < 0:
            raise ParameterError(f"sensor_noise.{key}", f"must be a standard deviation >= 0 "
                                 f"(SI units of the state), got {v!r}")
    import numbers

    # a numpy integer is one (np.int64(3) had been refused as "not a whole number")
    if isinstance(noise_seed, bool) or not isinstance(noise_seed, numbers.Integral) or \
            noise_seed < 0:
        raise ParameterError("noise_seed", f"must be a whole number >= 0, got {noise_seed!r}")
    if isinstance(noise_period_s, bool) or not isinstance(noise_period_s, (int, float)) or \
            not (math.isfinite(noise_period_s) and noise_period_s > 0):
        raise ParameterError("noise_period_s", f"must be a positive period in s, got "
                             f"{noise_period_s!r}")
    return {k: float(v) for k, v in d.items()}


def check_noise_period(noise_period_s: float, dt: float, key: str = "noise_period_s",
                       t_final: float | None = None) -> None:
    """Refuse a noise sample period that is not a whole number of steps (``key`` named): the
    noise changes at its sample times, and an RK4 step across one mixes two samples, so the
    run depends on dt (measured: the baseline's speed step with q noise every 5 ms moved q by
    4.5e-5 rad/s from dt 4 to 2 ms and 2.2e-5 from 2 to 1 ms, then 7.6e-11 from 1 to 0.5 ms).
    Whole to within what the loop tells apart over the run (``t_final``): it finds a step's
    sample to 1e-9 of a period, and a period off by e (relative) puts sample j off by j e."""
    k = noise_period_s / dt
    n = 1.0 if t_final is None else max(1.0, t_final / noise_period_s + 2.0)
    if not (round(k) >= 1 and abs(round(k) * dt - noise_period_s) <= 1e-9 * noise_period_s / n):
        raise ParameterError(key, f"must be a whole number of steps of dt = {dt:g} s when there "
                                  f"is sensor noise (the noise changes at its sample times; a "
                                  f"step across one makes the run depend on dt): "
                                  f"{noise_period_s:.12g} s is {k:.12g} steps")


def sensors_block(delays, noise: dict[str, float], noise_seed: int, noise_period_s: float,
                  t_final: float) -> np.ndarray:
    """The compiled loop's delays-and-sensors block: Gaussian white noise of the given standard
    deviations, one sample every ``noise_period_s`` held in between, from
    ``numpy.random.default_rng(noise_seed)`` (the same seed gives the same noise, whichever
    states it is added to)."""
    if not any(noise.values()):
        return E.pack_sensors(delays)
    n = math.ceil(t_final / noise_period_s) + 2
    sigma = np.array([noise.get(k, 0.0) for k in E.MEASURED])
    samples = np.random.default_rng(noise_seed).standard_normal((n, E.N_MEASURED)) * sigma
    return E.pack_sensors(delays, noise_period_s, samples)


def pack(vehicle: Vehicle, config: AutopilotConfig, gains: AutopilotGains, op: OperatingPoint,
         scenario, x_start=None, sensors=None) -> Packed:
    """Pack plant, controller and commands into the compiled loop's arrays (the one boundary);
    the plant starts at ``x_start`` (default: the trim state) and the predictors at the
    measured loop states there; ``sensors``: the block of input delays and sensor noise
    (:func:`sensors_block`; default: none)."""
    P, atm = vehicle.packed
    x0 = op.x.copy() if x_start is None else np.asarray(x_start, dtype=float)
    casc = pack_cascade(config, gains, op, scenario.outer == "altitude", x0)
    ct, cv, co, tb = _command_tables(scenario)
    env = np.array([ENVELOPE["V_min"], ENVELOPE["V_max"], ENVELOPE["h_min"], ENVELOPE["h_max"],
                    ENVELOPE["angle_max"], ENVELOPE["q_max"], ENVELOPE["delta_e_max"],
                    ENVELOPE["xi_max"]])
    z0 = np.concatenate([x0, casc.x0])
    code = E.structure_code(vehicle.n_modes, casc.code)
    D = E.pack_data(P, atm, casc.C, ct, cv, co, tb, sensors)
    E.check_structure(D, code, z0.size)
    return Packed(z0, D, env, code, vehicle.n_states, casc)


#: What a scenario object provides (a built-in, a TOML file's or one of the caller's).
SCENARIO_ATTRS = ("name", "start", "outer", "t_final_s", "breakpoints")


def as_scenario(scenario):
    """``scenario`` as a :class:`~l1hsv.scenarios.Scenario`: itself, or one built from an
    object's :data:`SCENARIO_ATTRS` (and ``primary`` if it has one), every channel's
    breakpoints a :class:`~l1hsv.scenarios.Series` and the untracked channel held. So an object
    of one's own meets a Scenario's rules, and what its file records re-runs it: it had raised an
    AttributeError after the run without ``primary``, an IndexError from malformed breakpoints,
    and had flown a time repeated three times and a moving untracked channel, which its file
    could not run again."""
    from l1hsv.scenarios import Scenario, Start

    if isinstance(scenario, Scenario):
        return scenario
    start = scenario.start
    if not isinstance(start, Start):
        try:
            start = Start(start.speed_m_s, start.altitude_m, start.gamma_rad)
        except AttributeError:
            raise ParameterError("start", "must have speed_m_s, altitude_m and gamma_rad (a "
                                          "Start)") from None
    points = {}
    for ch in CHANNELS:
        try:
            points[ch] = scenario.breakpoints(ch)
        except (TypeError, ValueError) as exc:
            raise ParameterError(f"commands.{ch}", f"breakpoints must be two 1-D arrays of one "
                                                   f"length (t [s], value SI): {exc}") from None
    return scenario_from_breakpoints(scenario.name, start, points, scenario.outer,
                                     getattr(scenario, "primary", None), scenario.t_final_s,
                                     getattr(scenario, "description", ""))


def scenario_from_breakpoints(name, start, points, outer, primary, t_final_s, description=""):
    """A :class:`~l1hsv.scenarios.Scenario` flying ``points`` (channel -> (t, v), SI): each a
    :class:`~l1hsv.scenarios.Series`, the channel the outer loop does not track held when it
    holds at the start's value (it must). What :func:`as_scenario` and :func:`rerun` build."""
    from l1hsv.scenarios import Hold, Scenario, Series

    untracked = "altitude" if outer == "gamma" else "gamma"
    commands = {}
    for ch, (t, v) in points.items():
        try:
            series = Series(t, v)
        except ParameterError as exc:
            raise ParameterError(f"commands.{ch}", f"breakpoints: {exc.message}") from None
        held = all(x == start.value(ch) for x in series.value)
        commands[ch] = Hold() if ch == untracked and held else series
    return Scenario(name, start, commands, outer=outer, primary=primary, t_final_s=t_final_s,
                    description=description)


def _number(value, key: str) -> float:
    """``value`` as a float if it is a real number (a numpy one too; not a bool)."""
    import numbers

    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ParameterError(key, f"must be a number, got {type(value).__name__} {value!r}")
    return float(value)


def check_types(scenario, vehicle, autopilot, design_vehicle) -> None:
    """Refuse arguments of the wrong kind up front, naming them (not an AttributeError from
    deep inside). A scenario given by name or path is checked when it is loaded."""
    if not isinstance(scenario, str | os.PathLike) and not all(hasattr(scenario, a)
                                                               for a in SCENARIO_ATTRS):
        raise ParameterError("scenario", f"must be a built-in's name, a TOML path or a Scenario "
                                         f"(l1hsv.load_scenario), got {type(scenario).__name__}")
    check_parts(vehicle, autopilot, design_vehicle)


def check_parts(vehicle, autopilot, design_vehicle=None) -> None:
    """The vehicle(s) and the autopilot of :func:`check_types` (also for
    :func:`l1hsv.sim.analysis.analyze`, which has no scenario)."""
    for key, v in (("vehicle", vehicle), ("design_vehicle", design_vehicle)):
        if v is not None and not isinstance(v, Vehicle):
            raise ParameterError(key, f"must be a Vehicle (e.g. Vehicle.paper()) or None, got "
                                      f"{type(v).__name__}")
    if autopilot is not None and not isinstance(autopilot, str | os.PathLike | AutopilotConfig):
        raise ParameterError("autopilot", f"must be a shipped name, a TOML path or an "
                                          f"AutopilotConfig, got {type(autopilot).__name__}")


def _check_step(dt, t_final):
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and 0 < dt <= 0.02):
        raise ParameterError("dt", f"must be in (0, 0.02] s, got {dt!r}")
    if not (isinstance(t_final, (int, float)) and math.isfinite(t_final) and t_final >= dt):
        raise ParameterError("t_final", f"must be finite and >= dt, got {t_final!r}")


def _check_cost(t_final, dt, log_dt, width, max_steps, max_log_bytes) -> None:
    """Refuse a run whose steps or log exceed the limits, with the figures and the way out."""
    n_steps = t_final / dt
    if n_steps > max_steps:
        raise ParameterError(
            "t_final", f"{t_final:g} s at dt = {dt:g} s is {n_steps:.3g} steps (about "
                       f"{n_steps * STEP_COST_S:.3g} s of compiled loop), more than max_steps "
                       f"= {max_steps:.3g}; shorten the run, lengthen the step, or raise "
                       f"max_steps (CLI: --max-steps)")
    log_bytes = 8.0 * width * (t_final / max(log_dt, dt) + 2)
    if log_bytes > max_log_bytes:
        raise ParameterError(
            "t_final", f"the log of {t_final:g} s every {log_dt:g} s would take "
                       f"{log_bytes / 1024**3:.3g} GiB, more than max_log_bytes = "
                       f"{max_log_bytes / 1024**3:.3g} GiB; shorten the run or log less often "
                       f"(log_dt)")


def closed_loop_jacobian(pk: Packed, t: float = 0.0, z=None, with_aux: bool = False):
    """d(dz/dt)/dz of the whole closed loop (plant, servo, loops, adaptive laws) at ``z``
    (default: the start), by central differences; with ``with_aux`` also d(aux)/dz, the
    logged signals' (:data:`l1hsv.sim.engine.AUX_NAMES`), from the same evaluations. Input
    delays are left out (the loop without them)."""
    aux = np.zeros(E.N_AUX)
    f = E.closed_loop_rhs(pk.data, pk.code, aux, ignore_delays=True)
    z = pk.z0 if z is None else np.asarray(z, dtype=float)
    n = z.size
    h = 1e-7 * np.maximum(1.0, np.abs(z))
    # one evaluation per perturbed state (rows: +h then -h), the differences in one pass
    F = np.empty((2, n, n))
    A = np.empty((2, n, E.N_AUX)) if with_aux else None
    zp = z.copy()
    for side, sign in enumerate((1.0, -1.0)):
        for j in range(n):
            zp[j] = z[j] + sign * h[j]
            F[side, j] = f(t, zp)
            if with_aux:
                A[side, j] = aux
            zp[j] = z[j]
    J = np.ascontiguousarray(((F[0] - F[1]) / (2 * h)[:, None]).T)
    if not with_aux:
        return J
    return J, np.ascontiguousarray(((A[0] - A[1]) / (2 * h)[:, None]).T)


def step_below(limit: float, digits: int = 3) -> float:
    """``limit`` rounded down to ``digits`` significant digits: a step to advise that is itself
    within the limit (``limit`` rounded to nearest, 0.011558 to 0.0116, was refused when used)."""
    if not (math.isfinite(limit) and limit > 0):
        return limit
    scale = 10.0 ** (math.floor(math.log10(limit)) - digits + 1)
    q = math.floor(limit / scale * (1 + 1e-12))     # 0.0116 / 1e-4 is 115.99999...
    shown = float(f"{q * scale:.{digits}g}")
    return shown if shown <= limit else float(f"{(q - 1) * scale:.{digits}g}")


def _start_check(pk: Packed, dt: float, state_names=()) -> float:
    """The fastest closed-loop rate at the start [1/s]; raises when dt is too long for it,
    naming the state that dominates that mode (``state_names``: the plant's)."""
    J = closed_loop_jacobian(pk)
    fastest = float(np.max(np.abs(np.linalg.eigvals(J))))
    if fastest * dt > RK4_STABILITY_MARGIN:
        limit = RK4_STABILITY_MARGIN / fastest
        lam, vr = np.linalg.eig(J)
        k = int(np.argmax(np.abs(lam)))
        try:
            i = int(np.argmax(np.abs(vr[:, k] * np.linalg.inv(vr)[k, :])))   # participation
        except np.linalg.LinAlgError:       # a defective matrix: the mode named by no state
            i = -1
        name = ("" if i < 0 else state_names[i] if i < len(state_names) else
                _l1_state_name(pk, i) if i >= pk.nx else "")
        raise ParameterError(
            "dt", f"{dt:g} s is too long for the fastest mode of this closed loop ({fastest:.4g} "
                  f"rad/s" + (f", dominated by {name}" if name else "") + f": RK4 needs "
                  f"|lambda| dt < {RK4_STABILITY_MARGIN:g}); use dt <= {step_below(limit):g} s")
    return fastest


def _vehicle_in(vehicle: Vehicle, atmosphere, scenario) -> Vehicle:
    """The vehicle in ``atmosphere`` (a name is frozen at the scenario's start), or as it is."""
    if atmosphere is None:
        return vehicle
    return vehicle.with_atmosphere(atmosphere, scenario.start.altitude_m)


#: Called with a sentence when a compiled loop is about to be compiled rather than loaded from
#: the on-disk cache (the first run of a structure on a machine: one to four minutes here); the
#: command line prints it on stderr. None, the default, says nothing.
compile_notice: Callable[[str], None] | None = None


def cached(dispatcher) -> bool | None:
    """Whether numba's on-disk cache holds code for ``dispatcher`` (its index file exists;
    each structure's loop has its own, named after its code); None when numba does
    not say."""
    cache = getattr(dispatcher, "_cache", None)
    index = getattr(getattr(cache, "_cache_file", None), "_index_path", None)
    return None if index is None else os.path.exists(index)


#: What has been announced in this process (each structure once).
_ANNOUNCED: set = set()


def notice_compile(key, dispatchers, what: str) -> None:
    """Tell :data:`compile_notice`, once per ``key`` and process, that the compiled code for
    ``what`` is about to be compiled: when one of ``dispatchers`` is neither loaded in the
    process nor in the on-disk cache."""
    if compile_notice is None or key in _ANNOUNCED:
        return
    if any(not d.signatures and cached(d) is False for d in dispatchers):
        _ANNOUNCED.add(key)
        compile_notice(f"compiling the closed loop for {what}: once on this machine (a few "
                       f"minutes); later runs load it from the cache")


def structure_label(n_modes: int, autopilot) -> str:
    """``"1 mode, the l1 controller"``: what a compiled loop is built for."""
    return (f"{n_modes} mode{'s' if n_modes != 1 else ''}, the {autopilot.controller} "
            f"controller")


def simulate(vehicle: Vehicle | None = None, autopilot: AutopilotConfig | str | None = None,
             scenario=None, dt: float = DEFAULT_DT, t_final: float | None = None,
             log_dt: float = DEFAULT_LOG_DT, initial_offset: dict[str, float] | None = None,
             atmosphere: Atmosphere | str | None = None, max_steps: int = MAX_STEPS,
             max_log_bytes: int = MAX_LOG_BYTES,
             design_vehicle: Vehicle | None = None,
             input_delay_s: dict[str, float] | None = None,
             sensor_noise: dict[str, float] | None = None, noise_seed: int = 0,
             noise_period_s: float = NOISE_PERIOD_S) -> SimResult:
    """Simulate ``scenario`` with the closed loop of ``vehicle`` and ``autopilot``.

    ``autopilot`` is an :class:`~l1hsv.autopilot.config.AutopilotConfig`, a shipped name
    (``load_autopilot``'s: "paper-l1", "paper-corrected", "mrac", "baseline", ...) or a TOML
    path (default "paper-l1"). ``scenario`` is a
    built-in's name ("gamma-step", ...), a TOML path or an object that provides ``name``,
    ``start`` (``speed_m_s``, ``altitude_m``, ``gamma_rad``), ``outer`` ("gamma" or
    "altitude"), ``t_final_s`` and ``breakpoints(channel)`` for the channels "gamma" [rad],
    "speed" [m/s], "altitude" [m] (see :mod:`l1hsv.scenarios`), and optionally ``primary``: it
    is built into a :class:`~l1hsv.scenarios.Scenario` first (its commands as
    :class:`~l1hsv.scenarios.Series`), so that it meets a Scenario's rules and its file re-runs
    it. ``atmosphere``: "us76", "frozen"
    (held at the scenario's start altitude) or an :class:`~l1hsv.vehicle.atmosphere.Atmosphere`;
    default: the vehicle's own. ``dt`` [s]: the fixed RK4 step, in (0, 0.02] and checked
    against the closed loop at the start (a step too long is refused with the longest safe
    one); ``t_final`` [s]: the run's length, at least ``dt`` (default the scenario's
    ``t_final_s``; longer flies the scenario lengthened). ``log_dt`` [s], at least ``dt``, is
    rounded to a whole number of steps (the
    result's ``log_dt_s`` is the spacing used: 0.021 s for 0.02 s at dt = 3 ms); the run takes
    ``round(t_final / dt)`` steps and ends at the step nearest ``t_final`` (its ``t_final_s``:
    20.001 s for 20 s at dt = 3 ms).
    ``initial_offset`` adds deviations (SI, rad) to named plant states of the trim state at t =
    0, e.g. ``{"theta": 0.001}``: a disturbance the loops must reject (measured, 100 s of each
    built-in manoeuvre: ``paper-l1`` rejects 0.001 rad and diverges from 0.01 rad, at 10.1 s
    in the altitude step, 7.73 s in the speed step and 28.7 s in the gamma step, which
    ``paper-corrected`` rejects, marked stiff; its gamma step in the frozen atmosphere). A run
    of more than ``max_steps`` steps or whose log would take more than ``max_log_bytes`` is
    refused up front (:data:`MAX_STEPS`, :data:`MAX_LOG_BYTES`). ``design_vehicle``: the
    vehicle the autopilot is designed on (its trim, linearisation and gains), when it is not the
    one flown (default: the flown vehicle): a robustness run, the flown vehicle starting at its
    own trim and the loops holding the design's trim point; it may have another number of modes
    (a design model that knows fewer or more of them than the flown vehicle has).

    Imperfections of the loop: ``input_delay_s`` holds the controller's outputs back on its
    channels (``{"thrust": s, "elevator": s}``: the thrust, and the elevator command before the
    servo; each 0 or at least ``dt``; the delayed signal is linear between the steps' samples,
    so a delayed run is second order in dt); ``sensor_noise`` adds Gaussian noise of the given
    standard deviations (SI, rad) to the measured states ``h``, ``V``, ``gamma``, ``theta``,
    ``q`` (one sample every ``noise_period_s``, held in between, from ``noise_seed``). The
    logged ``T`` and ``delta_e_cmd`` are the controller's outputs before the delay.
    """
    prep = prepare(vehicle, autopilot, scenario, dt, t_final, log_dt, initial_offset,
                   atmosphere, max_steps, max_log_bytes, design_vehicle, input_delay_s,
                   sensor_noise, noise_seed, noise_period_s)
    run = E.runner(prep.pk.code)
    pk = prep.pk
    if not run.signatures:      # compile (or load) outside the held section: interruptible
        run(pk.z0, prep.dt, 1, 1, pk.data, pk.env)
    t0 = time.perf_counter()
    # the command line waits for the loop in a thread: an interrupt stops the wait at once
    raw = run_abandonable(run, pk.z0, prep.dt, prep.n_steps, prep.log_every, pk.data, pk.env)
    return finish(prep, raw, time.perf_counter() - t0)


@dataclass(frozen=True)
class Prepared:
    """A run checked, trimmed, designed and packed, ready for the compiled loop
    (:func:`prepare`); :func:`finish` turns the loop's outputs into its :class:`SimResult`."""

    vehicle: Vehicle
    autopilot: AutopilotConfig
    scenario: Any
    design_vehicle: Vehicle | None
    op: OperatingPoint
    lin: Any
    gains: AutopilotGains
    pk: Packed
    fastest: float
    dt: float
    log_dt: float
    n_steps: int
    log_every: int
    offsets: dict
    delays: tuple
    noise: dict
    noise_seed: int
    noise_period_s: float
    flex_frequency_hz: float      # the design's first flexible mode (NaN without one)


def prepare(vehicle: Vehicle | None = None, autopilot: AutopilotConfig | str | None = None,
            scenario=None, dt: float = DEFAULT_DT, t_final: float | None = None,
            log_dt: float = DEFAULT_LOG_DT, initial_offset: dict[str, float] | None = None,
            atmosphere: Atmosphere | str | None = None, max_steps: int = MAX_STEPS,
            max_log_bytes: int = MAX_LOG_BYTES, design_vehicle: Vehicle | None = None,
            input_delay_s: dict[str, float] | None = None,
            sensor_noise: dict[str, float] | None = None, noise_seed: int = 0,
            noise_period_s: float = NOISE_PERIOD_S, *,
            designs: dict | None = None) -> Prepared:
    """Everything :func:`simulate` does before the compiled loop (same arguments): check,
    trim, linearise, synthesise, pack, check the step at the start.

    ``designs``: a dict the caller keeps across the runs of a batch (:func:`simulate_many`
    does, one per call), in which the design (the trim, linearisation and gains on
    ``design_vehicle``, or on ``vehicle`` without one) is kept for what it was made from: a
    run with the same design vehicle and autopilot (the same objects), atmosphere and start
    point takes it from there. A campaign designs every dispersed run on one nominal
    vehicle: its design was 0.7 ms of each run's 2.5 ms here."""
    if scenario is None:
        raise ParameterError("scenario", "a scenario is required (e.g. 'gamma-step')")
    if isinstance(scenario, str | os.PathLike):   # a built-in's name or a TOML path
        from l1hsv.scenarios import load_scenario

        scenario = load_scenario(scenario)
    check_types(scenario, vehicle, autopilot, design_vehicle)
    vehicle = vehicle or Vehicle.paper()
    if autopilot is None or isinstance(autopilot, str | os.PathLike):
        autopilot = load_autopilot(autopilot)
    designed_on = design_vehicle if design_vehicle is not None else vehicle  # as given
    vehicle = _vehicle_in(vehicle, atmosphere, scenario)
    dt, log_dt = _number(dt, "dt"), _number(log_dt, "log_dt")
    t_final = _number(scenario.t_final_s if t_final is None else t_final, "t_final")
    max_steps, max_log_bytes = _number(max_steps, "max_steps"), _number(max_log_bytes,
                                                                         "max_log_bytes")
    # limits: NaN had removed the step limit, 0 or -1 were blamed on t_final
    if not (max_steps >= 1 and (max_steps == math.inf or max_steps == int(max_steps))):
        raise ParameterError("max_steps", f"must be a whole number >= 1 (or inf: no limit), "
                                          f"got {max_steps!r}")
    if not max_log_bytes > 0:
        raise ParameterError("max_log_bytes", f"must be > 0 bytes (or inf: no limit), got "
                                              f"{max_log_bytes!r}")
    if initial_offset is not None and not isinstance(initial_offset, Mapping):
        raise ParameterError("initial_offset", f"must be a mapping of state names to "
                                               f"deviations, got {type(initial_offset).__name__}")
    if initial_offset is not None:
        initial_offset = dict(initial_offset)     # recorded with the run (JSON)
    _check_step(dt, t_final)
    # a run longer than its scenario: the commands go on as the scenario defines them (its
    # breakpoints stop at its own t_final_s: they were held from there, a ramp frozen midway)
    scenario = lengthened(scenario, t_final)
    # an object of one's own as a Scenario, once lengthened (its own breakpoints set the
    # longer run's commands)
    scenario = as_scenario(scenario)
    _check_commands(scenario, t_final)
    check_sampling(autopilot, dt)
    if not (isinstance(log_dt, (int, float)) and math.isfinite(log_dt) and log_dt >= dt):
        raise ParameterError("log_dt", f"must be >= dt = {dt!r} s, got {log_dt!r}")
    delays = check_delays(input_delay_s, dt)
    noise = check_noise(sensor_noise, noise_seed, noise_period_s)
    noise_seed = int(noise_seed)                # recorded with the run (JSON): a numpy one too
    if any(noise.values()):
        check_noise_period(noise_period_s, dt, t_final=t_final)
    _check_cost(t_final, dt, log_dt, vehicle.n_states + 60, max_steps, max_log_bytes)
    s = scenario.start
    try:
        op = trim(vehicle, speed_m_s=s.speed_m_s, altitude_m=s.altitude_m, gamma_rad=s.gamma_rad)
    except TrimError as exc:        # the scenario's [start] named: the point it cannot fly from
        raise TrimError(f"start of scenario {scenario.name!r}: {exc}", exc.diagnostics) from None
    x_start = op.x.copy()
    key = _design_key(designed_on, autopilot, atmosphere, s) if designs is not None else None
    made = None if key is None else designs.get(key)
    if made is None or made[0] is not designed_on or made[1] is not autopilot:
        # (the objects held with their design: their ids stay theirs)
        if design_vehicle is not None:
            op = trim(_vehicle_in(design_vehicle, atmosphere, scenario), speed_m_s=s.speed_m_s,
                      altitude_m=s.altitude_m, gamma_rad=s.gamma_rad)
        lin = linearize(op)
        gains = synthesize(autopilot, op, lin)
        flex = [m for m in lin.modes() if m.dominant_state.startswith("xi")]
        flex_hz = float(flex[0].frequency_hz) if flex else float("nan")
        made = (designed_on, autopilot, op, lin, gains, flex_hz)
        if key is not None:
            designs[key] = made
    op, lin, gains, flex_hz = made[2:]
    if design_vehicle is not None:      # (a vehicle flown as its own design has the same)
        design_vehicle = _vehicle_in(design_vehicle, atmosphere, scenario)
    names = vehicle.state_names
    offsets = {}
    for key, value in (initial_offset or {}).items():
        if key not in names:
            raise ParameterError("initial_offset", f"unknown state {key!r}; states: "
                                 + ", ".join(names))
        value = _number(value, f"initial_offset.{key}")
        if not math.isfinite(value):
            raise ParameterError(f"initial_offset.{key}", f"must be finite, got {value!r}")
        x_start[names.index(key)] += value
        offsets[key] = value
        lo, hi = _envelope_range(key)
        if not lo <= x_start[names.index(key)] <= hi:
            unit = vehicle.state_units[names.index(key)]
            raise ParameterError(f"initial_offset.{key}", f"{value:g} {unit} puts {key} at "
                                 f"{x_start[names.index(key)]:.6g} {unit}, outside the envelope "
                                 f"a run is stopped at, [{lo:g}, {hi:g}] {unit}")
    pk = pack(vehicle, autopilot, gains, op, scenario, x_start,
              sensors_block(delays, noise, noise_seed, noise_period_s, t_final))
    # the step check's derivative and the single-run loop are compiled per structure
    notice_compile(pk.code, (E._bound_deriv(pk.code), E.runner(pk.code)),
                   structure_label(vehicle.n_modes, autopilot))
    try:
        fastest = _start_check(pk, dt, vehicle.state_names)
    except ParameterError as exc:
        if not any(noise.values()):
            raise
        # the rate is taken where the loop starts, at the first noisy sample: when the start
        # without the noise passes, the noise's size (and seed) set it (sigma_q = 1e3 rad/s had
        # blamed the step alone)
        quiet = pack(vehicle, autopilot, gains, op, scenario, x_start,
                     sensors_block(delays, {}, noise_seed, noise_period_s, t_final))
        try:
            rate = _start_check(quiet, dt, vehicle.state_names)
        except ParameterError:
            raise exc from None
        raise ParameterError(exc.field, f"{exc.message} (at the sensor noise's first sample: "
                                        f"without the noise the fastest rate is {rate:.4g} "
                                        f"rad/s; the noise "
                                        f"{', '.join(f'{k} {v:g}' for k, v in noise.items())} "
                                        f"sets it)") from None
    # the log's spacing: whole steps, at most the run (a log_dt beyond it logs its two ends,
    # and log_dt_s said 1000 s for a 55 s run)
    log_every = int(max(1, min(round(log_dt / dt), round(t_final / dt))))
    return Prepared(vehicle, autopilot, scenario, design_vehicle, op, lin, gains, pk, fastest,
                    float(dt), log_every * float(dt), round(t_final / dt), log_every,
                    offsets, delays, noise, noise_seed,
                    noise_period_s, flex_hz)


def _design_key(designed_on, autopilot, atmosphere, start) -> tuple | None:
    """The key of a design in :func:`prepare`'s ``designs``: the design vehicle and autopilot
    objects, the atmosphere argument and the start point by value; None (no memo) for an
    atmosphere that cannot be a key."""
    key = (id(designed_on), id(autopilot), atmosphere, float(start.speed_m_s),
           float(start.altitude_m), float(start.gamma_rad))
    try:
        hash(key)
    except TypeError:
        return None
    return key


def finish(prep: Prepared, raw, wall: float) -> SimResult:
    """The :class:`SimResult` of a prepared run from the compiled loop's outputs ``raw``
    (:func:`l1hsv.sim.engine.run_closed_loop`'s tuple) and its wall time [s]."""
    (TL, Z, AUX, n_logged, status, fail_step, fail_index, clips, stiff_step,
     max_rate_dt) = raw
    vehicle, autopilot, scenario, pk = prep.vehicle, prep.autopilot, prep.scenario, prep.pk
    gains, op, fastest = prep.gains, prep.op, prep.fastest
    dt, log_dt, n_steps, log_every = prep.dt, prep.log_dt, prep.n_steps, prep.log_every
    names = vehicle.state_names
    offsets, delays, noise = prep.offsets, prep.delays, prep.noise
    noise_seed, noise_period_s = prep.noise_seed, prep.noise_period_s
    design_vehicle = prep.design_vehicle
    variables = _variables(vehicle, pk, Z[:n_logged], AUX[:n_logged])
    # the samples on the log's regular grid: all but a diverged run's last and a last step off
    # the grid (log_every not dividing n_steps)
    regular = n_logged - (status != E.STATUS_OK or n_steps % log_every != 0)
    variables.update(_reference(autopilot, gains, op, scenario, AUX[:n_logged], regular,
                                log_every * dt))
    log = Log(np.asarray(TL[:n_logged]), variables, {})
    res = SimResult(log, Status.OK, f"completed {n_steps * dt:g} s", gains, wall_time_s=wall,
                    max_rate_dt=float(max_rate_dt), scenario=scenario)
    if stiff_step >= 0:     # the start of the step whose rate, at its start, went beyond: the
        res.t_stiff_s = (stiff_step - 1) * dt      # log's adaptation_rate there (its end before)
    if status != E.STATUS_OK:
        res.status = Status.DIVERGED
        res.cause = Cause.NON_FINITE if status == E.STATUS_NONFINITE else Cause.LEFT_ENVELOPE
        res.t_fail_s = fail_step * dt
        res.failed_state = (names[fail_index] if fail_index < len(names)
                            else _l1_state_name(pk, fail_index))
        kind = "non-finite" if res.cause is Cause.NON_FINITE else "outside the envelope"
        res.message = f"diverged at t = {res.t_fail_s:.4g} s: {res.failed_state} {kind}"
    elif not max_rate_dt <= OVERFLOW_RATE_DT:          # non-finite included
        # every state finite, but the adaptive laws' rate beyond any the step could mean: a
        # control signal wound up (1.9e258 seen in a campaign's speed loop, its speed 500 m/s
        # off the command): a failure, not a run to read metrics from. Its time: the first
        # logged sample beyond it
        rate = variables["adaptation_rate"][0]
        bad = np.flatnonzero(~(rate * dt <= OVERFLOW_RATE_DT))
        i = int(bad[0]) if bad.size else n_logged - 1
        res.status, res.cause = Status.DIVERGED, Cause.CONTROLLER_OVERFLOW
        res.t_fail_s, res.failed_state = float(TL[i]), "adaptation_rate"
        res.message = (f"diverged at t = {res.t_fail_s:.4g} s: the adaptive laws' rate x dt "
                       f"reached {max_rate_dt:.3g}, beyond {OVERFLOW_RATE_DT:.2g} (a control "
                       f"signal or estimate wound up beyond any meaning; the plant's states "
                       f"still finite)")
    if res.status is Status.DIVERGED:
        res.last_state = dict(zip(names, (float(v) for v in Z[n_logged - 1, :len(names)]),
                                  strict=True))
        res.message += _far_from_design(variables, res.last_state, float(op.x[names.index("h")]),
                                        design_vehicle or vehicle)
    if res.t_stiff_s is not None and res.status is Status.DIVERGED:
        # the largest rate met includes the blow-up itself: it says nothing of a safe step
        res.message += (f"; from t = {res.t_stiff_s:.4g} s the adaptive laws reached a rate "
                        f"the step cannot resolve (rate x dt > {E.STIFF_LIMIT:g}): the step "
                        f"may be what diverged; a run at a shorter step tells")
    elif res.t_stiff_s is not None:
        res.status = Status.STIFF
        res.safe_dt_s = step_below(dt * E.STIFF_LIMIT / max(max_rate_dt, 1e-300))
        res.message += (f"; from t = {res.t_stiff_s:.4g} s the adaptive laws reached a rate "
                        f"the step cannot resolve (rate x dt up to {max_rate_dt:.3g} > "
                        f"{E.STIFF_LIMIT:g})")
        if res.safe_dt_s >= dt / FAR_BEYOND:
            # the rate met at this step: the step that resolves it if the rate is the
            # trajectory's; a loop going unstable (a delay beyond its margin) rises faster at
            # a shorter step, and its run there is stiff again
            res.message += (f": run again with dt <= {res.safe_dt_s:g} s (if it is stiff there "
                            f"too, the rate is the loop's own, not the step's)")
        else:       # a step that short is no advice: such a rate need not fall with the step
            res.message += (f", {max_rate_dt / E.STIFF_LIMIT:.3g} times what it resolves: "
                            f"such rates come from an estimate held in its projection's "
                            f"boundary layer, and they need not fall with the step (its "
                            f"estimate would be dt <= {res.safe_dt_s:.3g} s); whether the step "
                            f"matters, the run at dt / 2 tells (compare the metrics)")
    res.message += _command_limited(autopilot, scenario)
    res.message += _elevator_saturated(res, autopilot)
    mach_seen = _mach_range_left(res, vehicle.params)
    log.attrs.update({
        "flex_frequency_hz": prep.flex_frequency_hz,
        "scenario": scenario.name, "status": str(res.status), "message": res.message,
        "cause": "" if res.cause is None else str(res.cause),
        "t_fail_s": float("nan") if res.t_fail_s is None else res.t_fail_s,
        "failed_state": res.failed_state or "",
        "t_stiff_s": float("nan") if res.t_stiff_s is None else res.t_stiff_s,
        "t_mach_out_s": float("nan") if res.t_mach_out_s is None else res.t_mach_out_s,
        "mach_min_flown": mach_seen[0], "mach_max_flown": mach_seen[1],
        "max_rate_dt": float(max_rate_dt), "fastest_rate_at_start_rad_s": fastest,
        "safe_dt_s": float("nan") if res.safe_dt_s is None else res.safe_dt_s,
        "dt_s": float(dt), "t_final_s": n_steps * dt, "log_dt_s": float(log_dt),
        "t_simulated_s": float(fail_step * dt), "n_modes": vehicle.n_modes,
        "projection_clips": int(clips), "outer": scenario.outer,
        "atmosphere": vehicle.atmosphere.to_attr(), "controller": autopilot.controller,
        "wall_time_s": wall,
        "input_delay_json": json.dumps(dict(zip(E.DELAY_CHANNELS, delays, strict=True))),
        "sensor_noise_json": json.dumps({"sigma": noise, "seed": noise_seed,
                                         "period_s": float(noise_period_s)})})
    res.provenance = functools.partial(_provenance_attrs, vehicle, autopilot, scenario, offsets,
                                       design_vehicle)
    return res


def _command_limited(autopilot, scenario) -> str:
    """A note for the run's message when the scenario's gamma command (outer loop gamma) moves
    further from trim than the autopilot's ``gamma_cmd_max_rad``: the cascade limits it there
    (a 12 deg step was flown at 10 deg with nothing said); "" otherwise."""
    if scenario.outer != "gamma":
        return ""
    g = np.asarray(scenario.breakpoints("gamma")[1], dtype=float) - scenario.start.gamma_rad
    over = float(np.max(np.abs(g))) if g.size else 0.0
    limit = autopilot.gamma_cmd_max_rad
    if not over > limit * (1.0 + 1e-12):
        return ""
    return (f"; the gamma command moves {math.degrees(over):.4g} deg from trim, beyond the "
            f"autopilot's gamma_cmd_max {math.degrees(limit):.4g} deg: it is flown limited to "
            f"+-{math.degrees(limit):.4g} deg (the logged gamma_cmd and the metrics are the "
            f"limited command's)")


def _elevator_saturated(res: SimResult, autopilot) -> str:
    """A note for a diverged run whose elevator command reached its limit: from when, and how
    much of the time since it was held there (a loop saturated: the divergence had been put
    down to the step alone, at a trim 1.3 deg from the limit); "" otherwise."""
    if res.status != Status.DIVERGED or "delta_e_cmd" not in res.log:
        return ""
    cmd = np.asarray(res.log["delta_e_cmd"], dtype=float)
    limit = autopilot.delta_e_max_rad
    at = np.isfinite(cmd) & (np.abs(cmd) >= limit * (1.0 - 1e-9))
    if not at.any():
        return ""
    i0 = int(np.flatnonzero(at)[0])
    share = float(np.mean(at[i0:][np.isfinite(cmd[i0:])]))
    return (f"; the elevator command reached its +-{math.degrees(limit):.4g} deg limit at "
            f"t = {float(res.log.time[i0]):.4g} s and was held there {100 * share:.0f} % of "
            f"the time since (a saturated loop: the limit, not only the step, may be what "
            f"diverged)")


def _mach_range_left(res: SimResult, params) -> tuple[float, float]:
    """The least and largest Mach number logged; when the flight left the aerodynamic model's
    range, ``res.t_mach_out_s`` and a sentence in ``res.message`` say so (the run goes on:
    the model is extrapolated, not stopped)."""
    log = res.log
    mach = log["V"] / log["speed_of_sound"]
    ok = np.isfinite(mach)
    if not ok.any():
        return float("nan"), float("nan")
    lo, hi = float(np.min(mach[ok])), float(np.max(mach[ok]))
    out = np.flatnonzero(ok & ((mach < params.mach_min) | (mach > params.mach_max)))
    if out.size:
        res.t_mach_out_s = float(log.time[out[0]])
        res.message += (f"; from t = {res.t_mach_out_s:.4g} s the flight is outside the "
                        f"aerodynamic model's Mach range [{params.mach_min:g}, "
                        f"{params.mach_max:g}] (Mach {lo:.3g} to {hi:.3g} flown): its "
                        f"aerodynamics are extrapolated there")
    return lo, hi


#: primary channel -> (loop, response, command, index of the response in the plant state)
_REFERENCE = {"gamma": ("gamma", "gamma", "gamma_cmd", 2),
              "speed": ("velocity", "V", "V_cmd", 1),
              "altitude": ("altitude", "h", "h_cmd", 0)}


#: A diverged run whose air density had changed by more than this factor from the trim point's
#: (where the loops were designed) says so: the aerodynamic forces and moments at a given
#: state scale with the density, so the plant's gain the design assumed is off by that factor
#: (2 is 6 dB, the gain margin flight-control practice asks of a design: beyond it the design
#: point says nothing of the loop).
FAR_DENSITY_FACTOR = 2.0


def _far_from_design(variables, last_state, h_trim_m: float, designed_on) -> str:
    """A sentence for a diverged run flown into air far from its design point's (the paper's
    climb in the standard atmosphere: 0.26 times the trim density by 34.5 km), else "". The
    design point's air is ``designed_on``'s (the design vehicle's, in a robustness run whose
    flown air is scaled) at the trim altitude."""
    from l1hsv.vehicle.atmosphere import density_and_sound_speed

    rho = variables["air_density"][0]
    ok = np.isfinite(rho)
    if not np.any(ok):
        return ""
    rho0 = float(density_and_sound_speed(h_trim_m, designed_on.packed[1])[0])
    rho1 = float(rho[ok][-1])
    if not (rho0 > 0 and rho1 > 0) or 1 / FAR_DENSITY_FACTOR <= rho1 / rho0 <= FAR_DENSITY_FACTOR:
        return ""
    start = float(rho[ok][0]) / rho0
    why = ("the frozen atmosphere holds the air at the trim point's"
           if 1 / FAR_DENSITY_FACTOR <= start <= FAR_DENSITY_FACTOR else
           f"the air flown was {start:.2g} times the design's from the start")
    return (f"; by then the air was {rho1 / rho0:.2g} times as dense as at the trim point the "
            f"loops were designed at (h {last_state['h'] / 1e3:.3g} km against "
            f"{h_trim_m / 1e3:.3g} km in the design's air): a design for one flight condition "
            f"flown far from it ({why})")


def _reference(autopilot, gains, op, scenario, AUX, regular, log_dt) -> dict:
    """``<response>_reference``: the primary loop's L1 reference system (its design's A_m,
    C(s) and k_g: the ideal closed loop) answering the same command, beside the response
    (:func:`l1hsv.l1.analysis.reference_response`). Over the first ``regular`` samples, those
    ``log_dt`` apart (a diverged run's last sample and a last step off the grid get NaN)."""
    from l1hsv.l1.analysis import reference_response

    loop, y, cmd, i = _REFERENCE[scenario.primary]
    s_x = gains.loops[loop].state_unit
    y0 = float(op.x[i])
    r = AUX[:, E.AUX_NAMES.index(cmd)]
    n = max(min(regular, r.size), 0)
    ref = np.full(r.size, np.nan)
    if n:
        ref[:n] = y0 + reference_response(autopilot.designs[loop], s_x * (r[:n] - y0),
                                          log_dt) / s_x
    return {f"{y}_reference": (ref, {
        "units": _UNITS_AUX[cmd],
        "long_name": f"{_LONG.get(y, y)}, the {loop} loop's L1 reference system"})}


def scenario_spec(scenario) -> dict:
    """Everything a scenario flies, JSON-ready: its name, loops, run length, start and every
    channel's command breakpoints (what :func:`rerun` builds it again from)."""
    return {"name": scenario.name, "outer": scenario.outer, "primary": scenario.primary,
            "t_final_s": scenario.t_final_s,
            "start": {"speed_m_s": scenario.start.speed_m_s,
                      "altitude_m": scenario.start.altitude_m,
                      "gamma_rad": scenario.start.gamma_rad},
            "commands": {ch: [np.asarray(a, dtype=float).tolist()
                              for a in scenario.breakpoints(ch)] for ch in CHANNELS}}


def _provenance_attrs(vehicle, autopilot, scenario, offsets,
                      design_vehicle=None) -> dict[str, str]:
    """The attributes that re-create a run (JSON strings: netCDF attributes are flat)."""
    import l1hsv

    spec = scenario_spec(scenario)
    return {"l1hsv_version": l1hsv.__version__,
            "vehicle_params_json": _params_json(vehicle),
            # where each value comes from (paper, fitted, chosen: why): kept with the run
            "vehicle_provenance_json": json.dumps(dict(vehicle.params.provenance)),
            "atmosphere_json": _atmosphere_json(vehicle.atmosphere),
            "autopilot_json": json.dumps(autopilot.to_dict()),
            "scenario_json": json.dumps(spec),
            "initial_offset_json": json.dumps(offsets),
            **({} if design_vehicle is None
               else {"design_vehicle_params_json": _params_json(design_vehicle),
                     # its own air (a robustness run designs in the standard one, flies in a
                     # denser or thinner one)
                     "design_atmosphere_json": _atmosphere_json(design_vehicle.atmosphere)})}


def _atmosphere_json(atm) -> str:
    return json.dumps({"name": atm.name, "frozen_at_m": atm.frozen_at_m,
                       "density_scale": atm.density_scale})


def _params_json(vehicle) -> str:
    return json.dumps({f.name: getattr(vehicle.params, f.name)
                       for f in dataclasses.fields(vehicle.params) if f.name != "provenance"})


def rerun(attrs: dict, **limits) -> SimResult:
    """Run again the simulation whose dataset attributes are ``attrs`` (``limits``:
    :func:`simulate`'s ``max_steps`` and ``max_log_bytes``). A file another version of l1hsv
    wrote is run with this one, and a :class:`UserWarning` says so (its numbers may differ
    where the versions do)."""
    import warnings

    import l1hsv
    from l1hsv.autopilot.config import config_from_dict
    from l1hsv.scenarios import Start
    from l1hsv.vehicle.atmosphere import Atmosphere as Atm
    from l1hsv.vehicle.params import VehicleParams

    written_by = attrs.get("l1hsv_version")
    if written_by is not None and str(written_by) != l1hsv.__version__:
        warnings.warn(f"the run was written by l1hsv {written_by}; it is run again with "
                      f"{l1hsv.__version__}: its numbers may differ where the versions do",
                      UserWarning, stacklevel=3)

    try:
        params = VehicleParams(**json.loads(attrs["vehicle_params_json"]),
                               provenance=json.loads(attrs.get("vehicle_provenance_json", "{}")))
        atm = Atm(**json.loads(attrs["atmosphere_json"]))
        ap = config_from_dict(json.loads(attrs["autopilot_json"]))
        spec = json.loads(attrs["scenario_json"])
        offsets = json.loads(attrs["initial_offset_json"])
        design = attrs.get("design_vehicle_params_json")
        # a file without the design's air (before it was recorded): the flown one
        d_atm = attrs.get("design_atmosphere_json")
        d_atm = atm if d_atm is None else Atm(**json.loads(d_atm))
        design = None if design is None else Vehicle(VehicleParams(**json.loads(design)), d_atm)
        delays = json.loads(attrs.get("input_delay_json", "{}"))
        noise = json.loads(attrs.get("sensor_noise_json", "{}"))
        sc = scenario_from_breakpoints(spec["name"], Start(**spec["start"]), spec["commands"],
                                       spec["outer"], spec["primary"], spec["t_final_s"])
        timing = {"dt": float(attrs["dt_s"]), "t_final": float(attrs["t_final_s"]),
                  "log_dt": float(attrs["log_dt_s"])}
        sensors = {"sensor_noise": noise.get("sigma") or None,
                   "noise_seed": int(noise.get("seed", 0)),
                   "noise_period_s": float(noise.get("period_s", NOISE_PERIOD_S))}
    except ParameterError as exc:   # recorded whole, but refused now (a rule added since)
        raise _not_flown_now(exc) from exc
    except (KeyError, TypeError, ValueError, AttributeError) as exc:   # missing, mistyped
        raise ParameterError("netcdf", f"the file does not record a run of this version "
                                       f"({type(exc).__name__}: {exc})") from exc
    try:
        return simulate(Vehicle(params, atm), ap, sc, **timing, initial_offset=offsets or None,
                        design_vehicle=design, input_delay_s=delays or None, **sensors,
                        **limits)
    except ParameterError as exc:
        if "max_steps" in exc.message or "max_log_bytes" in exc.message or \
                exc.field in ("max_steps", "max_log_bytes"):
            raise                  # the caller's limits: theirs to raise (from_netcdf takes them)
        # a rule the run meets no longer (the noise's sample period, since 2026-12-21)
        raise _not_flown_now(exc) from exc


def _not_flown_now(exc: ParameterError) -> ParameterError:
    """A recorded run that this version refuses, said of the file (``netcdf``)."""
    import l1hsv

    return ParameterError("netcdf", f"the run it records cannot be flown by l1hsv "
                                    f"{l1hsv.__version__} ({exc})")


def _controller_state_names(pk: Packed) -> list[tuple[str, str | None, str]]:
    """Each controller state's name, long name (None for a state the log does not hold: the
    predictors' ``x_hat`` and the filters' ``x_filter``) and unit, by its index in the
    controller's part of the closed-loop state: the cascade's own names
    (:meth:`~l1hsv.autopilot.cascade.PackedCascade.state_names`, ``<loop>.<part>`` and
    ``filter.<state>``) with the dot written ``_`` (``pitch_theta_hat1``, ``filter_q_1_s1``)."""
    units = iter(pk.cascade.sensor_filter.state_units())
    names = []
    for dotted in pk.cascade.state_names():
        owner, part = dotted.split(".", 1)
        name = f"{owner}_{part}"
        if owner == "filter":
            names.append((name, f"structural filter state {part}", next(units)))
            continue
        key = part.rstrip("0123456789")           # theta_hat1 -> theta_hat
        logged = key not in ("x_hat", "x_filter")
        names.append((name, f"{owner} loop {key}" if logged else None, "1"))
    return names


def _l1_state_name(pk: Packed, i: int) -> str:
    """The name of the closed-loop state ``i`` beyond the plant's: its name in the log
    (``velocity_omega_hat``), or a predictor's or filter's state that is not logged
    (``pitch_x_hat1``)."""
    return _controller_state_names(pk)[i - pk.nx][0]


def _variables(vehicle, pk: Packed, Z, AUX) -> dict[str, tuple[np.ndarray, dict[str, str]]]:
    """The logged series of a run by name: the plant's states, the logged signals, the air along
    the path, the loops' estimates and the structural filter's states (the samples of ``Z`` and
    ``AUX``, views where they can be), each with its units and long name."""
    data = {}
    for i, (name, unit) in enumerate(zip(vehicle.state_names, vehicle.state_units, strict=True)):
        data[name] = (Z[:, i], {"units": unit, "long_name": _LONG.get(name, name)})
    for i, name in enumerate(E.AUX_NAMES):
        data[name] = (AUX[:, i], {"units": _UNITS_AUX[name], "long_name": _LONG.get(name, name)})
    from l1hsv.vehicle.atmosphere import air_series

    P, atm = vehicle.packed
    rho, a, g = air_series(np.ascontiguousarray(Z[:, 0]), atm, vehicle.params.g0,
                           vehicle.params.earth_radius)
    data["air_density"] = (rho, {"units": "kg/m^3", "long_name": "air density"})
    data["speed_of_sound"] = (a, {"units": "m/s", "long_name": "speed of sound"})
    data["gravity"] = (g, {"units": "m/s^2", "long_name": "gravity"})
    for j, (name, long_name, unit) in enumerate(_controller_state_names(pk)):
        if long_name is not None:      # the estimates and the filter's states, by their names
            data[name] = (Z[:, pk.nx + j], {"units": unit, "long_name": long_name})
    return data
