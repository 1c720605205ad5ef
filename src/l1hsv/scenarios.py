"""Scenarios: the trim point a run starts from and the command signal on each channel.

A :class:`Scenario` names the start (a trim point), the run length, which outer loop closes the
flight path (``outer``: ``"gamma"`` tracks the gamma command; ``"altitude"`` lets the altitude
loop generate the gamma command; the speed loop holds speed in both), the channel the manoeuvre
moves (``primary``) and one command signal per channel (``"gamma"`` [rad], ``"speed"`` [m/s],
``"altitude"`` [m]). Channels left out hold their trim value.

Signals (SI values, absolute unless stated):

- :class:`Hold`: the trim value.
- :class:`Step` ``(t_s, to)``: the trim value, then ``to`` from ``t_s`` on.
- :class:`Ramp` ``(t_start_s, t_end_s, to)``: linear from the trim value to ``to``.
- :class:`Doublet` ``(t_s, amplitude, width_s)``: ``+amplitude`` for ``width_s``, then
  ``-amplitude`` for ``width_s``, then the trim value (amplitude relative to the trim value).
- :class:`Sum` ``(terms)``: the trim value plus the sum of each term's deviation from it.
- :class:`Series` ``(time_s, value)``: a tabulated time series (from CSV, :meth:`Series.from_csv`),
  held at its end values outside its time span.

Each channel compiles to piecewise-linear breakpoints (:meth:`Scenario.breakpoints`) covering
``[0, t_final_s]`` that the compiled loop interpolates. A jump is two breakpoints at the same time;
**the value at a duplicated time is the later one** (the value after the jump), as for
``numpy.searchsorted(..., side="right")``.

:func:`load_scenario` reads the built-in names (:data:`BUILTIN`, the paper's Section V manoeuvres)
or a TOML file with the units in the keys; ``docs/scenarios.md`` gives the format.
"""

from __future__ import annotations

import csv
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType

import numpy as np

from l1hsv.errors import ParameterError
from l1hsv.units import DEG, FT
from l1hsv.vehicle.atmosphere import check_altitude
from l1hsv.vehicle.reference import PAPER_ALTITUDE_FT, PAPER_SPEED_M_S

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


# --------------------------------------------------------------------------------------------
# signals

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


@dataclass(frozen=True)
class Series:
    """A tabulated signal (SI): ``time_s`` non-decreasing (a time may appear twice, a jump),
    ``value`` finite. Held at the end values outside its span. Build from CSV with
    :meth:`from_csv`."""

    time_s: tuple[float, ...]
    value: tuple[float, ...]
    source: str = field(default="", compare=False)

    def __post_init__(self):
        t = np.asarray(self.time_s, dtype=float)
        v = np.asarray(self.value, dtype=float)
        if t.ndim != 1 or v.shape != t.shape or t.size < 1:
            raise ParameterError("time_s", f"time_s and value must be 1-D of equal length >= 1, "
                                           f"got shapes {t.shape} and {v.shape}")
        if not np.all(np.isfinite(t)):
            raise ParameterError("time_s", "must be finite")
        if not np.all(np.isfinite(v)):
            bad = int(np.flatnonzero(~np.isfinite(v))[0])
            raise ParameterError("value", f"must be finite; row {bad} is {v[bad]!r}")
        if t[0] < 0.0:
            raise ParameterError("time_s", f"must start at >= 0 s, got {t[0]}")
        d = np.diff(t)
        if np.any(d < 0.0):
            bad = int(np.flatnonzero(d < 0.0)[0]) + 1
            raise ParameterError("time_s", f"must be non-decreasing; row {bad} ({t[bad]} s) is "
                                           f"before row {bad - 1} ({t[bad - 1]} s)")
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
        path = Path(path)
        try:
            with path.open(newline="") as fh:
                rows = [r for r in csv.reader(fh) if r and not r[0].lstrip().startswith("#")]
        except OSError as exc:
            raise ParameterError("path", f"cannot read CSV series {path}: {exc}") from exc
        if not rows:
            raise ParameterError("path", f"{path}: empty CSV")
        header = [h.strip() for h in rows[0]]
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
        t, v = [], []
        for n, row in enumerate(rows[1:], start=2):
            if len(row) != len(header):
                raise ParameterError("path", f"{path} line {n}: expected {len(header)} fields")
            try:
                t.append(float(row[it]))
                v.append(float(row[iv]) * factor)
            except ValueError as exc:
                raise ParameterError("path", f"{path} line {n}: not a number: {row}") from exc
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


# --------------------------------------------------------------------------------------------
# scenario

def _check_channel(channel, where: str) -> str:
    if channel not in CHANNELS:
        raise ParameterError(where, f"unknown channel {channel!r}; channels are {CHANNELS}")
    return channel


@dataclass(frozen=True)
class Start:
    """The trim point a run starts from (SI)."""

    speed_m_s: float
    altitude_m: float
    gamma_rad: float = 0.0

    def __post_init__(self):
        speed = _finite(self.speed_m_s, "start.speed_m_s")
        if speed <= 0.0:
            raise ParameterError("start.speed_m_s", f"must be > 0, got {speed}")
        object.__setattr__(self, "speed_m_s", speed)
        object.__setattr__(self, "altitude_m",
                           check_altitude(_finite(self.altitude_m, "start.altitude_m"),
                                          "start.altitude_m"))
        gamma = _finite(self.gamma_rad, "start.gamma_rad")
        if abs(gamma) >= math.pi / 2:
            raise ParameterError("start.gamma_rad", f"must be inside (-pi/2, pi/2), got {gamma}")
        object.__setattr__(self, "gamma_rad", gamma)

    def value(self, channel: str) -> float:
        """The trim value of ``channel`` (SI)."""
        return {"gamma": self.gamma_rad, "speed": self.speed_m_s,
                "altitude": self.altitude_m}[_check_channel(channel, "channel")]


@dataclass(frozen=True)
class Scenario:
    """A manoeuvre: start point, run length, outer-loop mode, primary channel, commands.

    ``commands`` maps channel -> signal; channels left out are filled with :class:`Hold`. A
    channel that ``outer`` does not track (altitude under ``outer="gamma"``, gamma under
    ``outer="altitude"``) must hold; ``primary`` must be a tracked channel.
    """

    name: str
    start: Start
    commands: Mapping = field(default_factory=dict)
    outer: str = "gamma"
    primary: str = "gamma"
    t_final_s: float = 400.0
    description: str = field(default="", compare=False)

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name.strip():
            raise ParameterError("name", f"must be a non-empty string, got {self.name!r}")
        if not isinstance(self.start, Start):
            raise ParameterError("start", f"must be a Start, got {self.start!r}")
        t_final = _finite(self.t_final_s, "t_final_s")
        if t_final <= 0.0:
            raise ParameterError("t_final_s", f"must be > 0 s, got {t_final}")
        object.__setattr__(self, "t_final_s", t_final)
        if self.outer not in OUTER_MODES:
            raise ParameterError("outer", f"must be one of {OUTER_MODES}, got {self.outer!r}")
        _check_channel(self.primary, "primary")
        if not isinstance(self.commands, Mapping):
            raise ParameterError("commands", "must be a mapping channel -> signal")
        commands = {}
        for channel, signal in self.commands.items():
            _check_channel(channel, f"commands.{channel}")
            if not isinstance(signal, SIGNAL_TYPES):
                raise ParameterError(f"commands.{channel}", f"not a signal: {signal!r}")
            commands[channel] = signal
        for channel in CHANNELS:
            commands.setdefault(channel, Hold())
        untracked = "altitude" if self.outer == "gamma" else "gamma"
        if not isinstance(commands[untracked], Hold):
            raise ParameterError(f"commands.{untracked}",
                                 f"outer = {self.outer!r} does not track {untracked}; it must "
                                 f"hold (use outer = {untracked!r} to command it)")
        if self.primary == untracked:
            raise ParameterError("primary", f"{self.primary!r} is not tracked with outer = "
                                            f"{self.outer!r}")
        object.__setattr__(self, "commands", MappingProxyType(commands))

    def initial_value(self, channel: str) -> float:
        """The trim value of ``channel`` (SI)."""
        return self.start.value(channel)

    def breakpoints(self, channel: str) -> tuple[np.ndarray, np.ndarray]:
        """``(t, v)``: 1-D float arrays (s, SI) covering ``[0, t_final_s]``, non-decreasing in
        ``t``; a jump is two points at one time and the value there is the later one."""
        _check_channel(channel, "channel")
        t, v = self.commands[channel].breakpoints(self.initial_value(channel), self.t_final_s)
        return np.ascontiguousarray(t, dtype=np.float64), np.ascontiguousarray(v, dtype=np.float64)

    def command(self, channel: str, t) -> np.ndarray:
        """The command on ``channel`` at times ``t`` (the later value at a jump)."""
        tb, vb = self.breakpoints(channel)
        return np.array([_eval_right(tb, vb, float(x)) for x in np.atleast_1d(t)])

    def event_time_s(self, channel: str | None = None) -> float:
        """First time the command on ``channel`` (default ``primary``) leaves its trim value,
        NaN if it never does."""
        channel = self.primary if channel is None else channel
        tb, vb = self.breakpoints(channel)
        v0 = self.initial_value(channel)
        moved = np.flatnonzero(vb != v0)
        if moved.size == 0:
            return math.nan
        i = int(moved[0])
        return float(tb[i]) if i == 0 or tb[i] == tb[i - 1] else float(tb[i - 1])


def _paper_start(speed_m_s: float) -> Start:
    return Start(speed_m_s=speed_m_s, altitude_m=PAPER_ALTITUDE_FT * FT, gamma_rad=0.0)


#: The paper's three manoeuvres (Section V), 400 s each.
BUILTIN: Mapping[str, Scenario] = MappingProxyType({
    "gamma-step": Scenario("gamma-step", _paper_start(PAPER_SPEED_M_S),
                           {"gamma": Step(50.0, math.radians(3.0))},
                           outer="gamma", primary="gamma",
                           description="Flight-path angle step 0 -> 3 deg at 50 s (Fig. 2)"),
    "speed-step": Scenario("speed-step", _paper_start(2400.0), {"speed": Step(50.0, 2500.0)},
                           outer="gamma", primary="speed",
                           description="Speed step 2400 -> 2500 m/s at 50 s (Fig. 3)"),
    "altitude-step": Scenario("altitude-step", _paper_start(PAPER_SPEED_M_S),
                              {"altitude": Step(50.0, 88000.0 * FT)},
                              outer="altitude", primary="altitude",
                              description="Altitude step 85,000 -> 88,000 ft at 50 s (Fig. 4)"),
})


# --------------------------------------------------------------------------------------------
# TOML

_SIGNAL_KEYS = {
    "hold": (),
    "step": ("t_s", "to"),
    "ramp": ("t_start_s", "t_end_s", "to"),
    "doublet": ("t_s", "amplitude", "width_s"),
    "csv": ("path",),
    "sum": ("terms",),
}


def _quantity(table: dict, base: str, channel: str, where: str) -> float:
    """The value of the one key ``<base>_<unit>`` in ``table``, converted to SI."""
    found = [(k, u) for u in UNITS[channel] if (k := f"{base}_{u}") in table]
    if not found:
        options = [f"{base}_{u}" for u in UNITS[channel]]
        raise ParameterError(f"{where}.{options[0]}", f"missing; give one of {options}")
    if len(found) > 1:
        raise ParameterError(f"{where}.{found[1][0]}",
                             f"give only one of {[k for k, _ in found]}")
    key, unit = found[0]
    return _finite(table[key], f"{where}.{key}") * UNITS[channel][unit]


def _signal(table, channel: str, where: str, base_dir: Path):
    if not isinstance(table, dict):
        raise ParameterError(where, "must be a table")
    kind = table.get("type")
    if kind not in _SIGNAL_KEYS:
        raise ParameterError(f"{where}.type", f"must be one of {list(_SIGNAL_KEYS)}, got {kind!r}")
    allowed = {"type"}
    for base in _SIGNAL_KEYS[kind]:
        if base in ("to", "amplitude"):
            allowed |= {f"{base}_{u}" for u in UNITS[channel]}
        else:
            allowed.add(base)
    for key in table:
        if key not in allowed:
            raise ParameterError(f"{where}.{key}",
                                 f"unknown key for type = {kind!r}; allowed {sorted(allowed)}")
    for key in allowed - {"type"}:
        if not key.startswith(("to_", "amplitude_")) and key not in table:
            raise ParameterError(f"{where}.{key}", "missing")

    def t(key):
        return _finite(table[key], f"{where}.{key}")

    try:
        if kind == "hold":
            return Hold()
        if kind == "step":
            return Step(t("t_s"), _quantity(table, "to", channel, where))
        if kind == "ramp":
            return Ramp(t("t_start_s"), t("t_end_s"), _quantity(table, "to", channel, where))
        if kind == "doublet":
            return Doublet(t("t_s"), _quantity(table, "amplitude", channel, where), t("width_s"))
        if kind == "csv":
            if not isinstance(table["path"], str):
                raise ParameterError(f"{where}.path", "must be a string")
            return Series.from_csv(base_dir / table["path"], channel)
        terms = table["terms"]
        if not isinstance(terms, list) or not terms:
            raise ParameterError(f"{where}.terms", "must be a non-empty array of tables")
        return Sum(tuple(_signal(term, channel, f"{where}.terms[{i}]", base_dir)
                         for i, term in enumerate(terms)))
    except ParameterError as exc:
        if exc.field.startswith(where):
            raise
        raise ParameterError(f"{where}.{exc.field}", str(exc).split(": ", 1)[1]) from exc


def _start(table) -> Start:
    if not isinstance(table, dict):
        raise ParameterError("start", "missing table [start]")
    known = {f"speed_{u}" for u in UNITS["speed"]} | {f"altitude_{u}" for u in UNITS["altitude"]}
    known |= {f"gamma_{u}" for u in UNITS["gamma"]}
    for key in table:
        if key not in known:
            raise ParameterError(f"start.{key}", f"unknown key; allowed {sorted(known)}")
    gamma = 0.0
    if any(k.startswith("gamma_") for k in table):
        gamma = _quantity(table, "gamma", "gamma", "start")
    return Start(speed_m_s=_quantity(table, "speed", "speed", "start"),
                 altitude_m=_quantity(table, "altitude", "altitude", "start"), gamma_rad=gamma)


def scenario_from_dict(data: Mapping, base_dir=".") -> Scenario:
    """Build a :class:`Scenario` from a parsed TOML document (see ``docs/scenarios.md``);
    CSV paths are relative to ``base_dir``."""
    base_dir = Path(base_dir)
    known = {"name", "t_final_s", "outer", "primary", "start", "commands", "description"}
    for key in data:
        if key not in known:
            raise ParameterError(key, f"unknown key; allowed {sorted(known)}")
    if "name" not in data:
        raise ParameterError("name", "missing")
    if "description" in data and not isinstance(data["description"], str):
        raise ParameterError("description", "must be a string")
    commands_table = data.get("commands", {})
    if not isinstance(commands_table, dict):
        raise ParameterError("commands", "must be a table of channel tables")
    commands = {}
    for channel, table in commands_table.items():
        _check_channel(channel, f"commands.{channel}")
        commands[channel] = _signal(table, channel, f"commands.{channel}", base_dir)
    for key in ("outer", "primary"):
        if key in data and not isinstance(data[key], str):
            raise ParameterError(key, f"must be a string, got {data[key]!r}")
    return Scenario(
        name=data["name"], start=_start(data.get("start")), commands=commands,
        outer=data.get("outer", "gamma"), primary=data.get("primary", "gamma"),
        t_final_s=_finite(data.get("t_final_s", 400.0), "t_final_s"),
        description=data.get("description", ""))


def load_scenario(path_or_name) -> Scenario:
    """A built-in scenario by name (:data:`BUILTIN`) or a scenario TOML file.

    Raises :class:`~l1hsv.errors.ParameterError` naming the offending key
    (e.g. ``commands.gamma.to_deg``) for a bad file.
    """
    if isinstance(path_or_name, Scenario):
        return path_or_name
    if isinstance(path_or_name, str) and path_or_name in BUILTIN:
        return BUILTIN[path_or_name]
    path = Path(path_or_name)
    if not path.is_file():
        raise ParameterError("scenario", f"{path_or_name!r} is neither a built-in scenario "
                                         f"{sorted(BUILTIN)} nor a file")
    try:
        with path.open("rb") as fh:
            data = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError("scenario", f"{path}: not valid TOML ({exc})") from exc
    return scenario_from_dict(data, base_dir=path.parent)
