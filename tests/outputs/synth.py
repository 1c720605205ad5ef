"""Synthetic simulation results that follow the simulator contract (docs/scenarios.md)."""

from __future__ import annotations

import numpy as np
import xarray as xr

UNITS = {"h": "m", "V": "m/s", "gamma": "rad", "theta": "rad", "q": "rad/s", "delta_e": "rad",
         "delta_e_dot": "rad/s", "xi1": "m", "xi1_dot": "m/s", "T": "N", "M_a": "N m",
         "gamma_cmd": "rad", "V_cmd": "m/s", "h_cmd": "m", "theta_cmd": "rad",
         "delta_e_cmd": "rad"}
TRIM = {"h": 25908.0, "V": 2380.0, "theta": 0.0283, "delta_e": 0.199, "xi1": 0.04, "T": 1.12e4,
        "M_a": 0.0}


def first_order(t, t_step, size, tau):
    """``size (1 - exp(-(t - t_step) / tau))`` after ``t_step``, 0 before."""
    s = np.clip(t - t_step, 0.0, None)
    return size * (1.0 - np.exp(-s / tau))


def second_order(t, t_step, size, zeta, wn):
    """Unit-step response of ``wn^2 / (s^2 + 2 zeta wn s + wn^2)`` scaled by ``size``."""
    s = np.clip(t - t_step, 0.0, None)
    wd = wn * np.sqrt(1.0 - zeta ** 2)
    phi = np.arccos(zeta)
    return size * (1.0 - np.exp(-zeta * wn * s) * np.sin(wd * s + phi) / np.sqrt(1.0 - zeta ** 2))


def make_result(t, *, scenario="synthetic", status="ok", message="", **overrides):
    """A Dataset with every contract variable at trim, overridden by ``overrides`` arrays."""
    t = np.asarray(t, float)
    data = {}
    for name, unit in UNITS.items():
        base = TRIM.get(name.removesuffix("_cmd"), 0.0)
        if name == "V_cmd":
            base = TRIM["V"]
        value = np.full(t.shape, base) + 0.0
        if name in overrides:
            value = np.asarray(overrides.pop(name), float) * np.ones_like(t)
        data[name] = ("time", value, {"units": unit, "long_name": name})
    for name, value in overrides.items():
        data[name] = ("time", np.asarray(value, float), {"units": "1", "long_name": name})
    return xr.Dataset(data, coords={"time": ("time", t, {"units": "s", "long_name": "time"})},
                      attrs={"scenario": scenario, "status": status, "message": message,
                             "dt_s": float(t[1] - t[0]), "t_final_s": float(t[-1]),
                             "n_modes": 1})
