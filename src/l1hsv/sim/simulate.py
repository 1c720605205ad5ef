"""One entry point: ``simulate(vehicle, autopilot, scenario, dt=..., t_final=...)``.

It trims the vehicle at the scenario's start, synthesises the loop gains from the trim
linearisation, packs everything into plain arrays, runs the compiled closed loop
(:mod:`l1hsv.sim.engine`) and returns a :class:`SimResult` whose ``dataset`` is an
``xarray.Dataset`` with units on every variable and a status. A run that diverges (a non-finite
state, or a state outside :data:`ENVELOPE`) stops there, keeps what was logged and names the
time and the state.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import xarray as xr

from l1hsv.autopilot.config import AutopilotConfig, paper_autopilot
from l1hsv.autopilot.synthesis import AutopilotGains, synthesize
from l1hsv.errors import ParameterError
from l1hsv.l1 import layout as L
from l1hsv.sim import engine as E
from l1hsv.vehicle.atmosphere import H_MAX_M, H_MIN_M
from l1hsv.vehicle.linearize import linearize
from l1hsv.vehicle.model import Vehicle
from l1hsv.vehicle.trim import OperatingPoint, trim

#: Default integration step [s]: chosen from the dt / dt/2 study (docs/simulation.md,
#: ``tests/test_sim.py::test_step_halving``).
DEFAULT_DT = 2e-3
#: Largest |lambda| dt allowed (explicit RK4 is stable to about 2.8 on both axes).
RK4_STABILITY_MARGIN = 2.5
#: Default logging interval [s] (decimated logging; 20 samples per period of a 2.5 Hz mode).
DEFAULT_LOG_DT = 0.02

#: Envelope outside which a run is declared diverged (SI, rad).
ENVELOPE = {"V_min": 500.0, "V_max": 6000.0, "h_min": H_MIN_M, "h_max": H_MAX_M,
            "angle_max": 1.2, "q_max": 10.0, "delta_e_max": 1.5, "xi_max": 10.0}

CHANNELS = ("gamma", "speed", "altitude")
_UNITS_AUX = {"gamma_cmd": "rad", "theta_cmd": "rad", "delta_e_cmd": "rad", "V_cmd": "m/s",
              "h_cmd": "m", "T": "N", "M_a": "N m", "u_altitude": "1", "u_gamma": "1",
              "u_velocity": "1", "u_pitch": "1"}
_LONG = {"h": "altitude", "V": "speed", "gamma": "flight-path angle", "theta": "pitch angle",
         "q": "pitch rate", "delta_e": "elevator deflection",
         "delta_e_dot": "elevator deflection rate", "T": "thrust", "M_a": "actuator moment",
         "gamma_cmd": "flight-path command", "theta_cmd": "pitch command",
         "delta_e_cmd": "elevator command", "V_cmd": "speed command", "h_cmd": "altitude command",
         "u_altitude": "L1 control signal, altitude loop", "u_gamma": "L1 control signal, "
         "flight-path loop", "u_velocity": "L1 control signal, speed loop",
         "u_pitch": "L1 control signal, pitch loop"}


@dataclass(frozen=True)
class Packed:
    """Everything the compiled loop takes, built once from validated objects."""

    z0: np.ndarray
    P: np.ndarray
    atm: np.ndarray
    l1: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
    ap: np.ndarray
    ct: np.ndarray
    cv: np.ndarray
    co: np.ndarray
    env: np.ndarray
    offsets: dict[str, tuple[int, int]]
    code: int

    @property
    def data(self) -> np.ndarray:
        """The compiled loop's data vector (:func:`l1hsv.sim.engine.pack_data`)."""
        return E.pack_data(self.P, self.atm, self.l1, self.ap, self.ct, self.cv, self.co)


@dataclass
class SimResult:
    """A simulation's labelled result: ``dataset`` (xarray), status and what produced it."""

    dataset: xr.Dataset
    status: str
    message: str
    gains: AutopilotGains = field(repr=False)
    wall_time_s: float = 0.0
    compile_time_s: float = 0.0

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    @property
    def real_time_factor(self) -> float:
        t = float(self.dataset.attrs["t_simulated_s"])
        return t / self.wall_time_s if self.wall_time_s > 0 else float("inf")

    def to_netcdf(self, path):
        """Write the dataset as netCDF4 (atomically); returns the path."""
        from l1hsv._io import write_netcdf

        return write_netcdf(self.dataset, path)

    def to_csv(self, path):
        """Write the time series as CSV with units in the column names; returns the path."""
        from l1hsv._io import write_csv

        return write_csv(self.dataset, path)

    def summary(self) -> dict[str, Any]:
        return {"scenario": self.dataset.attrs.get("scenario"), "status": self.status,
                "message": self.message, "wall_time_s": self.wall_time_s,
                "real_time_factor": self.real_time_factor}


def pack_autopilot(vehicle: Vehicle, config: AutopilotConfig, gains: AutopilotGains,
                   op: OperatingPoint, scenario, outer_altitude: bool) -> Packed:
    """Pack plant, loops and commands into the compiled loop's arrays (the one boundary)."""
    P, atm = vehicle.packed
    d = config.designs
    l1 = tuple(np.ascontiguousarray(d[k].pack()) for k in ("pitch", "gamma", "velocity",
                                                           "altitude"))
    nx = vehicle.n_states
    sizes = [d[k].state_size() for k in ("pitch", "gamma", "velocity", "altitude")]
    offs = np.cumsum([nx, *sizes])
    z0 = np.concatenate([op.x, *(d[k].initial_state() for k in ("pitch", "gamma", "velocity",
                                                               "altitude"))])
    g = gains.loops
    x, u = op.x, op.u
    ap = np.zeros(E.N_AP)
    ap[E.A_H0], ap[E.A_V0], ap[E.A_G0] = x[0], x[1], x[2]
    ap[E.A_TH0], ap[E.A_DE0], ap[E.A_T0], ap[E.A_MA0] = x[3], x[5], u[0], u[1]
    ap[E.A_KP_TH], ap[E.A_KP_Q] = g["pitch"].k_x
    ap[E.A_SP] = g["pitch"].scale
    ap[E.A_KG], ap[E.A_SG] = g["gamma"].k_x[0], g["gamma"].scale
    ap[E.A_KV], ap[E.A_SV] = g["velocity"].k_x[0], g["velocity"].scale
    ap[E.A_KH], ap[E.A_SH] = g["altitude"].k_x[0], g["altitude"].scale
    ap[E.A_WS], ap[E.A_ZS], ap[E.A_JS] = (config.servo_omega_rad_s, config.servo_zeta,
                                          gains.servo_J)
    ap[E.A_DEMAX], ap[E.A_TMIN], ap[E.A_TMAX] = (config.delta_e_max_rad, config.thrust_min_N,
                                                 config.thrust_max_N)
    ap[E.A_THMAX], ap[E.A_GMAX] = config.theta_cmd_max_rad, config.gamma_cmd_max_rad
    ap[E.A_OUTER_ALT] = 1.0 if outer_altitude else 0.0
    ap[E.A_NX] = nx
    ap[E.A_OFF_P], ap[E.A_OFF_G], ap[E.A_OFF_V], ap[E.A_OFF_A], ap[E.A_NZ] = offs
    ap[E.A_SXG] = g["gamma"].state_unit
    ap[E.A_SXV] = g["velocity"].state_unit
    ap[E.A_SXH] = g["altitude"].state_unit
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
    env = np.array([ENVELOPE["V_min"], ENVELOPE["V_max"], ENVELOPE["h_min"], ENVELOPE["h_max"],
                    ENVELOPE["angle_max"], ENVELOPE["q_max"], ENVELOPE["delta_e_max"],
                    ENVELOPE["xi_max"]])
    names = ("pitch", "gamma", "velocity", "altitude")
    offsets = {names[i]: (int(offs[i]), int(offs[i + 1])) for i in range(4)}
    code = E.structure_code(vehicle.params.n_modes,
                            [(int(p[L.N]), int(p[L.ND]), int(p[L.NTH])) for p in l1])
    # the compiled loop indexes z by the code's offsets without bounds checks: they must agree
    D = E.pack_data(P, atm, l1, ap, np.concatenate(ts), np.concatenate(vs), co)
    E.check_structure(D, code, z0.size)
    if tuple(int(o) for o in offs[:4]) != tuple(E._layout(code)[2]):
        raise AssertionError(f"structure code {code} gives loop offsets {E._layout(code)[2]}; "
                             f"the packed state has {tuple(offs[:4])}")
    return Packed(z0, P, atm, l1, ap, np.concatenate(ts), np.concatenate(vs),
                  np.array(co, dtype=np.int64), env, offsets, code)


def _check_step(dt, t_final):
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and 0 < dt <= 0.02):
        raise ParameterError("dt", f"must be in (0, 0.02] s, got {dt!r}")
    if not (isinstance(t_final, (int, float)) and math.isfinite(t_final) and t_final >= dt):
        raise ParameterError("t_final", f"must be finite and >= dt, got {t_final!r}")


def simulate(vehicle: Vehicle | None = None, autopilot: AutopilotConfig | None = None,
             scenario=None, dt: float = DEFAULT_DT, t_final: float | None = None,
             log_dt: float = DEFAULT_LOG_DT,
             initial_offset: dict[str, float] | None = None) -> SimResult:
    """Simulate ``scenario`` with the closed loop of ``vehicle`` and ``autopilot``.

    ``scenario`` provides ``name``, ``start`` (``speed_m_s``, ``altitude_m``, ``gamma_rad``),
    ``outer`` ("gamma" or "altitude"), ``t_final_s`` and ``breakpoints(channel)`` for the
    channels "gamma" [rad], "speed" [m/s], "altitude" [m] (see :mod:`l1hsv.scenarios`).
    ``initial_offset`` adds deviations (SI, rad) to named plant states of the trim state at
    t = 0, e.g. ``{"theta": 0.01}``: a disturbance the loops must reject.
    """
    if scenario is None:
        raise ParameterError("scenario", "a scenario is required (e.g. 'gamma-step')")
    vehicle = vehicle or Vehicle.paper()
    autopilot = autopilot or paper_autopilot()
    t_final = float(scenario.t_final_s if t_final is None else t_final)
    _check_step(dt, t_final)
    if not (isinstance(log_dt, (int, float)) and math.isfinite(log_dt) and log_dt >= dt):
        raise ParameterError("log_dt", f"must be >= dt = {dt!r} s, got {log_dt!r}")
    if scenario.outer not in ("gamma", "altitude"):
        raise ParameterError("outer", f"must be 'gamma' or 'altitude', got {scenario.outer!r}")
    s = scenario.start
    op = trim(vehicle, speed_m_s=s.speed_m_s, altitude_m=s.altitude_m, gamma_rad=s.gamma_rad)
    lin = linearize(op)
    fastest = max(float(np.max(np.abs(lin.eigenvalues))), autopilot.servo_omega_rad_s)
    if fastest * dt > RK4_STABILITY_MARGIN:
        limit = RK4_STABILITY_MARGIN / fastest
        raise ParameterError(
            "dt", f"{dt:g} s is too long for the fastest mode of this model ({fastest:.4g} "
                  f"rad/s: RK4 needs |lambda| dt < 2.8); use dt <= {limit:.3g} s")
    gains = synthesize(autopilot, op, lin)
    pk = pack_autopilot(vehicle, autopilot, gains, op, scenario, scenario.outer == "altitude")
    if initial_offset:
        names = vehicle.state_names
        for key, value in initial_offset.items():
            if key not in names:
                raise ParameterError("initial_offset", f"unknown state {key!r}; states: "
                                     + ", ".join(names))
            if not math.isfinite(float(value)):
                raise ParameterError(f"initial_offset.{key}", f"must be finite, got {value!r}")
            pk.z0[names.index(key)] += float(value)
        # the predictors start at the measured loop states, x_hat(0) = x(0) (paper eq. (8))
        x = pk.z0
        meas = {"pitch": [x[3] - op.x[3], x[4]],
                "gamma": [gains.loops["gamma"].state_unit * (x[2] - op.x[2])],
                "velocity": [gains.loops["velocity"].state_unit * (x[1] - op.x[1])],
                "altitude": [gains.loops["altitude"].state_unit * (x[0] - op.x[0])]}
        for loop, (a, _) in pk.offsets.items():
            pk.z0[a : a + len(meas[loop])] = meas[loop]
    n_steps = round(t_final / dt)
    log_every = max(1, round(log_dt / dt))
    t0 = time.perf_counter()
    TL, Z, AUX, n_logged, status, fail_step, fail_index, clips = E.runner(pk.code)(
        pk.z0, float(dt), int(n_steps), int(log_every), pk.data, pk.env)
    wall = time.perf_counter() - t0
    ds = _dataset(vehicle, autopilot, pk, TL[:n_logged], Z[:n_logged], AUX[:n_logged])
    t_fail = fail_step * dt
    names = vehicle.state_names
    if status == E.STATUS_OK:
        st, msg = "ok", f"completed {t_final:g} s"
    else:
        st = "diverged"
        what = names[fail_index] if fail_index < len(names) else _l1_state_name(pk, fail_index)
        kind = "non-finite" if status == E.STATUS_NONFINITE else "outside the envelope"
        last = dict(zip(names[:7], np.round(Z[n_logged - 1, :7], 5).tolist(), strict=True))
        msg = f"diverged at t = {t_fail:.4g} s: {what} {kind} (last logged {last})"
    flex = [m for m in lin.modes() if m.dominant_state.startswith("xi")]
    t_final = n_steps * dt   # the run length actually integrated
    ds.attrs.update({"flex_frequency_hz": float(flex[0].frequency_hz) if flex else float("nan"),
                     "scenario": scenario.name, "status": st, "message": msg, "dt_s": float(dt),
                     "t_final_s": t_final, "t_simulated_s": float(fail_step * dt),
                     "n_modes": vehicle.n_modes, "projection_clips": int(clips),
                     "outer": scenario.outer, "wall_time_s": wall})
    return SimResult(ds, st, msg, gains, wall_time_s=wall)


def _l1_state_name(pk: Packed, i: int) -> str:
    for name, (a, b) in pk.offsets.items():
        if a <= i < b:
            return f"{name} L1 state {i - a}"
    return f"state {i}"


def _dataset(vehicle, autopilot, pk: Packed, t, Z, AUX) -> xr.Dataset:
    data = {}
    for i, (name, unit) in enumerate(zip(vehicle.state_names, vehicle.state_units, strict=True)):
        data[name] = ("time", Z[:, i], {"units": unit, "long_name": _LONG.get(name, name)})
    for i, name in enumerate(E.AUX_NAMES):
        data[name] = ("time", AUX[:, i], {"units": _UNITS_AUX[name],
                                          "long_name": _LONG.get(name, name)})
    for loop, (a, b) in pk.offsets.items():
        parts = autopilot.designs[loop].split_state(Z[:, a:b])
        for key in ("theta_hat", "sigma_hat", "omega_hat"):
            arr = np.asarray(parts[key])
            cols = [arr] if arr.ndim == 1 else [arr[:, i] for i in range(arr.shape[1])]
            for i, col in enumerate(cols):
                name = f"{loop}_{key}" if len(cols) == 1 else f"{loop}_{key}{i + 1}"
                data[name] = ("time", col, {"units": "1", "long_name": f"{loop} loop {key}"})
    return xr.Dataset(data, coords={"time": ("time", t, {"units": "s", "long_name": "time"})})
