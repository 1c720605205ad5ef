"""The cascaded autopilot's configuration: the four L1 designs plus every choice the paper leaves
open (nominal feedback, scaling of each loop's signal, servo, limits), from a TOML file."""

from __future__ import annotations

import math
import os
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from types import MappingProxyType

from l1hsv.autopilot.l1_designs import LOOPS, load_l1_designs
from l1hsv.autopilot.structural import StructuralFilter, filter_from_dict
from l1hsv.errors import DesignError, ParameterError
from l1hsv.l1.design import L1Design
from l1hsv.units import DEG, FT, KM

NOMINAL_MODES = ("linear-model", "none")
#: The control laws a configuration may run in every loop (``[controller] law``): the paper's
#: L1 laws, MRAC (the filter removed, C(s) = 1) or the non-adaptive baseline (adaptation off).
#: "l1-piecewise" runs the piecewise-constant (sampled-data) law of the L1 literature in every
#: loop, sampling every ``sample_time_s``.
CONTROLLER_LAWS = {"l1": "l1", "mrac": "mrac", "baseline": "fixed", "l1-piecewise": "piecewise"}
#: The piecewise-constant law's sampling period in the shipped "paper-l1-piecewise" [s]:
#: chosen: the default integration step (every step samples).
PIECEWISE_TS_S = 2e-3
#: The shipped autopilots by name: (file in the package, law). ``paper-printed`` is the paper's
#: designs as printed (``paper-l1`` is its older name); ``paper-corrected`` the smallest set of
#: changes that makes the three manoeuvres work (docs/autopilot.md).
SHIPPED = {"paper-l1": ("paper_autopilot.toml", "l1"),
           "paper-printed": ("paper_autopilot.toml", "l1"),
           "paper-corrected": ("paper_corrected.toml", "l1"),
           "mrac": ("paper_autopilot.toml", "mrac"),
           "baseline": ("paper_autopilot.toml", "baseline"),
           "paper-l1-piecewise": ("paper_autopilot.toml", "l1-piecewise")}
SCALING_MODES = ("match-b", "unit")
#: ``[designs] file = "package:<name>"`` in an autopilot file names one of the design files that
#: ship with l1hsv (a file of one's own is a path, relative to the autopilot file).
PACKAGE_PREFIX = "package:"
SHIPPED_DESIGNS = ("paper_l1.toml", "paper_corrected_l1.toml")
#: Sections a file may leave out: the law (default "l1") and the sensor path's structural
#: filters (default none; :mod:`l1hsv.autopilot.structural`).
_OPTIONAL = ("controller", "structural_filters")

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
UNIT_FACTORS = {"gamma": {"rad": 1.0, "deg": 1.0 / DEG},
                "velocity": {"m/s": 1.0, "km/s": 1e-3},
                "altitude": {"m": 1.0, "km": 1.0 / KM, "ft": 1.0 / FT, "kft": 1.0 / (1000.0 * FT)}}


@dataclass(frozen=True)
class AutopilotConfig:
    """Validated autopilot configuration (SI inside; the TOML file carries degrees)."""

    designs: MappingProxyType            # loop name -> L1Design
    controller: str = "l1"               # l1 | mrac | baseline | l1-piecewise (CONTROLLER_LAWS)
    sample_time_s: float | None = None   # the piecewise-constant law's T_s (l1-piecewise only)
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
    structural_filter: StructuralFilter = field(default_factory=StructuralFilter)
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
        if self.controller not in CONTROLLER_LAWS:
            raise ParameterError("controller.law", f"must be one of {sorted(CONTROLLER_LAWS)}, "
                                 f"got {self.controller!r}")
        if self.controller == "l1-piecewise":
            ts = self.sample_time_s
            if isinstance(ts, bool) or not (isinstance(ts, (int, float)) and math.isfinite(ts)
                                            and ts > 0):
                raise ParameterError("controller.sample_time_s", f"the piecewise law needs a "
                                     f"positive sampling period in s, got {ts!r}")
        elif self.sample_time_s is not None:
            raise ParameterError("controller.sample_time_s", "only the l1-piecewise law samples")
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
        for name in ("delta_e_max_rad", "theta_cmd_max_rad", "gamma_cmd_max_rad"):
            v = getattr(self, name)
            if v > math.pi / 2:     # 1000 deg had been taken: a limit of nothing
                raise ParameterError(name, f"must be at most 90 deg (pi/2 rad): a limit on an "
                                           f"angle beyond it limits nothing; got {v!r} rad "
                                           f"({math.degrees(v):g} deg)")
        if not (math.isfinite(self.thrust_min_N) and 0 <= self.thrust_min_N < self.thrust_max_N):
            raise ParameterError("thrust_min_N", f"must be in [0, thrust_max_N), "
                                 f"got {self.thrust_min_N!r}")
        su = dict(self.state_units)
        for loop in ("gamma", "velocity", "altitude"):
            v = su.get(loop)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ParameterError(f"state_units.{loop}", f"must be a positive factor, got {v!r}")
        object.__setattr__(self, "state_units", MappingProxyType(su))
        if not isinstance(self.structural_filter, StructuralFilter):
            raise ParameterError("structural_filters", f"must be a StructuralFilter, got "
                                 f"{self.structural_filter!r}")
        for sec in self.structural_filter.sections:
            # a frequency whose square is no double (1e-300 rad/s: w^2 = 0) had packed to nan
            # and raised numpy's LinAlgError from the start check and from analyze
            num, den = sec.coefficients()
            if not (all(math.isfinite(c) for c in (*num, *den)) and den[-1] > 0.0):
                raise ParameterError(f"structural_filters.{sec.channel}", f"a {sec.type} "
                                     f"section with {dict(sec.params)} has coefficients no "
                                     f"double holds (a frequency too small or too large)")
        if not isinstance(self.provenance, MappingProxyType):
            object.__setattr__(self, "provenance", MappingProxyType(dict(self.provenance)))
        if self.controller == "l1-piecewise":      # each loop's design takes the law, named
            from l1hsv.l1.piecewise import PiecewiseConstantLaw

            for loop, d in self.designs.items():
                try:
                    PiecewiseConstantLaw(d, self.sample_time_s)
                except DesignError as exc:
                    raise ParameterError(f"designs.{loop}.{exc.field}", f"{exc.message} (the "
                                         f"l1-piecewise law on the {loop} loop)") from None

    @property
    def law(self) -> str:
        """The library's law every loop runs (:data:`l1hsv.l1.layout.LAWS`)."""
        return CONTROLLER_LAWS[self.controller]

    def laws(self) -> dict:
        """Each loop's law object (``pack``, ``initial_state``, ``split_state``): its
        :class:`L1Design`, or a :class:`~l1hsv.l1.piecewise.PiecewiseConstantLaw` on it."""
        if self.law != "piecewise":
            return dict(self.designs)
        from l1hsv.l1.piecewise import PiecewiseConstantLaw

        return {k: PiecewiseConstantLaw(d, self.sample_time_s) for k, d in self.designs.items()}

    def replace(self, **changes) -> AutopilotConfig:
        """A copy with ``changes`` (field names of this class; each checked as at
        construction)."""
        import dataclasses

        names = [f.name for f in dataclasses.fields(self)]
        for key in changes:
            if key not in names:
                raise ParameterError(key, "is not a field of AutopilotConfig; fields: "
                                          + ", ".join(names))
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        """Every choice of the configuration, SI (JSON-ready; designs as their parameters)."""
        import dataclasses

        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name == "designs":
                v = {k: d.to_dict() for k, d in v.items()}
            elif f.name == "structural_filter":
                v = v.to_dict()
            elif isinstance(v, MappingProxyType):
                v = dict(v)
            out[f.name] = v
        return out


def load_autopilot(path: str | Path | None = None) -> AutopilotConfig:
    """Load a shipped autopilot by name (:data:`SHIPPED`: ``paper-l1`` (also
    ``paper-printed``), ``paper-corrected``, ``mrac``, ``baseline``, ``paper-l1-piecewise``) or
    an autopilot TOML file (``None``: ``paper-l1``)."""
    law = None
    if path is None or (isinstance(path, str) and path in SHIPPED):
        fname, law = SHIPPED["paper-l1" if path is None else path]
        res = resources.files("l1hsv.autopilot").joinpath(f"data/{fname}")
        data = tomllib.loads(res.read_text())
        base = None
        source = fname
    else:
        from l1hsv._io import read_toml_file

        path = os.fspath(path) if isinstance(path, os.PathLike) else path
        if not isinstance(path, str) or not path.strip():
            raise ParameterError("autopilot", f"must be a shipped name {sorted(SHIPPED)}, a "
                                              f"path or an AutopilotConfig, got {path!r}")
        from l1hsv._io import usable_path

        path = usable_path(path, "autopilot")
        if not path.exists() and "/" not in str(path) and not str(path).endswith(".toml"):
            raise ParameterError("autopilot", f"{str(path)!r} is neither a shipped autopilot "
                                              f"{sorted(SHIPPED)} nor a file")
        data = read_toml_file(path, "autopilot file", "autopilot")
        base = path.parent
        source = str(path)
    if base is None:                  # a shipped file
        return _from_data(data, base, source, law)
    try:
        return _from_data(data, base, source, law)
    except (ParameterError, DesignError) as exc:    # one's own file: named in every error
        if source in exc.message:
            raise
        raise type(exc)(exc.field, f"{exc.message} (in {source})") from None


#: What a section's missing provenance should be (the errors of every section say it).
_PROVENANCE_WANTED = ("every section says where its values come from (a string: 'paper ...' or "
                      "'chosen: why')")


def _provenance(table, where: str, source: str) -> str:
    """A section's ``provenance``: a string that says something ("" and "   " had been taken,
    and a number as the controller's)."""
    text = table.get("provenance") if isinstance(table, dict) else None
    if not isinstance(text, str) or not text.strip():
        raise ParameterError(where, f"missing in {source}: {_PROVENANCE_WANTED}")
    return text


def _from_data(data: dict, base: Path | None, source: str, law: str | None) -> AutopilotConfig:
    """The configuration of an autopilot file's ``data`` (``base``: its folder, None for a
    shipped one; ``source``: its name in errors; ``law``: a shipped name's law)."""
    for section in data:
        if section not in _SCHEMA and section not in _OPTIONAL:
            raise ParameterError(section, f"unknown section in {source}; known: "
                                 + ", ".join([*_OPTIONAL, *_SCHEMA]))
    sf = data.get("structural_filters")
    prov_filter = None
    if sf is not None:
        prov_filter = _provenance(sf, "structural_filters.provenance", source)
    controller, ts = _controller(data.get("controller", {}), source)
    ctrl_prov = None
    if isinstance(data.get("controller"), dict) and "provenance" in data["controller"]:
        # kept with the others (it had been taken as anything, 42 too, and dropped)
        ctrl_prov = _provenance(data["controller"], "controller.provenance", source)
    if law is not None:
        controller = law
        ts = PIECEWISE_TS_S if law == "l1-piecewise" else None
    values = {}
    prov = {}
    for section, keys in _SCHEMA.items():
        table = data.get(section)
        if not isinstance(table, dict):
            raise ParameterError(section, f"missing table in {source}")
        for key in table:
            if key not in keys and key != "provenance":
                raise ParameterError(f"{section}.{key}", f"unknown key in {source}")
        prov[section] = _provenance(table, f"{section}.provenance", source)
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
    shipped = design_file.removeprefix(PACKAGE_PREFIX) if (
        base is None or design_file.startswith(PACKAGE_PREFIX)) else None
    if shipped is not None and shipped not in SHIPPED_DESIGNS:
        raise ParameterError("designs.file", f"{design_file!r}: the package ships "
                             + ", ".join(PACKAGE_PREFIX + f for f in SHIPPED_DESIGNS))
    if shipped == "paper_l1.toml":
        designs = load_l1_designs(None)
    elif shipped is not None:   # a design file shipped with the package
        designs = load_l1_designs(Path(str(resources.files("l1hsv.autopilot").joinpath(
            f"data/{shipped}"))))
    else:
        dpath = Path(design_file)
        if not dpath.is_absolute() and base is not None:
            dpath = base / dpath
        try:
            designs = load_l1_designs(dpath)
        except ParameterError as exc:        # the design file named, and its key in it
            where = "" if exc.field == "path" else f"{exc.field}: "
            at = "" if str(dpath) == design_file else f" ({dpath})"
            # a copy of a shipped autopilot names its design file bare: say how to name it
            hint = (f" (the package's own: file = \"{PACKAGE_PREFIX}{dpath.name}\")"
                    if exc.field == "path" and dpath.name in SHIPPED_DESIGNS
                    and not dpath.exists() else "")
            raise type(exc)("designs.file", f"{design_file!r}{at}: {where}"
                                            f"{exc.message}{hint}") from None
    extra = [k for k in designs if k not in LOOPS]
    if extra:       # a [gamma2] table was loaded and then ignored, nothing said
        raise ParameterError("designs.file", f"{design_file!r} has loop table(s) "
                             f"{', '.join(extra)} that the cascade has no loop for; its loops: "
                             f"{', '.join(LOOPS)}")
    if ctrl_prov is not None:
        prov["controller"] = ctrl_prov
    try:
        return _config(values, designs, controller, ts, sf, prov, prov_filter)
    except ParameterError as exc:         # the file's own key and value, not the field's
        if exc.field not in _FILE_KEYS:
            raise
        sec, key = _FILE_KEYS[exc.field]
        why = exc.message
        if key.endswith("_deg"):
            why = (f"must be a positive finite angle in degrees, at most 90, got "
                   f"{values[(sec, key)]!r}")
        raise ParameterError(f"{sec}.{key}", f"{why} (in {source})") from None


#: The file's key of each :class:`AutopilotConfig` field a file sets by another name or unit.
_FILE_KEYS = {"servo_omega_rad_s": ("servo", "omega_rad_s"), "servo_zeta": ("servo", "zeta"),
              "delta_e_max_rad": ("limits", "delta_e_max_deg"),
              "thrust_min_N": ("limits", "thrust_min_N"),
              "thrust_max_N": ("limits", "thrust_max_N"),
              "theta_cmd_max_rad": ("limits", "theta_cmd_max_deg"),
              "gamma_cmd_max_rad": ("limits", "gamma_cmd_max_deg")}


def _config(values, designs, controller, ts, sf, prov, prov_filter) -> AutopilotConfig:
    return AutopilotConfig(
        designs=MappingProxyType(designs),
        controller=controller,
        sample_time_s=ts,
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
        structural_filter=filter_from_dict(sf),
        provenance=MappingProxyType(prov if sf is None
                                    else {**prov, "structural_filters": prov_filter}),
    )


def _controller(table, source) -> tuple[str, float | None]:
    """The optional ``[controller]`` table: ``law`` (default "l1") and, for "l1-piecewise",
    ``sample_time_s``."""
    if not isinstance(table, dict):
        raise ParameterError("controller", f"must be a table in {source}")
    for key in table:
        if key not in ("law", "sample_time_s", "provenance"):
            raise ParameterError(f"controller.{key}", f"unknown key in {source}; known: law, "
                                 "sample_time_s")
    law = table.get("law", "l1")
    if not isinstance(law, str) or law not in CONTROLLER_LAWS:     # a list: unhashable
        raise ParameterError("controller.law", f"must be one of {sorted(CONTROLLER_LAWS)}, "
                             f"got {law!r}")
    ts = table.get("sample_time_s")
    if ts is not None and (isinstance(ts, bool) or not isinstance(ts, (int, float))):
        raise ParameterError("controller.sample_time_s", f"must be a number, got {ts!r}")
    return law, None if ts is None else float(ts)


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
    """The paper's autopilot with the shipped choices (``paper-l1``)."""
    return load_autopilot(None)


def config_from_dict(data: dict) -> AutopilotConfig:
    """The configuration :meth:`AutopilotConfig.to_dict` wrote (validated again)."""
    data = dict(data)
    designs = {}
    for name, d in dict(data.pop("designs")).items():
        d = dict(d)
        D = d.pop("D")
        designs[name] = L1Design(D=(D["num"], D["den"]),
                                 omega_bounds=tuple(d.pop("omega_bounds")), **d)
    for key in ("state_units", "provenance"):
        if key in data:
            data[key] = MappingProxyType(dict(data[key]))
    if "structural_filter" in data:
        data["structural_filter"] = filter_from_dict(data["structural_filter"])
    return AutopilotConfig(designs=MappingProxyType(designs), **data)
