"""Atmosphere and gravity.

Density and speed of sound come from the ``ambiance`` package (ICAO 1993 standard atmosphere,
identical to the U.S. Standard Atmosphere 1976 below 32 km), tabulated once on a uniform grid of
geometric altitude for the compiled core: ``rho`` and ``a`` are interpolated linearly (relative
density error (dh / H)^2 / 8 = 3e-7 at the 10 m spacing and a scale height H of 6.5 km, tested
against ``ambiance`` to 2e-6).

Gravity is the inverse-square law of US-76, ``g(h) = g0 (R / (R + h))^2`` with ``R = 6 356 766 m``:
9.7272 m/s^2 at 85,000 ft. The paper's appendix matrix implies 9.7295 m/s^2 (docs/paper-notes.md):
the 0.02 % difference is documented in docs/model.md and left as is.

An atmosphere is an object of the vehicle (:class:`Atmosphere`): ``US76()`` (the default) or
``Frozen(altitude_m)``, which holds density, speed of sound and gravity at their values at one
altitude (the paper's flight-path manoeuvre, a sustained climb, needs it: docs/autopilot.md).
Both pack to the same table layout for the compiled core, ``[h0, dh, n, g, rho..., a...]``:
``g > 0`` is a gravity held constant, ``g = 0`` the inverse-square law. Trim, linearisation,
the envelope check and simulation all read the vehicle's atmosphere.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from numbers import Real

import numpy as np

from l1hsv._numba import njit
from l1hsv.errors import AtmosphereRangeError
from l1hsv.units import FT  # m per ft (also imported from here)

#: Table range [m]: the range of ambiance's model, on a 10 m grid.
H_MIN_M = -5000.0
H_MAX_M = 81000.0
DH_M = 10.0


#: Header of a packed table: h0, dh, n, held gravity (0: inverse-square law).
_HEAD = 4


@lru_cache(maxsize=1)
def atmosphere_table() -> np.ndarray:
    """The US-76 table for the compiled core: ``[h0, dh, n, 0, rho..., a...]``."""
    from ambiance import Atmosphere

    h = np.arange(H_MIN_M, H_MAX_M + 0.5 * DH_M, DH_M)
    atm = Atmosphere(h)
    n = h.size
    table = np.empty(_HEAD + 2 * n)
    table[0], table[1], table[2], table[3] = H_MIN_M, DH_M, n, 0.0
    table[_HEAD : _HEAD + n] = atm.density
    table[_HEAD + n :] = atm.speed_of_sound
    table.setflags(write=False)
    return table


@njit(inline="always")
def density_and_sound_speed(h: float, table: np.ndarray) -> tuple[float, float]:
    """(rho [kg/m^3], a [m/s]) at geometric altitude ``h`` [m]; clamps outside the table."""
    n = int(table[2])
    s = (h - table[0]) / table[1]
    if not s >= 0.0:        # below the table, or NaN (a diverging run's stage): the bottom row
        s = 0.0
    elif s > n - 1.000001:
        s = n - 1.000001
    i = int(s)
    f = s - i
    rho = (1.0 - f) * table[_HEAD + i] + f * table[_HEAD + 1 + i]
    a = (1.0 - f) * table[_HEAD + n + i] + f * table[_HEAD + 1 + n + i]
    return rho, a


@njit
def gravity(h: float, g0: float, radius: float) -> float:
    """Inverse-square gravity [m/s^2] at geometric altitude ``h`` [m]."""
    r = radius / (radius + h)
    return g0 * r * r


@njit(inline="always")
def table_gravity(h: float, table: np.ndarray, g0: float, radius: float) -> float:
    """Gravity of the packed atmosphere: held (``table[3] > 0``) or inverse-square."""
    if table[3] > 0.0:
        return table[3]
    return gravity(h, g0, radius)


@njit
def air_series(h, table, g0, radius):
    """(rho, a, g) along the altitudes ``h`` [m]: the compiled core's own lookups."""
    n = h.size
    rho, a, g = np.empty(n), np.empty(n), np.empty(n)
    for i in range(n):
        rho[i], a[i] = density_and_sound_speed(h[i], table)
        g[i] = table_gravity(h[i], table, g0, radius)
    return rho, a, g


def check_altitude(h_m: float, name: str = "altitude_m") -> float:
    """Raise :class:`AtmosphereRangeError` unless ``h_m`` is finite and inside the table."""
    if isinstance(h_m, bool) or not isinstance(h_m, Real):
        raise AtmosphereRangeError(name, f"must be an altitude in m (a number), got "
                                         f"{type(h_m).__name__} {h_m!r}")
    try:
        h_m = float(h_m)
    except OverflowError:                        # an integer beyond any float
        h_m = math.inf if h_m > 0 else -math.inf
    if not np.isfinite(h_m) or not H_MIN_M <= h_m <= H_MAX_M:
        raise AtmosphereRangeError(
            name, f"{h_m!r} m is outside the atmosphere table [{H_MIN_M:g}, {H_MAX_M:g}] m "
                  f"([{H_MIN_M / FT:.0f}, {H_MAX_M / FT:.0f}] ft)")
    return h_m


@dataclass(frozen=True)
class AtmosphereState:
    """Air data at one altitude (SI)."""

    altitude_m: float
    density_kg_m3: float
    speed_of_sound_m_s: float
    gravity_m_s2: float


def air_data(h_m: float, g0: float = 9.80665, radius: float = 6356766.0,
             table: np.ndarray | None = None) -> AtmosphereState:
    """Density, speed of sound and gravity at ``h_m`` metres (validated) from a packed table
    (default: US-76)."""
    h_m = check_altitude(h_m)
    table = atmosphere_table() if table is None else table
    rho, a = density_and_sound_speed(h_m, table)
    return AtmosphereState(h_m, float(rho), float(a),
                           float(table_gravity(h_m, table, g0, radius)))


#: The atmosphere names a run may select.
ATMOSPHERES = ("us76", "frozen")


@dataclass(frozen=True)
class Atmosphere:
    """An atmosphere of the vehicle: ``name`` ("us76" or "frozen"), and for "frozen" the
    altitude whose density, speed of sound and gravity it holds. Build with :func:`US76` or
    :func:`Frozen`; :meth:`table` packs it for the compiled core (given the vehicle's gravity
    constants, from which a frozen atmosphere takes its held gravity). ``density_scale``
    multiplies the density at every altitude (a robustness dispersion; default 1)."""

    name: str = "us76"
    frozen_at_m: float | None = None
    density_scale: float = 1.0

    def __post_init__(self):
        if self.name not in ATMOSPHERES:
            raise AtmosphereRangeError("atmosphere", f"must be one of {ATMOSPHERES}, got "
                                                     f"{self.name!r}")
        if self.name == "frozen":
            if self.frozen_at_m is None:
                raise AtmosphereRangeError("atmosphere", "a frozen atmosphere needs the altitude "
                                                         "it is frozen at")
            object.__setattr__(self, "frozen_at_m", check_altitude(self.frozen_at_m,
                                                                   "frozen_at_m"))
        elif self.frozen_at_m is not None:
            raise AtmosphereRangeError("frozen_at_m", "only a frozen atmosphere has one")
        k = self.density_scale
        if isinstance(k, bool) or not isinstance(k, Real) or not 0.2 <= k <= 5.0:
            raise AtmosphereRangeError("density_scale", f"must be a factor in [0.2, 5], got "
                                                        f"{k!r}")
        object.__setattr__(self, "density_scale", float(k))

    def table(self, g0: float, radius: float) -> np.ndarray:
        """The packed table ``[h0, dh, n, g, rho..., a...]``."""
        if self.name == "us76":
            return self._scaled(atmosphere_table())
        air = air_data(self.frozen_at_m, g0, radius)
        # h0 = +inf-like: every altitude clamps to the first entry with weight exactly 1, so the
        # compiled lookup returns the held values bit for bit
        table = np.array([1e300, 1.0, 2.0, air.gravity_m_s2, air.density_kg_m3,
                          air.density_kg_m3, air.speed_of_sound_m_s, air.speed_of_sound_m_s])
        table.setflags(write=False)
        return self._scaled(table)

    def _scaled(self, table: np.ndarray) -> np.ndarray:
        """``table`` with its densities (after the 4 header entries) times the scale."""
        if self.density_scale == 1.0:
            return table
        out = table.copy()
        n = int(out[2])
        out[4:4 + n] *= self.density_scale
        out.setflags(write=False)
        return out

    def to_attr(self) -> str:
        """One string for a dataset attribute: ``us76`` or ``frozen@<altitude> m``."""
        base = self.name if self.name == "us76" else f"frozen@{self.frozen_at_m!r} m"
        return base if self.density_scale == 1.0 else f"{base}, density x {self.density_scale!r}"


def US76() -> Atmosphere:
    """The U.S. Standard Atmosphere 1976 (the default)."""
    return Atmosphere("us76")


def Frozen(altitude_m: float) -> Atmosphere:
    """Density, speed of sound and gravity held at their values at ``altitude_m``."""
    return Atmosphere("frozen", altitude_m)              # checked there, named frozen_at_m
