"""Atmosphere and gravity.

Density and speed of sound come from the ``ambiance`` package (ICAO 1993 standard atmosphere,
identical to the U.S. Standard Atmosphere 1976 below 32 km), tabulated once on a uniform grid of
geometric altitude for the compiled core: ``rho`` and ``a`` are interpolated linearly (relative
density error (dh / H)^2 / 8 = 3e-7 at the 10 m spacing and a scale height H of 6.5 km, tested
against ``ambiance`` to 2e-6).

Gravity is the inverse-square law of US-76, ``g(h) = g0 (R / (R + h))^2`` with ``R = 6 356 766 m``:
9.7272 m/s^2 at 85,000 ft. The paper's appendix matrix implies 9.7297 m/s^2 (NOTES.md section 1):
the 0.02 % difference is documented in docs/model.md and left as is.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from l1hsv._numba import njit
from l1hsv.errors import AtmosphereRangeError
from l1hsv.units import FT  # m per ft (also imported from here)

#: Table range [m]: the range of ambiance's model, on a 10 m grid.
H_MIN_M = -5000.0
H_MAX_M = 81000.0
DH_M = 10.0


@lru_cache(maxsize=1)
def atmosphere_table() -> np.ndarray:
    """Packed table for the compiled core: ``[h0, dh, n, rho..., a...]``."""
    from ambiance import Atmosphere

    h = np.arange(H_MIN_M, H_MAX_M + 0.5 * DH_M, DH_M)
    atm = Atmosphere(h)
    n = h.size
    table = np.empty(3 + 2 * n)
    table[0], table[1], table[2] = H_MIN_M, DH_M, n
    table[3 : 3 + n] = atm.density
    table[3 + n :] = atm.speed_of_sound
    table.setflags(write=False)
    return table


@njit(inline="always")
def density_and_sound_speed(h: float, table: np.ndarray) -> tuple[float, float]:
    """(rho [kg/m^3], a [m/s]) at geometric altitude ``h`` [m]; clamps outside the table."""
    n = int(table[2])
    s = (h - table[0]) / table[1]
    if s < 0.0:
        s = 0.0
    elif s > n - 1.000001:
        s = n - 1.000001
    i = int(s)
    f = s - i
    rho = (1.0 - f) * table[3 + i] + f * table[4 + i]
    a = (1.0 - f) * table[3 + n + i] + f * table[4 + n + i]
    return rho, a


@njit
def gravity(h: float, g0: float, radius: float) -> float:
    """Inverse-square gravity [m/s^2] at geometric altitude ``h`` [m]."""
    r = radius / (radius + h)
    return g0 * r * r


def check_altitude(h_m: float, name: str = "altitude_m") -> float:
    """Raise :class:`AtmosphereRangeError` unless ``h_m`` is finite and inside the table."""
    h_m = float(h_m)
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


def air_data(h_m: float, g0: float = 9.80665, radius: float = 6356766.0) -> AtmosphereState:
    """Density, speed of sound and gravity at ``h_m`` metres (validated)."""
    h_m = check_altitude(h_m)
    rho, a = density_and_sound_speed(h_m, atmosphere_table())
    return AtmosphereState(h_m, float(rho), float(a), float(gravity(h_m, g0, radius)))
