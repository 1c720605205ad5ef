"""Open-loop fixed-step RK4 of the vehicle alone (constant input), compiled.

The closed-loop simulator (plant + servo + autopilot) has its own loop; this one serves the
plant's own checks: energy conservation and the comparison of the linear model with a
small-perturbation nonlinear run.
"""

from __future__ import annotations

import numpy as np

from l1hsv._numba import njit
from l1hsv._rk4 import combine, stage
from l1hsv.errors import ParameterError
from l1hsv.vehicle import kernel


@njit
def _rk4(x0, u, P, atm, dt, n_steps, every):
    nx = x0.size
    n_rec = n_steps // every + 1
    out = np.empty((n_rec, nx))
    x = x0.copy()
    k1 = np.empty(nx)
    k2 = np.empty(nx)
    k3 = np.empty(nx)
    k4 = np.empty(nx)
    out[0] = x
    r = 1
    for step in range(1, n_steps + 1):
        kernel.vehicle_rhs(x, u, P, atm, k1)
        kernel.vehicle_rhs(stage(x, k1, 0.5 * dt), u, P, atm, k2)
        kernel.vehicle_rhs(stage(x, k2, 0.5 * dt), u, P, atm, k3)
        kernel.vehicle_rhs(stage(x, k3, dt), u, P, atm, k4)
        x = combine(x, k1, k2, k3, k4, dt)
        if step % every == 0:
            out[r] = x
            r += 1
    return out


def simulate_open_loop(vehicle, x0, u, dt: float, t_final: float, record_every: int = 1):
    """Integrate ``vehicle`` from ``x0`` with constant input ``u``; returns ``(t, X)``."""
    x0 = np.ascontiguousarray(x0, dtype=float)
    u = np.ascontiguousarray(u, dtype=float)
    if x0.shape != (vehicle.n_states,):
        raise ParameterError("x0", f"must have shape ({vehicle.n_states},), got {x0.shape}")
    if not (np.isfinite(dt) and dt > 0):
        raise ParameterError("dt", f"must be a positive step in s, got {dt!r}")
    if not (np.isfinite(t_final) and t_final >= dt):
        raise ParameterError("t_final", f"must be at least dt = {dt!r} s, got {t_final!r}")
    n_steps = round(t_final / dt)
    every = max(int(record_every), 1)
    P, atm = vehicle.packed
    X = _rk4(x0, u, P, atm, float(dt), n_steps, every)
    t = np.arange(X.shape[0]) * dt * every
    return t, X
