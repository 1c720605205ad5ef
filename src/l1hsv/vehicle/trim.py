"""Trim: the steady flight condition at a given speed, altitude and flight-path angle.

At trim the rates vanish (``q = delta_e' = xi' = 0``) and so must the accelerations
``V', gamma', theta'', delta_e'', xi''``: ``4 + n`` equations in the ``4 + n`` unknowns
``theta, delta_e, xi_1..n, T, M_a`` (the paper's ``f2(x*) + G(x*) u* = 0``, Section IV-A). They are
solved by Powell's hybrid method (``scipy.optimize.root``) on scaled unknowns; the result keeps the
solver's own ``OptimizeResult``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from numbers import Real
from typing import Any

import numpy as np
from scipy.optimize import OptimizeResult, root

from l1hsv.errors import AtmosphereRangeError, ParameterError, TrimError
from l1hsv.units import FT
from l1hsv.vehicle import kernel
from l1hsv.vehicle.atmosphere import H_MAX_M, H_MIN_M, check_altitude
from l1hsv.vehicle.model import INPUT_NAMES, Vehicle
from l1hsv.vehicle.reference import PAPER_ALTITUDE_FT, PAPER_SPEED_M_S

#: Residual norm above which a converged-looking solution is still rejected.
TRIM_TOLERANCE = 1e-9
#: |gamma| below which a point can be trimmed (chosen: the climbs and dives of the paper's
#: manoeuvres are a few degrees; the aero model is fitted near level flight)
GAMMA_LIMIT_RAD = math.radians(30.0)
#: Scales of the unknowns [theta rad, delta rad, xi m..., T N, M_a N m] for the solver.
_T_SCALE, _MA_SCALE, _XI_SCALE, _ANGLE_SCALE = 1e4, 1e3, 0.1, 0.1



@dataclass(frozen=True)
class OperatingPoint:
    """A trimmed flight condition: state ``x`` (SI, in the order and units of
    ``vehicle.state_names`` / ``vehicle.state_units``: h [m], V [m/s], gamma, theta [rad],
    q [rad/s], delta_e [rad], delta_e_dot [rad/s], the modal amplitudes xi [m], their rates
    [m/s]), input ``u`` (thrust T
    [N], actuator moment M_a [N m]), the residuals of the trim equations and the solver's
    result. :meth:`to_dict` gives it labelled, with the units in the keys."""

    vehicle: Vehicle
    x: np.ndarray
    u: np.ndarray
    residuals: np.ndarray
    solver_result: OptimizeResult = field(repr=False)

    @property
    def residual_norm(self) -> float:
        """Euclidean norm of the (scaled) trim residuals."""
        return float(np.linalg.norm(self.residuals))

    @property
    def alpha(self) -> float:
        """Angle of attack theta - gamma [rad]."""
        return float(self.x[kernel.THETA] - self.x[kernel.GAMMA])

    @property
    def xi(self) -> np.ndarray:
        """The modal amplitudes of the beam, one per mode [m] (a copy)."""
        n = self.vehicle.n_modes
        return self.x[kernel.XI0 : kernel.XI0 + n].copy()

    def to_dict(self) -> dict[str, Any]:
        """Labelled summary with units in the keys (JSON-ready)."""
        x, u = self.x, self.u
        air = self.vehicle.air_data(x[kernel.H])
        return {
            "speed_m_s": float(x[kernel.V]),
            "altitude_m": float(x[kernel.H]),
            "altitude_ft": float(x[kernel.H] / FT),
            "gamma_deg": math.degrees(x[kernel.GAMMA]),
            "mach": float(x[kernel.V] / air.speed_of_sound_m_s),
            "atmosphere": self.vehicle.atmosphere.to_attr(),
            "density_kg_m3": air.density_kg_m3,
            "gravity_m_s2": air.gravity_m_s2,
            "theta_deg": math.degrees(x[kernel.THETA]),
            "alpha_deg": math.degrees(self.alpha),
            "delta_e_deg": math.degrees(x[kernel.DE]),
            "xi_m": [float(v) for v in self.xi],
            "thrust_N": float(u[0]),
            "actuator_moment_Nm": float(u[1]),
            "residual_norm": self.residual_norm,
            "n_modes": self.vehicle.n_modes,
            "solver": {"success": bool(self.solver_result.success),
                       "message": str(self.solver_result.message),
                       "nfev": int(self.solver_result.nfev)},
        }


def _residual_scale(V: float) -> np.ndarray:
    return np.array([1.0, V])  # V' [m/s^2], V gamma' [m/s^2]


def _real(value, key: str) -> float:
    """``value`` as a float, or :class:`ParameterError` naming ``key`` (None, a bool, a string
    or a number too large for a float)."""
    if isinstance(value, bool) or not isinstance(value, Real):
        raise ParameterError(key, f"must be a number, got {type(value).__name__} {value!r}")
    try:
        return float(value)
    except OverflowError:                        # an integer beyond 1.8e308
        digits = len(str(abs(value)))
        raise ParameterError(key, f"must be a number a float can hold (|x| < 1.8e308), got "
                                  f"an integer of {digits} digits") from None


def trim(vehicle: Vehicle | None = None, speed_m_s: float = PAPER_SPEED_M_S,
         altitude_m: float | None = None, gamma_rad: float = 0.0, *,
         altitude_ft: float | None = None, guess: OperatingPoint | None = None) -> OperatingPoint:
    """Trim ``vehicle`` (default: the paper's) at a speed, altitude and flight-path angle.

    ``speed_m_s`` [m/s] > 0; the altitude in metres or feet (default 85,000 ft), inside the
    atmosphere table; ``gamma_rad`` [rad] strictly within +-30 deg (:data:`GAMMA_LIMIT_RAD`);
    ``guess``: a trim of the same vehicle (same mode count) near the point, the solver's start
    (default: the beam's static sag, mid-range alpha and delta_e). Raises :class:`TrimError`
    with diagnostics when the solver fails or the solution leaves the aerodynamic model's
    validity range or needs negative thrust.
    """
    if vehicle is not None and not isinstance(vehicle, Vehicle):
        raise ParameterError("vehicle", f"must be a Vehicle (e.g. Vehicle.paper()) or None, got "
                                        f"{type(vehicle).__name__}")
    V = _real(speed_m_s, "speed_m_s")
    gam = _real(gamma_rad, "gamma_rad")
    if altitude_m is not None and altitude_ft is not None:
        raise ParameterError("altitude", "give altitude_m or altitude_ft, not both")
    if altitude_ft is not None:
        h_ft = _real(altitude_ft, "altitude_ft")
        try:
            h = check_altitude(h_ft * FT, "altitude_ft")
        except AtmosphereRangeError:             # named and shown in the unit it was given in
            raise AtmosphereRangeError(
                "altitude_ft", f"{h_ft!r} ft is outside the atmosphere table "
                               f"[{H_MIN_M / FT:.0f}, {H_MAX_M / FT:.0f}] ft") from None
    else:
        h = check_altitude(PAPER_ALTITUDE_FT * FT if altitude_m is None
                           else _real(altitude_m, "altitude_m"), "altitude_m")
    if guess is not None and not isinstance(guess, OperatingPoint):
        raise ParameterError("guess", f"must be an OperatingPoint (a trim's result) or None, "
                                      f"got {type(guess).__name__}")
    vehicle = vehicle or Vehicle.paper()
    if guess is not None and guess.vehicle.n_modes != vehicle.n_modes:
        raise ParameterError("guess", f"is a trim of a vehicle with {guess.vehicle.n_modes} "
                                      f"mode(s); this vehicle has {vehicle.n_modes}")
    if not (math.isfinite(V) and V > 0):
        raise ParameterError("speed_m_s", f"must be a positive finite speed, got {speed_m_s!r}")
    if not (math.isfinite(gam) and abs(gam) < GAMMA_LIMIT_RAD):
        shown = f"{gam:g} rad ({math.degrees(gam):g} deg)" if math.isfinite(gam) else repr(gam)
        raise ParameterError("gamma_rad", f"must be finite and strictly between -30 and +30 deg "
                                          f"(+-0.5236 rad), got {shown}")

    p = vehicle.params
    n = p.n_modes
    P, atm = vehicle.packed
    a = vehicle.air_data(h).speed_of_sound_m_s
    mach = V / a
    if not p.mach_min <= mach <= p.mach_max:
        lo, hi = p.mach_min * a, p.mach_max * a
        # the bounds shown rounded inwards (to 0.1), so that a speed shown inside is accepted;
        # the Mach number with the digits that put it outside (10.0002, not 10)
        m_shown = f"{mach:.3g}"
        if p.mach_min <= float(m_shown) <= p.mach_max:
            m_shown = f"{mach:.6g}"
        shown = (f"[{math.ceil(lo * 10) / 10:.1f}, {math.floor(hi * 10) / 10:.1f}] m/s "
                 f"([{math.ceil(lo / FT * 10) / 10:.1f}, {math.floor(hi / FT * 10) / 10:.1f}] "
                 f"ft/s)")
        raise TrimError(f"trim at V = {V:g} m/s ({V / FT:g} ft/s), h = {h:g} m ({h / FT:g} ft) "
                        f"is at Mach {m_shown}, outside the aero model's range "
                        f"[{p.mach_min:g}, {p.mach_max:g}]: at this altitude the speed must be "
                        f"in {shown}",
                        {"speed_m_s": V, "altitude_m": h, "mach": mach, "residuals": [],
                         "speed_range_m_s": (lo, hi)})
    scales = np.concatenate([[_ANGLE_SCALE, _ANGLE_SCALE], np.full(n, _XI_SCALE),
                             [_T_SCALE, _MA_SCALE]])
    rscale = np.concatenate([[1.0, V, 1.0, 1.0], np.full(n, 1.0)])
    x = np.zeros(vehicle.n_states)
    x[kernel.H], x[kernel.V], x[kernel.GAMMA] = h, V, gam
    dx = np.empty_like(x)
    u = np.zeros(2)

    def unpack(s):
        y = s * scales
        x[kernel.THETA] = gam + y[0]
        x[kernel.DE] = y[1]
        x[kernel.XI0 : kernel.XI0 + n] = y[2 : 2 + n]
        u[0], u[1] = y[2 + n], y[3 + n]

    def residual(s):
        unpack(s)
        kernel.vehicle_rhs(x, u, P, atm, dx)
        r = np.concatenate([[dx[kernel.V], dx[kernel.GAMMA], dx[kernel.Q], dx[kernel.DDE]],
                            dx[kernel.XI0 + n :]])
        return r * rscale

    if guess is not None:
        y0 = np.concatenate([[guess.alpha, guess.x[kernel.DE]], guess.xi, guess.u])
    else:
        # static beam deflection under its own weight, mid-range alpha and delta
        m = p.modes
        xi0 = np.linalg.solve(p.EI * m.K3, p.sigma * p.g0 * m.b1)
        y0 = np.concatenate([[0.02, 0.1], xi0, [1e4, 0.0]])
    # an absurd vehicle (a wing of 1e300 m^2) overflows inside the solver: the residual below
    # says so as the one error, with no RuntimeWarning of numpy's before it
    with np.errstate(over="ignore", invalid="ignore"):
        sol = root(residual, y0 / scales, method="hybr", options={"xtol": 1e-13})
        res = residual(sol.x)
        res_norm = float(np.linalg.norm(res))
    unpack(sol.x)
    diag = {"speed_m_s": V, "altitude_m": h, "gamma_rad": gam,
            "theta_rad": float(x[kernel.THETA]), "delta_e_rad": float(x[kernel.DE]),
            "xi_m": x[kernel.XI0 : kernel.XI0 + n].tolist(),
            "thrust_N": float(u[0]), "actuator_moment_Nm": float(u[1]),
            "residuals": res.tolist(), "solver_message": str(sol.message), "nfev": int(sol.nfev)}
    at = f"at V = {V:g} m/s, h = {h:g} m, gamma = {math.degrees(gam):g} deg"
    # the residual decides: MINPACK's hybr also reports "not making good progress" when its step
    # tolerance is finer than it can reach at a solution (residual norms 4.6e-15 seen)
    if not np.all(np.isfinite(res)) or res_norm > TRIM_TOLERANCE:
        raise TrimError(f"trim did not converge {at}: {' '.join(str(sol.message).split())} "
                        f"(residual norm {res_norm:.3g})", diag)
    alpha = x[kernel.THETA] - gam
    if not p.alpha_min <= alpha <= p.alpha_max:
        raise TrimError(f"no trim {at} inside the aero model's alpha range "
                        f"[{math.degrees(p.alpha_min):g}, {math.degrees(p.alpha_max):g}] deg: "
                        f"the solver's solution has alpha = {math.degrees(alpha):.3f} deg", diag)
    de = x[kernel.DE]
    if not p.delta_min <= de <= p.delta_max:
        raise TrimError(f"no trim {at} inside the aero model's delta_e range "
                        f"[{math.degrees(p.delta_min):g}, {math.degrees(p.delta_max):g}] deg: "
                        f"the solver's solution has delta_e = {math.degrees(de):.3f} deg", diag)
    if u[0] < 0:
        raise TrimError(f"trim {at} needs negative thrust T = {u[0]:.4g} N", diag)
    x_out, u_out = x.copy(), u.copy()
    x_out.setflags(write=False)
    u_out.setflags(write=False)
    return OperatingPoint(vehicle=vehicle, x=x_out, u=u_out, residuals=res, solver_result=sol)


__all__ = ["INPUT_NAMES", "OperatingPoint", "trim"]
