"""The cascaded autopilot's configuration: the four L1 designs plus every choice the paper leaves
open (nominal feedback, scaling of each loop's signal, servo, limits), from a TOML file."""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from types import MappingProxyType

from l1hsv.autopilot.l1_designs import LOOPS, load_l1_designs
from l1hsv.errors import DesignError, ParameterError
from l1hsv.l1.design import L1Design

NOMINAL_MODES = ("linear-model", "none")
SCALING_MODES = ("match-b", "unit")

_SCHEMA = {
    "designs": {"file": str},
    "nominal_feedback": {"mode": str},
    "scaling": {"mode": str},
    "servo": {"omega_rad_s": float, "zeta": float},
    "limits": {"delta_e_max_deg": float, "thrust_min_N": float, "thrust_max_N": float,
               "theta_cmd_max_deg": float, "gamma_cmd_max_deg": float},
    "state_units": {"gamma": str, "velocity": str, "altitude": str},
}

#: unit names an outer loop's state may be expressed in -> factor from SI
UNIT_FACTORS = {"gamma": {"rad": 1.0, "deg": 180.0 / math.pi},
                "velocity": {"m/s": 1.0, "km/s": 1e-3},
                "altitude": {"m": 1.0, "km": 1e-3, "ft": 1.0 / 0.3048, "kft": 1.0 / 304.8}}


@dataclass(frozen=True)
class AutopilotConfig:
    """Validated autopilot configuration (SI inside; the TOML file carries degrees)."""

    designs: MappingProxyType            # loop name -> L1Design
    nominal_feedback: str = "linear-model"
    scaling: str = "match-b"
    servo_omega_rad_s: float = 100.0
    servo_zeta: float = 0.7
    delta_e_max_rad: float = math.radians(30.0)
    thrust_min_N: float = 0.0
    thrust_max_N: float = 5e4
    theta_cmd_max_rad: float = math.radians(15.0)
    gamma_cmd_max_rad: float = math.radians(10.0)
    state_units: MappingProxyType = field(
        default_factory=lambda: MappingProxyType({"gamma": 1.0, "velocity": 1.0,
                                                  "altitude": 1e-3}))
    provenance: MappingProxyType = field(default_factory=lambda: MappingProxyType({}),
                                         compare=False, repr=False)

    def __post_init__(self):
        designs = dict(self.designs)
        for loop in LOOPS:
            if loop not in designs:
                raise DesignError(f"designs.{loop}", "missing loop design")
            if not isinstance(designs[loop], L1Design):
                raise DesignError(f"designs.{loop}", "must be an L1Design")
        if designs["pitch"].n != 2:
            raise DesignError("designs.pitch", "the pitch loop has the state [theta, q] (n = 2)")
        for loop in ("gamma", "velocity", "altitude"):
            if designs[loop].n != 1:
                raise DesignError(f"designs.{loop}", "outer loops are scalar (n = 1)")
        object.__setattr__(self, "designs", MappingProxyType(designs))
        if self.nominal_feedback not in NOMINAL_MODES:
            raise ParameterError("nominal_feedback.mode", f"must be one of {NOMINAL_MODES}, "
                                 f"got {self.nominal_feedback!r}")
        if self.scaling not in SCALING_MODES:
            raise ParameterError("scaling.mode", f"must be one of {SCALING_MODES}, "
                                 f"got {self.scaling!r}")
        for name in ("servo_omega_rad_s", "servo_zeta", "delta_e_max_rad", "thrust_max_N",
                     "theta_cmd_max_rad", "gamma_cmd_max_rad"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ParameterError(name, f"must be a positive finite number, got {v!r}")
        if not (math.isfinite(self.thrust_min_N) and 0 <= self.thrust_min_N < self.thrust_max_N):
            raise ParameterError("thrust_min_N", f"must be in [0, thrust_max_N), "
                                 f"got {self.thrust_min_N!r}")
        su = dict(self.state_units)
        for loop in ("gamma", "velocity", "altitude"):
            v = su.get(loop)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ParameterError(f"state_units.{loop}", f"must be a positive factor, got {v!r}")
        object.__setattr__(self, "state_units", MappingProxyType(su))
        if not isinstance(self.provenance, MappingProxyType):
            object.__setattr__(self, "provenance", MappingProxyType(dict(self.provenance)))

    def replace(self, **changes) -> AutopilotConfig:
        import dataclasses

        return dataclasses.replace(self, **changes)


def load_autopilot(path: str | Path | None = None) -> AutopilotConfig:
    """Load an autopilot TOML file (``None``: the paper's, shipped with the package)."""
    if path is None:
        res = resources.files("l1hsv.autopilot").joinpath("data/paper_autopilot.toml")
        data = tomllib.loads(res.read_text())
        base = None
        source = "paper_autopilot.toml"
    else:
        path = Path(path)
        try:
            data = tomllib.loads(path.read_text())
        except FileNotFoundError as exc:
            raise ParameterError("path", f"no autopilot file at {str(path)!r}") from exc
        except tomllib.TOMLDecodeError as exc:
            raise ParameterError("path", f"{str(path)!r} is not valid TOML: {exc}") from exc
        base = path.parent
        source = str(path)
    for section in data:
        if section not in _SCHEMA:
            raise ParameterError(section, f"unknown section in {source}; known: "
                                 + ", ".join(_SCHEMA))
    values = {}
    prov = {}
    for section, keys in _SCHEMA.items():
        table = data.get(section)
        if not isinstance(table, dict):
            raise ParameterError(section, f"missing table in {source}")
        for key in table:
            if key not in keys and key != "provenance":
                raise ParameterError(f"{section}.{key}", f"unknown key in {source}")
        if not isinstance(table.get("provenance"), str):
            raise ParameterError(f"{section}.provenance", f"missing in {source}")
        prov[section] = table["provenance"]
        for key, typ in keys.items():
            if key not in table:
                raise ParameterError(f"{section}.{key}", f"missing in {source}")
            v = table[key]
            if typ is float:
                if isinstance(v, bool) or not isinstance(v, (int, float)):
                    raise ParameterError(f"{section}.{key}", f"must be a number, got {v!r}")
                v = float(v)
            elif not isinstance(v, str):
                raise ParameterError(f"{section}.{key}", f"must be a string, got {v!r}")
            values[(section, key)] = v
    design_file = values[("designs", "file")]
    if base is None and design_file == "paper_l1.toml":
        designs = load_l1_designs(None)
    else:
        dpath = Path(design_file)
        if not dpath.is_absolute() and base is not None:
            dpath = base / dpath
        designs = load_l1_designs(dpath)
    return AutopilotConfig(
        designs=MappingProxyType(designs),
        nominal_feedback=values[("nominal_feedback", "mode")],
        scaling=values[("scaling", "mode")],
        servo_omega_rad_s=values[("servo", "omega_rad_s")],
        servo_zeta=values[("servo", "zeta")],
        delta_e_max_rad=math.radians(values[("limits", "delta_e_max_deg")]),
        thrust_min_N=values[("limits", "thrust_min_N")],
        thrust_max_N=values[("limits", "thrust_max_N")],
        theta_cmd_max_rad=math.radians(values[("limits", "theta_cmd_max_deg")]),
        gamma_cmd_max_rad=math.radians(values[("limits", "gamma_cmd_max_deg")]),
        state_units=MappingProxyType(_unit_factors(values)),
        provenance=MappingProxyType(prov),
    )


def _unit_factors(values) -> dict[str, float]:
    out = {}
    for loop, table in UNIT_FACTORS.items():
        name = values[("state_units", loop)]
        if name not in table:
            raise ParameterError(f"state_units.{loop}", f"must be one of {sorted(table)}, "
                                 f"got {name!r}")
        out[loop] = table[name]
    return out


def paper_autopilot() -> AutopilotConfig:
    """The paper's autopilot with the shipped choices."""
    return load_autopilot(None)
