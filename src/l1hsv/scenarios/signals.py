"""Command signals: hold, step, ramp, doublet, sum and tabulated series, each compiled to
piecewise-linear breakpoints (a jump is two breakpoints at one time; the value there is the
later one). Part of :mod:`l1hsv.scenarios`."""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from l1hsv.errors import ParameterError
from l1hsv.units import DEG, FT

CHANNELS = ("gamma", "speed", "altitude")
OUTER_MODES = ("gamma", "altitude")
#: SI unit of each channel, as it appears in names (``steady_state_error_rad``).
CHANNEL_UNIT = {"gamma": "rad", "speed": "m_s", "altitude": "m"}
#: Units accepted at the edges (TOML keys, CSV headers): suffix -> factor to SI.
UNITS = {
    "gamma": {"rad": 1.0, "deg": DEG},
    "speed": {"m_s": 1.0, "ft_s": FT},
    "altitude": {"m": 1.0, "ft": FT},
}


def _finite(value, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating | np.integer):
        raise ParameterError(where, f"must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ParameterError(where, f"must be finite, got {value!r}")
    return value


def _time(value, where: str) -> float:
    value = _finite(value, where)
    if value < 0.0:
        raise ParameterError(where, f"must be >= 0 s, got {value!r}")
    return value



def _eval(tb: np.ndarray, vb: np.ndarray, t: float, side: str) -> float:
    """Value of the piecewise-linear (tb, vb) at ``t``; at a jump the later value
    (``side="right"``) or the limit from the left (``side="left"``)."""
    i = int(np.searchsorted(tb, t, side=side))
    if i == 0:
        return float(vb[0])
    if i == len(tb):
        return float(vb[-1])
    t0, t1 = tb[i - 1], tb[i]
    return float(vb[i - 1] + (vb[i] - vb[i - 1]) * (t - t0) / (t1 - t0))


def _eval_right(tb: np.ndarray, vb: np.ndarray, t: float) -> float:
    return _eval(tb, vb, t, "right")


def _eval_left(tb: np.ndarray, vb: np.ndarray, t: float) -> float:
    return _eval(tb, vb, t, "left")


def _clip(tb: list[float], vb: list[float], t_final: float) -> tuple[np.ndarray, np.ndarray]:
    """Breakpoints restricted to ``[0, t_final]``, with points at both ends."""
    tb_a, vb_a = np.asarray(tb, float), np.asarray(vb, float)
    keep = tb_a <= t_final
    t_out, v_out = list(tb_a[keep]), list(vb_a[keep])
    if not t_out or t_out[0] > 0.0:
        t_out.insert(0, 0.0)
        v_out.insert(0, _eval_left(tb_a, vb_a, 0.0) if len(tb_a) else 0.0)
    if t_out[-1] < t_final:
        t_out.append(t_final)
        v_out.append(_eval_left(tb_a, vb_a, t_final))
    return _collapse(t_out, v_out)


def _collapse(t: list[float], v: list[float]) -> tuple[np.ndarray, np.ndarray]:
    """Keep the first and last point of each run of equal times (one if their values agree)."""
    t_out, v_out = [], []
    i = 0
    while i < len(t):
        j = i
        while j + 1 < len(t) and t[j + 1] == t[i]:
            j += 1
        t_out.append(t[i])
        v_out.append(v[i])
        if j > i and v[j] != v[i]:
            t_out.append(t[j])
            v_out.append(v[j])
        i = j + 1
    return np.asarray(t_out, float), np.asarray(v_out, float)


@dataclass(frozen=True)
class Hold:
    """Hold the trim value for the whole run."""

    def breakpoints(self, initial: float, t_final_s: float):
        return np.array([0.0, t_final_s]), np.array([initial, initial])


@dataclass(frozen=True)
class Step:
    """The trim value until ``t_s``, then ``to`` (absolute, SI)."""

    t_s: float
    to: float

    def __post_init__(self):
        object.__setattr__(self, "t_s", _time(self.t_s, "t_s"))
        object.__setattr__(self, "to", _finite(self.to, "to"))

    def breakpoints(self, initial: float, t_final_s: float):
        return _clip([0.0, self.t_s, self.t_s], [initial, initial, self.to], t_final_s)


@dataclass(frozen=True)
class Ramp:
    """The trim value until ``t_start_s``, linear to ``to`` at ``t_end_s``, then ``to``."""

    t_start_s: float
    t_end_s: float
    to: float

    def __post_init__(self):
        object.__setattr__(self, "t_start_s", _time(self.t_start_s, "t_start_s"))
        object.__setattr__(self, "t_end_s", _time(self.t_end_s, "t_end_s"))
        object.__setattr__(self, "to", _finite(self.to, "to"))
        if self.t_end_s <= self.t_start_s:
            raise ParameterError("t_end_s", f"must be after t_start_s = {self.t_start_s} s, "
                                            f"got {self.t_end_s} s")

    def breakpoints(self, initial: float, t_final_s: float):
        return _clip([0.0, self.t_start_s, self.t_end_s], [initial, initial, self.to], t_final_s)


@dataclass(frozen=True)
class Doublet:
    """``trim + amplitude`` on ``[t_s, t_s + width_s)``, ``trim - amplitude`` for the next
    ``width_s``, then the trim value."""

    t_s: float
    amplitude: float
    width_s: float

    def __post_init__(self):
        object.__setattr__(self, "t_s", _time(self.t_s, "t_s"))
        object.__setattr__(self, "amplitude", _finite(self.amplitude, "amplitude"))
        object.__setattr__(self, "width_s", _finite(self.width_s, "width_s"))
        if self.width_s <= 0.0:
            raise ParameterError("width_s", f"must be > 0 s, got {self.width_s}")

    def breakpoints(self, initial: float, t_final_s: float):
        t, w, a = self.t_s, self.width_s, self.amplitude
        return _clip([0.0, t, t, t + w, t + w, t + 2 * w, t + 2 * w],
                     [initial, initial, initial + a, initial + a, initial - a, initial - a,
                      initial], t_final_s)


def _csv_number(text: str) -> float:
    """A CSV field as a number: float()'s syntax without its digit separators (it read "5_0"
    as 50, a typo taken for a value)."""
    if "_" in text:
        raise ValueError(text)
    return float(text)


@dataclass(frozen=True)
class Series:
    """A tabulated signal (SI): ``time_s`` non-decreasing (a time may appear twice, a jump),
    ``value`` finite. Held at the end values outside its span. Build from CSV with
    :meth:`from_csv`."""

    time_s: tuple[float, ...]
    value: tuple[float, ...]
    source: str = field(default="", compare=False)

    def __post_init__(self):
        arrays = []
        for name in ("time_s", "value"):
            raw = getattr(self, name)
            try:          # numbers, not strings (of digits or not: "a" raised a ValueError)
                if isinstance(raw, str | bytes) or any(isinstance(x, str | bytes | bool)
                                                       for x in np.ravel(np.asarray(raw,
                                                                                   dtype=object))):
                    raise TypeError
                arrays.append(np.asarray(raw, dtype=float))
            except (TypeError, ValueError):
                raise ParameterError(name, f"must be a sequence of numbers, got {raw!r:.60}") \
                    from None
        t, v = arrays
        if t.ndim != 1 or v.shape != t.shape or t.size < 1:
            raise ParameterError("time_s", f"time_s and value must be 1-D of equal length >= 1, "
                                           f"got shapes {t.shape} and {v.shape}")
        if not np.all(np.isfinite(t)):
            raise ParameterError("time_s", "must be finite")
        if not np.all(np.isfinite(v)):
            bad = int(np.flatnonzero(~np.isfinite(v))[0])
            raise ParameterError("value", f"must be finite; entry {bad} (from 0) is "
                                          f"{float(v[bad])}")
        if t[0] < 0.0:
            raise ParameterError("time_s", f"must start at >= 0 s, got {t[0]}")
        d = np.diff(t)
        if np.any(d < 0.0):
            bad = int(np.flatnonzero(d < 0.0)[0]) + 1
            raise ParameterError("time_s", f"must be non-decreasing; entry {bad} (from 0, "
                                           f"{t[bad]} s) is before entry {bad - 1} "
                                           f"({t[bad - 1]} s)")
        if np.any((d[1:] == 0.0) & (d[:-1] == 0.0)):
            raise ParameterError("time_s", "a time may repeat at most once (a jump)")
        object.__setattr__(self, "time_s", tuple(float(x) for x in t))
        object.__setattr__(self, "value", tuple(float(x) for x in v))

    @classmethod
    def from_csv(cls, path, channel: str) -> Series:
        """Read a CSV with a ``time_s`` column and one value column named ``<channel>_<unit>``
        (``gamma_deg``, ``gamma_rad``, ``speed_m_s``, ``speed_ft_s``, ``altitude_ft``,
        ``altitude_m``); values are converted to SI."""
        _check_channel(channel, "channel")
        from l1hsv._io import read_text_file

        text = read_text_file(path, "CSV series")      # "" named as such, not "."
        path = Path(path)
        try:        # each row with its line in the file (comments and blank lines counted)
            reader = csv.reader(text.splitlines())
            rows = [(reader.line_num, r) for r in reader
                    if r and not r[0].lstrip().startswith("#")]
        except csv.Error as exc:
            raise ParameterError("path", f"{path}: not a CSV table ({exc})") from None
        if not rows:
            raise ParameterError("path", f"{path}: empty CSV")
        header = [h.strip() for h in rows[0][1]]
        allowed = [f"{channel}_{u}" for u in UNITS[channel]]
        if "time_s" not in header:
            raise ParameterError("path", f"{path}: no 'time_s' column (header {header})")
        value_cols = [h for h in header if h != "time_s"]
        if len(value_cols) != 1 or value_cols[0] not in allowed:
            raise ParameterError("path", f"{path}: needs columns 'time_s' and one of "
                                         f"{allowed}, got {header}")
        col = value_cols[0]
        factor = UNITS[channel][col[len(channel) + 1:]]
        it, iv = header.index("time_s"), header.index(col)
        if len(rows) == 1:
            raise ParameterError("path", f"{path}: a header and no data rows")
        t, v, lines = [], [], []
        for n, row in rows[1:]:
            lines.append(n)
            if len(row) != len(header):
                raise ParameterError("path", f"{path} line {n}: expected {len(header)} fields")
            try:
                t.append(_csv_number(row[it]))
                v.append(_csv_number(row[iv]) * factor)
            except ValueError as exc:
                raise ParameterError("path", f"{path} line {n}: not a number: {row}") from exc
        # what the series refuses, told by the file's own lines (its entries counted from 0,
        # not from the header, had been given as "rows")
        for n, x in zip(lines, v, strict=True):
            if not math.isfinite(x):
                raise ParameterError("path", f"{path} line {n}: the value {x} is not finite")
        for k in range(1, len(t)):
            if t[k] < t[k - 1]:
                raise ParameterError("path", f"{path} line {lines[k]}: time_s {t[k]:g} s is "
                                             f"before line {lines[k - 1]}'s {t[k - 1]:g} s: times "
                                             f"must be non-decreasing")
        try:
            return cls(tuple(t), tuple(v), source=str(path))
        except ParameterError as exc:
            raise ParameterError("path", f"{path}: {exc}") from exc

    def breakpoints(self, initial: float, t_final_s: float):
        return _clip(list(self.time_s), list(self.value), t_final_s)


@dataclass(frozen=True)
class Sum:
    """The trim value plus the sum of each term's deviation from the trim value."""

    terms: tuple

    def __post_init__(self):
        terms = tuple(self.terms)
        if not terms:
            raise ParameterError("terms", "a Sum needs at least one term")
        for i, term in enumerate(terms):
            if not isinstance(term, SIGNAL_TYPES):
                raise ParameterError(f"terms[{i}]", f"not a signal: {term!r}")
        object.__setattr__(self, "terms", terms)

    def breakpoints(self, initial: float, t_final_s: float):
        parts = [term.breakpoints(initial, t_final_s) for term in self.terms]
        times = np.unique(np.concatenate([p[0] for p in parts]))
        t_out, v_out = [], []
        for t in times:
            left = initial + sum(_eval_left(tb, vb, t) - initial for tb, vb in parts)
            right = initial + sum(_eval_right(tb, vb, t) - initial for tb, vb in parts)
            t_out.append(t)
            v_out.append(left)
            if right != left:
                t_out.append(t)
                v_out.append(right)
        return _collapse(t_out, v_out)


SIGNAL_TYPES = (Hold, Step, Ramp, Doublet, Series, Sum)

def _check_channel(channel, where: str) -> str:
    if channel not in CHANNELS:
        raise ParameterError(where, f"unknown channel {channel!r}; channels are {CHANNELS}")
    return channel

