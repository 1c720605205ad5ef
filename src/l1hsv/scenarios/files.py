"""Scenario files: TOML with the units in the keys (``docs/scenarios.md``), and
:func:`load_scenario` for a built-in name or a file. Part of :mod:`l1hsv.scenarios`."""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

from l1hsv._io import read_toml_file
from l1hsv.errors import ParameterError
from l1hsv.scenarios.scenario import BUILTIN, Scenario, Start
from l1hsv.scenarios.signals import (
    UNITS,
    Doublet,
    Hold,
    Ramp,
    Series,
    Step,
    Sum,
    _check_channel,
    _finite,
)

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
    if "type" not in table:
        raise ParameterError(f"{where}.type", f"missing: one of {list(_SIGNAL_KEYS)}")
    kind = table["type"]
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
        from l1hsv.vehicle.trim import GAMMA_LIMIT_RAD

        gamma = _quantity(table, "gamma", "gamma", "start")
        if not abs(gamma) < GAMMA_LIMIT_RAD:              # the trim's range, named as given
            key = next(k for k in table if k.startswith("gamma_"))
            raise ParameterError(f"start.{key}", f"must be strictly between -30 and +30 deg, "
                                                 f"got {table[key]!r} ({math.degrees(gamma):g} "
                                                 f"deg)")
    speed = _quantity(table, "speed", "speed", "start")
    altitude = _quantity(table, "altitude", "altitude", "start")
    try:
        return Start(speed_m_s=speed, altitude_m=altitude, gamma_rad=gamma)
    except ParameterError as exc:       # named as given: speed_ft_s = -5 read "speed_m_s ..."
        raise _as_written(exc, table) from None


def _as_written(exc: ParameterError, table: dict) -> ParameterError:
    """``exc``, an error of a ``start.<quantity>_<SI unit>`` field, named by the key the file's
    [start] table wrote (``start.speed_ft_s``) with its value; ``exc`` itself if the key is the
    one written."""
    base = exc.field.removeprefix("start.").split("_")[0]
    key = next((k for k in table if k.startswith(f"{base}_")), None)
    if key is None or key == exc.field.removeprefix("start."):
        return exc
    return type(exc)(f"start.{key}", f"{exc.message} (from {key} = {table[key]!r})")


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
    start = _start(data.get("start"))
    try:
        return Scenario(
            name=data["name"], start=start, commands=commands,
            outer=data.get("outer", "gamma"),
            primary=data.get("primary"),
            t_final_s=_finite(data.get("t_final_s", 400.0), "t_final_s"),
            description=data.get("description", ""))
    except ParameterError as exc:       # a rule on [start] (outer = "altitude" starts level)
        if not exc.field.startswith("start."):
            raise
        raise _as_written(exc, data["start"]) from None


def load_scenario(path_or_name) -> Scenario:
    """A built-in scenario by name (:data:`BUILTIN`) or a scenario TOML file.

    Raises :class:`~l1hsv.errors.ParameterError` naming the offending key
    (e.g. ``commands.gamma.to_deg``) for a bad file.
    """
    if isinstance(path_or_name, Scenario):
        return path_or_name
    if isinstance(path_or_name, str) and path_or_name in BUILTIN:
        return BUILTIN[path_or_name]
    if not isinstance(path_or_name, str | Path) or not str(path_or_name).strip():
        raise ParameterError("scenario", f"must be a name {sorted(BUILTIN)}, a path or a "
                                         f"Scenario, got {path_or_name!r}")
    from l1hsv._io import usable_path

    path = usable_path(path_or_name, "scenario")
    if not path.exists():
        raise ParameterError("scenario", f"{str(path_or_name)!r} is neither a built-in scenario "
                                         f"{sorted(BUILTIN)} nor a file")
    data = read_toml_file(path, "scenario file", "scenario")
    if not data:
        raise ParameterError("scenario", f"{str(path)!r} is empty: a scenario file needs at least "
                                         f"a name and a [start] table (docs/scenarios.md)")
    try:
        return scenario_from_dict(data, base_dir=path.parent)
    except ParameterError as exc:       # the file named, as a CSV's and a TOML error's are
        if str(path) in exc.message:
            raise
        raise type(exc)(exc.field, f"{exc.message} (in {path})") from None
