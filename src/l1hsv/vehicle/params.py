"""Vehicle parameters: one frozen, validated dataclass; every number with its unit and provenance.

The numbers live in TOML files (``data/paper.toml`` ships with the package); each entry carries
``value``, ``unit`` and ``provenance``, and the loader checks the unit against the field's SI unit
so that a file cannot silently hold feet where metres are meant. Derived quantities (the beam's
linear density, the total mass, the mode integrals) are properties, never stored.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from types import MappingProxyType
from typing import Any

from l1hsv.errors import ParameterError
from l1hsv.vehicle.modes import MAX_MODES, ModeIntegrals, mode_integrals


def _p(unit: str, doc: str, sign: str = "positive"):
    """A parameter field: SI ``unit``, a one-line ``doc`` and the allowed ``sign``."""
    return field(metadata={"unit": unit, "doc": doc, "sign": sign})


#: The angle-valued bounds, each within +-pi/2 rad.
ANGLE_BOUNDS = ("alpha_min", "alpha_max", "delta_min", "delta_max")


@dataclass(frozen=True)
class VehicleParams:
    """Physical, aerodynamic and environmental parameters of the flexible vehicle (SI units).

    Use :func:`paper_params` for the shipped set, :meth:`replace` for variants (validated again).
    """

    # --- structure (paper Section II / V) ---
    m0: float = _p("kg", "mid-fuselage mass")
    I0: float = _p("kg m^2", "mid-fuselage pitch inertia about its centre of mass")
    beam_mass: float = _p("kg", "mass of the flexible aft-fuselage")
    length: float = _p("m", "relaxed length l of the aft-fuselage beam")
    a: float = _p("m", "distance from the mid-fuselage centre of mass to the beam root",
                  "nonnegative")
    EI: float = _p("N m^2", "bending stiffness of the beam")
    damping: float = _p("N s/m^2", "mass-proportional damping coefficient c (per unit length)",
                        "nonnegative")
    mt: float = _p("kg", "elevator mass")
    It: float = _p("kg m^2", "elevator inertia about its centre of mass")
    d: float = _p("m", "hinge-to-elevator-centre-of-mass offset (positive aft)", "any")
    # --- aerodynamics (coefficients per radian) ---
    S: float = _p("m^2", "aerodynamic reference area S_e")
    cbar: float = _p("m", "reference chord c-bar")
    CL0: float = _p("1", "lift coefficient at alpha = delta_e = 0", "any")
    CL_alpha: float = _p("1/rad", "lift slope", "any")
    CL_delta: float = _p("1/rad", "lift per elevator deflection", "any")
    CD0: float = _p("1", "drag coefficient at alpha = delta_e = 0", "nonnegative")
    CD_alpha: float = _p("1/rad", "drag per angle of attack", "any")
    CD_alpha2: float = _p("1/rad^2", "drag per angle of attack squared", "nonnegative")
    CD_delta: float = _p("1/rad", "drag per elevator deflection", "any")
    CD_delta2: float = _p("1/rad^2", "drag per elevator deflection squared", "nonnegative")
    CM0: float = _p("1", "pitching-moment coefficient at alpha = delta_e = 0", "any")
    CM_alpha: float = _p("1/rad", "pitching moment per angle of attack", "any")
    CM_delta: float = _p("1/rad", "pitching moment per elevator deflection", "any")
    alpha_min: float = _p("rad", "lower end of the aero model's validity range in alpha", "any")
    alpha_max: float = _p("rad", "upper end of the aero model's validity range in alpha", "any")
    delta_min: float = _p("rad", "lower end of the validity range in delta_e", "any")
    delta_max: float = _p("rad", "upper end of the validity range in delta_e", "any")
    mach_min: float = _p("1", "lower end of the aero model's validity range in Mach number")
    mach_max: float = _p("1", "upper end of the aero model's validity range in Mach number")
    # --- environment ---
    g0: float = _p("m/s^2", "standard gravity at sea level")
    earth_radius: float = _p("m", "Earth radius of the inverse-square gravity model")
    # --- model size ---
    n_modes: int = field(default=1, metadata={"unit": "1", "doc": "number of cantilever modes",
                                              "sign": "modes"})
    provenance: MappingProxyType = field(default_factory=lambda: MappingProxyType({}),
                                         compare=False, repr=False)

    def __post_init__(self):
        for f in dataclasses.fields(self):
            if f.name == "provenance":
                continue
            value = getattr(self, f.name)
            sign = f.metadata["sign"]
            # numpy's scalars are numbers too (np.int64(2) modes, an np.float32 EI): kept as
            # Python's own int and float
            if sign == "modes":
                if isinstance(value, bool) or not isinstance(value, numbers.Integral):
                    raise ParameterError(f.name,
                                         f"must be an integer 1..{MAX_MODES}, got {value!r}")
                if not 1 <= value <= MAX_MODES:
                    raise ParameterError(f.name, f"must be from 1 to {MAX_MODES}, got {value}")
                object.__setattr__(self, f.name, int(value))
                continue
            if isinstance(value, bool) or not isinstance(value, numbers.Real):
                raise ParameterError(f.name, f"must be a real number [{f.metadata['unit']}], "
                                             f"got {value!r}")
            if type(value) not in (int, float):
                value = float(value)
                object.__setattr__(self, f.name, value)
            if isinstance(value, int) and not -1e308 < value < 1e308:   # beyond any float
                raise ParameterError(f.name, f"must be finite, got an integer of "
                                             f"{len(str(abs(value)))} digits")
            if not math.isfinite(value):
                raise ParameterError(f.name, f"must be finite, got {value!r}")
            if sign == "positive" and not value > 0:
                raise ParameterError(f.name, f"must be > 0 [{f.metadata['unit']}], got {value!r}")
            if sign == "nonnegative" and value < 0:
                raise ParameterError(f.name, f"must be >= 0 [{f.metadata['unit']}], got {value!r}")
            object.__setattr__(self, f.name, float(value))
        for name in ANGLE_BOUNDS:
            # an angle of attack or elevator deflection beyond +-90 deg bounds no aerodynamic
            # fit: degrees written as rad (10 "rad", 573 deg, had turned the range checks off)
            if not abs(getattr(self, name)) <= math.pi / 2:
                raise ParameterError(name, f"must be within +-pi/2 rad (+-90 deg), got "
                                           f"{getattr(self, name)!r} rad "
                                           f"({math.degrees(getattr(self, name)):.4g} deg): the "
                                           f"value is in rad (degrees written as rad?)")
        for lo, hi in (("alpha_min", "alpha_max"), ("delta_min", "delta_max"),
                       ("mach_min", "mach_max")):
            if not getattr(self, lo) < getattr(self, hi):
                # the pair named: either may be the one changed (delta_max = -0.6 had been
                # reported as "delta_min: must be below delta_max")
                raise ParameterError(f"{lo}/{hi}", f"{lo} ({getattr(self, lo)!r}) must be below "
                                                   f"{hi} ({getattr(self, hi)!r})")
        if not isinstance(self.provenance, MappingProxyType):
            object.__setattr__(self, "provenance", MappingProxyType(dict(self.provenance)))

    # ----- derived quantities -----
    @property
    def sigma(self) -> float:
        """Linear density of the beam [kg/m]."""
        return self.beam_mass / self.length

    @property
    def mass(self) -> float:
        """Total mass m = m0 + sigma l + m_t [kg]."""
        return self.m0 + self.beam_mass + self.mt

    @property
    def gravity_mass(self) -> float:
        """Mass that gravity acts on, m0 + sigma l [kg] (the paper neglects the elevator weight)."""
        return self.m0 + self.beam_mass

    @property
    def modes(self) -> ModeIntegrals:
        """Integrals of the ``n_modes`` cantilever shape functions (cached)."""
        return mode_integrals(self.length, self.n_modes)

    # ----- variants and introspection -----
    def replace(self, **changes) -> VehicleParams:
        """A validated copy with ``changes``. Changed entries get the provenance
        ``"chosen: set by the caller"`` unless a ``provenance`` mapping names them; the mapping may
        also relabel entries that are not changed."""
        unknown = set(changes) - {f.name for f in dataclasses.fields(self)}
        if unknown:
            raise ParameterError(sorted(unknown)[0], "unknown vehicle parameter; known: "
                                 + ", ".join(parameter_names()))
        prov = dict(self.provenance)
        given = changes.pop("provenance", {})
        if not isinstance(given, Mapping):     # a string or None raised deep in dict()
            raise ParameterError("provenance", f"must be a mapping of parameter names to where "
                                               f"their values come from, got {given!r:.60}")
        given = dict(given)
        bad = set(given) - {f.name for f in dataclasses.fields(self)}
        if bad:
            raise ParameterError(sorted(bad)[0], "provenance given for an unknown parameter")
        for name, why in given.items():      # as a file's: a non-empty string
            if not isinstance(why, str) or not why.strip():
                raise ParameterError(f"provenance.{name}", f"must be a non-empty string "
                                                           f"(paper ..., fitted ..., chosen: "
                                                           f"why), got {why!r}")
        for name in changes:
            prov[name] = "chosen: set by the caller (VehicleParams.replace)"
        prov.update(given)
        return dataclasses.replace(self, **changes, provenance=MappingProxyType(prov))

    def with_modes(self, n_modes: int) -> VehicleParams:
        """The same vehicle with ``n_modes`` cantilever modes."""
        return self.replace(n_modes=n_modes,
                            provenance={"n_modes": f"chosen: {n_modes} mode(s) requested"})

    def table(self) -> list[dict[str, Any]]:
        """One row per parameter: name, value, unit, description, provenance."""
        rows = []
        for f in dataclasses.fields(self):
            if f.name == "provenance":
                continue
            rows.append({"name": f.name, "value": getattr(self, f.name),
                         "unit": f.metadata["unit"], "description": f.metadata["doc"],
                         "provenance": self.provenance.get(f.name, "")})
        return rows


def parameter_names() -> list[str]:
    return [f.name for f in dataclasses.fields(VehicleParams) if f.name != "provenance"]


def parameter_units() -> dict[str, str]:
    return {f.name: f.metadata["unit"] for f in dataclasses.fields(VehicleParams)
            if f.name != "provenance"}


def load_params(path: str | Path) -> VehicleParams:
    """Load a parameter set from a TOML file of ``[name] value=, unit=, provenance=`` tables."""
    from l1hsv._io import read_toml_file

    return params_from_mapping(read_toml_file(path, "parameter file"), source=str(path))


def params_from_mapping(data: dict, source: str = "<mapping>") -> VehicleParams:
    units = parameter_units()
    values, prov = {}, {}
    for name, entry in data.items():
        if name == "meta":
            continue
        if name not in units:
            raise ParameterError(name, f"unknown vehicle parameter in {source}; known: "
                                 + ", ".join(units))
        if not isinstance(entry, dict) or "value" not in entry:
            raise ParameterError(name, f"in {source} must be a table with value, unit, provenance")
        extra = [k for k in entry if k not in ("value", "unit", "provenance")]
        if extra:       # a misspelt "vlaue" beside the value was ignored
            raise ParameterError(f"{name}.{extra[0]}", f"unknown key in {source}; a parameter's "
                                                        f"table holds value, unit, provenance")
        unit = entry.get("unit")
        if unit != units[name]:
            raise ParameterError(name, f"in {source} has unit {unit!r}; expected {units[name]!r}")
        if not entry.get("provenance"):
            raise ParameterError(name, f"in {source} has no provenance")
        values[name] = entry["value"]
        prov[name] = str(entry["provenance"])
    missing = [n for n in units if n not in values]
    if missing:
        raise ParameterError(missing[0], f"missing from {source}")
    try:
        return VehicleParams(**values, provenance=MappingProxyType(prov))
    except ParameterError as exc:      # a value's error names the file too
        raise ParameterError(exc.field, f"{exc.message} (in {source})") from None


def paper_params(n_modes: int = 1) -> VehicleParams:
    """The shipped parameter set: the paper's data plus the fitted and chosen values."""
    with resources.files("l1hsv.vehicle").joinpath("data/paper.toml").open("rb") as fh:
        params = params_from_mapping(tomllib.load(fh), source="l1hsv/vehicle/data/paper.toml")
    whole = isinstance(n_modes, numbers.Integral) and not isinstance(n_modes, bool)
    # True or 1.0 equal 1 but are not a number of modes: with_modes checks and refuses them
    return params if whole and n_modes == params.n_modes else params.with_modes(n_modes)
