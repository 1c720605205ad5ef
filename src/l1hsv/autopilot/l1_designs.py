"""The paper's four L1 loop designs (Section IV B-E) from ``data/paper_l1.toml``.

Each loop table gives A_m, b, c, Q, the Gammas, D(s) as ``D_num``/``D_den``, k, the projection
bounds and initial estimates; its ``provenance`` table names, for every one of them, where the
value comes from ("paper Section IV-B" or "chosen: why"). Its ``check`` table holds the
assumptions of the design check's bounds (7).
"""

from __future__ import annotations

import tomllib
from importlib import resources

from l1hsv.errors import DesignError
from l1hsv.l1.design import L1Design

LOOPS = ("pitch", "gamma", "velocity", "altitude")
_REQUIRED = ("Am", "b", "c", "Q", "gamma_theta", "gamma_sigma", "gamma_omega", "D_num", "D_den",
             "k", "theta_bound", "sigma_bound", "omega_l", "omega_h", "theta0", "sigma0",
             "omega0")
_OPTIONAL = ("projection_eps", "regressor", "predictor_gain")
_CHECK = ("L2", "r_max", "x0", "gamma_margin")


def _read(path) -> dict:
    try:
        if path is None:
            text = resources.files("l1hsv.autopilot").joinpath("data/paper_l1.toml").read_bytes()
            return tomllib.loads(text.decode())
        from l1hsv._io import read_toml_file

        return read_toml_file(path, "L1 design file", "path", DesignError)
    except tomllib.TOMLDecodeError as exc:
        raise DesignError("path", f"{path}: not valid TOML ({exc})") from exc


#: The fields of :class:`~l1hsv.l1.design.L1Design` errors that are other keys in the file.
_FILE_KEYS = {"D": "D_num/D_den", "D.num": "D_num", "D.den": "D_den",
              "omega_bounds": "omega_l/omega_h"}


def _loop(name: str, table) -> L1Design:
    if not isinstance(table, dict):
        raise DesignError(name, "must be a table")
    known = set(_REQUIRED) | set(_OPTIONAL) | {"provenance", "check"}
    for key in table:
        if key not in known:
            raise DesignError(f"{name}.{key}", "unknown key")
    for key in _REQUIRED:
        if key not in table:
            raise DesignError(f"{name}.{key}", "missing")
    prov = table.get("provenance")
    if not isinstance(prov, dict):
        raise DesignError(f"{name}.provenance", "missing table of provenance strings")
    for key in prov:        # a misspelt one had been taken and ignored
        if key not in known - {"provenance", "check"}:
            raise DesignError(f"{name}.provenance.{key}", "names no key of the loop")
    for key in _REQUIRED + tuple(k for k in _OPTIONAL if k in table):
        text = prov.get(key)
        # a source, then what it says ("paperclip" and "chosen:" alone had been taken)
        if not isinstance(text, str) or not (
                (text.startswith("paper") and (len(text) == 5 or not text[5].isalpha()))
                or (text.startswith("chosen:") and text[7:].strip())):
            raise DesignError(f"{name}.provenance.{key}",
                              "needs a string starting with 'paper' (its section) or "
                              "'chosen: <why>'")
    kwargs = {}
    for key in _REQUIRED + _OPTIONAL:
        if key in table and key not in ("D_num", "D_den", "omega_l", "omega_h"):
            value = table[key]
            if key != "regressor" and isinstance(value, str):
                raise DesignError(f"{name}.{key}", f"must be numeric, got {value!r}")
            kwargs[key] = value
    try:
        return L1Design(
            D=(table["D_num"], table["D_den"]),
            omega_bounds=(table["omega_l"], table["omega_h"]),
            name=name,
            provenance=prov,
            **kwargs,
        )
    except DesignError as exc:      # the library's field, as the file's key
        field = _FILE_KEYS.get(exc.field, exc.field)
        raise DesignError(f"{name}.{field}", exc.message) from exc
    except (TypeError, ValueError) as exc:
        raise DesignError(name, f"bad value ({exc})") from exc


def load_l1_designs(path=None) -> dict[str, L1Design]:
    """Load every loop table of an L1 design file (``None``: the packaged paper file)."""
    data = _read(path)
    if not data:
        raise DesignError("path", f"{path}: no loop tables")
    return {name: _loop(name, table) for name, table in data.items()}


def load_check_assumptions(path=None) -> dict[str, dict]:
    """The ``check`` table of every loop (L2, r_max, x0, gamma_margin) with its provenance."""
    out = {}
    for name, table in _read(path).items():
        chk = table.get("check")
        if chk is None:
            continue
        for key in chk:         # design-check had ignored an unknown one (foo = 3)
            if key not in (*_CHECK, "provenance"):
                raise DesignError(f"{name}.check.{key}", f"unknown key; known: "
                                                         f"{', '.join(_CHECK)}, provenance")
        for key in _CHECK:
            if key not in chk:
                raise DesignError(f"{name}.check.{key}", "missing")
            if key not in chk.get("provenance", {}):
                raise DesignError(f"{name}.check.provenance.{key}", "missing")
        out[name] = dict(chk)
    return out


def paper_l1_designs() -> dict[str, L1Design]:
    """The paper's four loops: ``pitch``, ``gamma``, ``velocity``, ``altitude``."""
    designs = load_l1_designs(None)
    missing = [k for k in LOOPS if k not in designs]
    if missing:
        raise DesignError("paper_l1.toml", f"missing loops {missing}")
    return designs
