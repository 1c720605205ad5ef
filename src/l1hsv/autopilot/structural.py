"""Structural filters on the pitch loop's sensor path: notch and roll-off sections on the
measured pitch angle and pitch rate, before the pitch loop (its nominal feedback and its L1
predictor both see the filtered signals).

Aeroservoelastic practice: the bending modes reach the measured rates; the pitch loop feeds
them back through the servo and the elevator's hinge moment drives the beam again. A filter on
the measurement takes the loop's gain away at a bending frequency (a notch) or above a
frequency (a roll-off) at the price of phase below it. Each section has unit gain at s = 0, so
that a filter never changes a steady state.

Sections (``type`` and its parameters, frequencies in rad/s):

- ``notch``: (s^2 + 2 zeta_zero w s + w^2) / (s^2 + 2 zeta_pole w s + w^2), depth
  zeta_zero / zeta_pole at w, width set by zeta_pole;
- ``lowpass``: w / (s + w);
- ``lowpass2``: w^2 / (s^2 + 2 zeta w s + w^2);
- ``lead_lag``: (s / w_zero + 1) / (s / w_pole + 1).

Realisation (compiled, in the controller's state): a second-order section
(b0 s^2 + b1 s + b2) / (s^2 + a1 s + a2) has the states s1 (the input low-passed: s1 = u at
rest) and s2, with s1' = w s2, s2' = w (u - s1) - a1 s2 and y = (b2/a2 - b0) s1 +
(b1 - b0 a1)/w s2 + b0 u, w = sqrt(a2); a first-order section (b0 s + b1) / (s + a1) has
s' = a1 (u - s), y = (b1/a1 - b0) s + b0 u. Every state is of the size of the signal. The
packed form holds w and the output's coefficients, worked out once (:meth:`StructuralFilter.pack`),
so that the compiled loop multiplies and adds only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from l1hsv._numba import njit
from l1hsv.errors import ParameterError

#: The filtered channels, in the order of the pitch loop's state [theta, q], with their units.
CHANNELS = ("theta", "q")
CHANNEL_UNITS = ("rad", "rad/s")
#: Section types and their parameters (all positive numbers except zeta_zero >= 0).
SECTION_TYPES = {"notch": ("frequency_rad_s", "zeta_zero", "zeta_pole"),
                 "lowpass": ("frequency_rad_s",),
                 "lowpass2": ("frequency_rad_s", "zeta"),
                 "lead_lag": ("zero_rad_s", "pole_rad_s")}
#: Packed section: channel, order, then w, c1, c2, b0, a1 of the realisation above (order 2:
#: w = sqrt(a2), c1 = b2/a2 - b0, c2 = (b1 - b0 a1)/w; order 1: w = a1, c1 = b1/a1 - b0, c2 = 0).
SECTION_WIDTH = 7
#: The compiled controller takes at most this many filter states (4 bits of its structure code).
MAX_STATES = 15


@dataclass(frozen=True)
class FilterSection:
    """One section on one channel; ``params`` as :data:`SECTION_TYPES` names them."""

    channel: str
    type: str
    params: tuple[tuple[str, float], ...]
    provenance: str = ""

    def __post_init__(self):
        where = f"structural_filters.{self.channel}"
        if self.channel not in CHANNELS:
            raise ParameterError("structural_filters", f"unknown channel {self.channel!r}; "
                                                       f"known: {', '.join(CHANNELS)}")
        if self.type not in SECTION_TYPES:
            raise ParameterError(f"{where}.type", f"must be one of {sorted(SECTION_TYPES)}, "
                                                  f"got {self.type!r}")
        p = dict(self.params)
        names = SECTION_TYPES[self.type]
        for key in p:
            if key not in names:
                raise ParameterError(f"{where}.{key}", f"unknown for a {self.type} section; "
                                                       f"known: {', '.join(names)}")
        for key in names:
            v = p.get(key)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ParameterError(f"{where}.{key}", f"a {self.type} section needs a finite "
                                                       f"number, got {v!r}")
            if v < 0 or (v == 0 and key != "zeta_zero"):
                raise ParameterError(f"{where}.{key}", f"must be positive, got {v!r}")
        if self.type == "notch" and p["zeta_zero"] >= p["zeta_pole"]:
            raise ParameterError(f"{where}.zeta_zero", f"a notch needs zeta_zero < zeta_pole "
                                 f"({p['zeta_pole']!r}), got {p['zeta_zero']!r}")
        object.__setattr__(self, "params", tuple((k, float(p[k])) for k in names))

    @property
    def order(self) -> int:
        return 1 if self.type in ("lowpass", "lead_lag") else 2

    def coefficients(self) -> tuple[np.ndarray, np.ndarray]:
        """(num, den), highest power first, den monic."""
        p = dict(self.params)
        if self.type == "notch":
            w = p["frequency_rad_s"]
            return (np.array([1.0, 2 * p["zeta_zero"] * w, w * w]),
                    np.array([1.0, 2 * p["zeta_pole"] * w, w * w]))
        if self.type == "lowpass2":
            w = p["frequency_rad_s"]
            return np.array([0.0, 0.0, w * w]), np.array([1.0, 2 * p["zeta"] * w, w * w])
        if self.type == "lowpass":
            w = p["frequency_rad_s"]
            return np.array([0.0, w]), np.array([1.0, w])
        wz, wp = p["zero_rad_s"], p["pole_rad_s"]
        return np.array([wp / wz, wp]), np.array([1.0, wp])

    def response(self, w_rad_s) -> np.ndarray:
        """Frequency response at ``w_rad_s``."""
        num, den = self.coefficients()
        s = 1j * np.asarray(w_rad_s, dtype=float)
        return np.polyval(num, s) / np.polyval(den, s)

    def to_dict(self) -> dict:
        return {"type": self.type, **dict(self.params)}


@dataclass(frozen=True)
class StructuralFilter:
    """The sections on each channel, applied in order (default: none); held in the order of
    :data:`CHANNELS` (the channels are independent)."""

    sections: tuple[FilterSection, ...] = ()

    def __post_init__(self):
        # one canonical order: the channels in CHANNELS order, each channel's sections as given
        object.__setattr__(self, "sections", tuple(
            s for ch in CHANNELS for s in self.sections if s.channel == ch))
        if self.n_states > MAX_STATES:
            raise ParameterError("structural_filters", f"{self.n_states} filter states; the "
                                 f"compiled controller takes at most {MAX_STATES}")

    @property
    def n_states(self) -> int:
        return sum(s.order for s in self.sections)

    def on(self, channel: str) -> tuple[FilterSection, ...]:
        return tuple(s for s in self.sections if s.channel == channel)

    def response(self, channel: str, w_rad_s) -> np.ndarray:
        """The channel's frequency response (1 where it has no section)."""
        out = np.ones(np.shape(w_rad_s), dtype=complex)
        for s in self.on(channel):
            out = out * s.response(w_rad_s)
        return out

    def state_names(self) -> list[str]:
        """``<channel>_<section number>_s<k>`` for every state, in the packed order."""
        names = []
        count = dict.fromkeys(CHANNELS, 0)
        for s in self.sections:
            count[s.channel] += 1
            names += [f"{s.channel}_{count[s.channel]}_s{k + 1}" for k in range(s.order)]
        return names

    def state_units(self) -> list[str]:
        return [CHANNEL_UNITS[CHANNELS.index(s.channel)] for s in self.sections
                for _ in range(s.order)]

    def pack(self) -> np.ndarray:
        """[number of sections, then per section :data:`SECTION_WIDTH` values]."""
        out = [float(len(self.sections))]
        for s in self.sections:
            num, den = (np.asarray(a, dtype=float) for a in s.coefficients())
            if s.order == 2:
                b0, b1, b2 = num
                a1, a2 = den[1], den[2]
                w = float(np.sqrt(a2))
                c1, c2 = b2 / a2 - b0, (b1 - b0 * a1) / w
            else:
                b0, b1 = num
                a1 = den[1]
                w, c1, c2 = a1, b1 / a1 - b0, 0.0
            out += [float(CHANNELS.index(s.channel)), float(s.order), w, c1, c2, b0, a1]
        return np.array(out, dtype=float)

    def initial_state(self, measured) -> np.ndarray:
        """At rest with the channels at ``measured`` ([theta, q] deviations): every section's
        first state equals its input (unit gain at s = 0), the second is zero."""
        x = []
        for s in self.sections:
            x += [float(measured[CHANNELS.index(s.channel)])] + [0.0] * (s.order - 1)
        return np.array(x)

    def to_dict(self) -> dict:
        return {ch: [s.to_dict() for s in self.on(ch)] for ch in CHANNELS}


def filter_from_dict(data: dict | None, provenance: dict | None = None) -> StructuralFilter:
    """A filter from ``{channel: [{type, <params>, provenance?}, ...]}`` (a TOML table's
    arrays of inline tables, or :meth:`StructuralFilter.to_dict`)."""
    if not data:
        return StructuralFilter()
    if not isinstance(data, dict):
        raise ParameterError("structural_filters", f"must be a table, got {data!r}")
    sections = []
    for ch, items in data.items():
        if ch == "provenance":
            continue
        if ch not in CHANNELS:
            raise ParameterError(f"structural_filters.{ch}", f"unknown channel; known: "
                                                             f"{', '.join(CHANNELS)}")
        if not isinstance(items, list):
            raise ParameterError(f"structural_filters.{ch}", "must be an array of sections")
        for i, item in enumerate(items):
            if not isinstance(item, dict) or "type" not in item:
                raise ParameterError(f"structural_filters.{ch}[{i}]",
                                     "a section is a table with a type")
            params = {k: v for k, v in item.items() if k not in ("type", "provenance")}
            sections.append(FilterSection(ch, item["type"], tuple(params.items()),
                                          str(item.get("provenance", ""))))
    return StructuralFilter(tuple(sections))


@njit(inline="always")
def sensor_filter_at(z, o, F, u0, u1, dz, xm, deriv):
    """Filter the measured channels ``u0`` (theta) and ``u1`` (q) through the sections packed
    in ``F`` (:meth:`StructuralFilter.pack`), whose states start at ``z[o]``; writes the
    filtered values to ``xm[0], xm[1]`` and, with ``deriv``, the states' derivatives to
    ``dz``."""
    y0 = u0
    y1 = u1
    k = o
    for i in range(int(F[0])):
        b = 1 + SECTION_WIDTH * i
        ch = F[b]
        w, c1, c2, b0, a1 = F[b + 2], F[b + 3], F[b + 4], F[b + 5], F[b + 6]
        u = y0 if ch == 0.0 else y1
        if F[b + 1] == 2.0:
            s1, s2 = z[k], z[k + 1]
            y = c1 * s1 + c2 * s2 + b0 * u
            if deriv:
                dz[k] = w * s2
                dz[k + 1] = w * (u - s1) - a1 * s2
            k += 2
        else:
            s1 = z[k]
            y = c1 * s1 + b0 * u
            if deriv:
                dz[k] = w * (u - s1)
            k += 1
        if ch == 0.0:
            y0 = y
        else:
            y1 = y
    xm[0] = y0
    xm[1] = y1
