"""The inputs a study's runs share (autopilots, scenarios, the nominal vehicle's parameters),
loaded once per process: a campaign's worker flies thousands of runs with the same few files,
and parsing them again for every run was most of a run's cost beyond the compiled loop. A file
is read again when it changes (the key holds its modification time and size)."""

from __future__ import annotations

import functools
from pathlib import Path


def resolve(name: str, base_dir: str) -> str | Path:
    """A name as given (a shipped autopilot or built-in scenario), or a file relative to the
    study's file: a name that names a file (ending in ``.toml``, or with a folder in it) is
    always taken there, found or not (one missing beside the study's file had been looked up
    in the current directory, so the study depended on where it was started)."""
    p = Path(name)
    if p.is_absolute():
        return p
    if (Path(base_dir) / p).exists() or p.suffix == ".toml" or len(p.parts) > 1:
        return Path(base_dir) / p
    return name


def _key(name: str, base_dir: str) -> tuple:
    where = resolve(name, base_dir)
    p = Path(where)
    if p.is_file():
        st = p.stat()
        return str(p.resolve()), st.st_mtime_ns, st.st_size
    return str(where), None, None


@functools.lru_cache(maxsize=64)
def _autopilot(path: str, mtime, size):
    from l1hsv.autopilot.config import load_autopilot

    return load_autopilot(Path(path) if mtime is not None else path)


@functools.lru_cache(maxsize=64)
def _scenario(path: str, mtime, size):
    from l1hsv.scenarios import load_scenario

    return load_scenario(Path(path) if mtime is not None else path)


def autopilot(name: str, base_dir: str = "."):
    """:func:`l1hsv.autopilot.config.load_autopilot` of ``name``, once per process and file
    version (an immutable configuration)."""
    return _autopilot(*_key(name, base_dir))


def scenario(name: str, base_dir: str = "."):
    """:func:`l1hsv.scenarios.load_scenario` of ``name``, once per process and file version."""
    return _scenario(*_key(name, base_dir))


def autopilot_content(name: str, base_dir: str = ".") -> dict:
    """What the autopilot ``name`` is, JSON-ready (its configuration, not its name): two names
    of one autopilot, or a file edited since, compare by it."""
    return autopilot(name, base_dir).to_dict()


def scenario_content(name: str, base_dir: str = ".") -> dict:
    """What the scenario ``name`` flies, JSON-ready (:func:`l1hsv.sim.simulate.scenario_spec`)."""
    from l1hsv.sim.simulate import scenario_spec

    return scenario_spec(scenario(name, base_dir))


def check_loads(key: str, names, load, base_dir: str) -> None:
    """Load each of ``names`` with ``load`` (:func:`autopilot` or :func:`scenario`): a study
    whose every run would fail on one is refused when its file is read, by ``key``."""
    from l1hsv.errors import L1HSVError, ParameterError

    for name in names:
        try:
            load(name, str(base_dir))
        except L1HSVError as exc:
            raise ParameterError(key, f"{name!r} does not load: {exc}") from None


@functools.lru_cache(maxsize=16)
def nominal_params(n_modes: int):
    """:func:`l1hsv.vehicle.params.paper_params` (immutable), once per process."""
    from l1hsv.vehicle.params import paper_params

    return paper_params(n_modes)


@functools.lru_cache(maxsize=16)
def nominal_vehicle(n_modes: int):
    """The paper's vehicle with ``n_modes`` modes in the standard atmosphere (immutable), one
    object per process: the runs that design on it, or fly it undispersed, share their design
    (the ``designs`` memo of :func:`l1hsv.sim.simulate.prepare` knows it by the object)."""
    from l1hsv.vehicle.atmosphere import US76
    from l1hsv.vehicle.model import Vehicle

    return Vehicle(nominal_params(n_modes), US76())
