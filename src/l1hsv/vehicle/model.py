"""The friendly layer over the compiled kernel: :class:`Vehicle`.

A ``Vehicle`` is built from validated :class:`~l1hsv.vehicle.params.VehicleParams`; it packs them
once for the compiled core (the one boundary where parameters become plain arrays) and offers the
state layout with names and units, the right-hand side, the energy and air data.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from numbers import Real

import numpy as np

from l1hsv.errors import ParameterError
from l1hsv.vehicle import kernel
from l1hsv.vehicle.atmosphere import US76, Atmosphere, Frozen, air_data
from l1hsv.vehicle.params import VehicleParams, paper_params

INPUT_NAMES = ("T", "M_a")
INPUT_UNITS = ("N", "N m")


def state_names(n_modes: int) -> tuple[str, ...]:
    xi = tuple(f"xi{i + 1}" for i in range(n_modes))
    dxi = tuple(f"xi{i + 1}_dot" for i in range(n_modes))
    return ("h", "V", "gamma", "theta", "q", "delta_e", "delta_e_dot", *xi, *dxi)


def state_units(n_modes: int) -> tuple[str, ...]:
    return ("m", "m/s", "rad", "rad", "rad/s", "rad", "rad/s",
            *("m",) * n_modes, *("m/s",) * n_modes)


def _floats(value, key: str) -> np.ndarray:
    """``value`` as a contiguous float array, or :class:`ParameterError` naming ``key``."""
    try:
        return np.ascontiguousarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(key, f"must be an array of numbers, got {value!r:.60}") from None


@dataclass(frozen=True)
class Vehicle:
    """The flexible vehicle: parameters and atmosphere, plus the packed arrays of the compiled
    core. Trim, linearisation, the envelope check and simulation all use its atmosphere."""

    params: VehicleParams = field(default_factory=paper_params)
    atmosphere: Atmosphere = field(default_factory=US76)

    def __post_init__(self):
        if not isinstance(self.params, VehicleParams):
            raise ParameterError("params", f"must be a VehicleParams, got {type(self.params)!r}")
        if not isinstance(self.atmosphere, Atmosphere):
            raise ParameterError("atmosphere", f"must be an Atmosphere (US76() or Frozen(h)), "
                                               f"got {self.atmosphere!r}")
        try:
            object.__setattr__(self, "_P", kernel.pack_params(self.params))
        except (OverflowError, FloatingPointError, ZeroDivisionError) as exc:
            # each number valid alone, together beyond a float (a beam of 1e-300 m: its
            # modes' beta = 1.9e300 1/m)
            raise ParameterError("params", f"the parameters give numbers beyond a float "
                                           f"(length {self.params.length!r} m, EI "
                                           f"{self.params.EI!r} N m^2): {exc}") from None
        object.__setattr__(self, "_atm", self.atmosphere.table(self.params.g0,
                                                                self.params.earth_radius))

    @classmethod
    def paper(cls, n_modes: int = 1, atmosphere: Atmosphere | None = None) -> Vehicle:
        """The paper's vehicle (shipped parameter set) with ``n_modes`` modes."""
        return cls(paper_params(n_modes), atmosphere or US76())

    def with_atmosphere(self, atmosphere: Atmosphere | str, altitude_m: float | None = None
                        ) -> Vehicle:
        """The same vehicle in another atmosphere: an :class:`Atmosphere`, or its name
        ("us76"; "frozen" with the ``altitude_m`` it is frozen at, which "us76" ignores, so
        that a caller may pass the run's altitude whatever the name; a name keeps this
        vehicle's density scale)."""
        if isinstance(atmosphere, str):
            if atmosphere == "frozen":
                if altitude_m is None:
                    raise ParameterError("atmosphere", "'frozen' needs the altitude it is "
                                                       "frozen at")
                atmosphere = Frozen(altitude_m)
            elif atmosphere == "us76":
                atmosphere = US76()
            else:
                raise ParameterError("atmosphere", f"must be 'us76' or 'frozen', got "
                                                   f"{atmosphere!r}")
            import dataclasses

            atmosphere = dataclasses.replace(atmosphere,
                                             density_scale=self.atmosphere.density_scale)
        return Vehicle(self.params, atmosphere)

    def air_data(self, h_m: float):
        """Density, speed of sound and gravity of this vehicle's atmosphere at ``h_m``."""
        return air_data(h_m, self.params.g0, self.params.earth_radius, self._atm)

    @property
    def packed(self) -> tuple[np.ndarray, np.ndarray]:
        """``(P, atm)``: the float arrays the compiled functions take."""
        return self._P, self._atm

    @property
    def n_modes(self) -> int:
        return self.params.n_modes

    @property
    def n_states(self) -> int:
        return kernel.n_states(self.n_modes)

    @property
    def state_names(self) -> tuple[str, ...]:
        return state_names(self.n_modes)

    @property
    def state_units(self) -> tuple[str, ...]:
        return state_units(self.n_modes)

    def state(self, **values: float) -> np.ndarray:
        """A state vector from named entries (SI, rad); missing entries are zero. ``xi`` and
        ``xi_dot`` may be given as sequences of all modes."""
        x = np.zeros(self.n_states)
        names = self.state_names
        for key, val in values.items():
            if key in ("xi", "xi_dot"):
                arr = np.atleast_1d(np.asarray(val, dtype=float))
                if arr.size != self.n_modes:
                    raise ParameterError(key, f"needs {self.n_modes} value(s), got {arr.size}")
                start = kernel.XI0 + (0 if key == "xi" else self.n_modes)
                x[start : start + self.n_modes] = arr
            elif key in names:
                i = names.index(key)
                if isinstance(val, bool) or not isinstance(val, Real):
                    raise ParameterError(key, f"must be a number [{self.state_units[i]}], got "
                                              f"{type(val).__name__} {val!r}")
                x[i] = float(val)
            else:
                raise ParameterError(key, "unknown state; known: " + ", ".join(names))
        return x

    def _check(self, x, u):
        x, u = _floats(x, "x"), _floats(u, "u")
        if x.shape != (self.n_states,):
            raise ParameterError("x", f"must have shape ({self.n_states},), got {x.shape}")
        if u.shape != (2,):
            raise ParameterError("u", f"must have shape (2,) = [T, M_a], got {u.shape}")
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(u))):
            raise ParameterError("x", "state and input must be finite")
        if x[kernel.V] <= 0:
            raise ParameterError("V", f"speed must be > 0 m/s, got {x[kernel.V]!r}")
        return x, u

    def rhs(self, x, u) -> np.ndarray:
        """``dx/dt`` at state ``x`` and input ``u = [T, M_a]``."""
        x, u = self._check(x, u)
        dx = np.empty_like(x)
        kernel.vehicle_rhs(x, u, self._P, self._atm, dx)
        return dx

    def energy(self, x) -> float:
        """Kinetic + strain + gravitational energy [J]."""
        x, _ = self._check(x, np.zeros(2))
        return float(kernel.energy(x, self._P, self._atm))

    def aero(self, x) -> dict[str, float]:
        """Lift [N], drag [N], pitching moment [N m] and alpha [rad] at state ``x``."""
        x, _ = self._check(x, np.zeros(2))
        alpha = x[kernel.THETA] - x[kernel.GAMMA]
        L, D, M = kernel.aero_forces(x[kernel.H], x[kernel.V], alpha, x[kernel.DE], self._P,
                                     self._atm)
        return {"lift_N": float(L), "drag_N": float(D), "moment_Nm": float(M), "alpha_rad": alpha}
