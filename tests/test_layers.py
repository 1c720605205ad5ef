"""The layers' directions (DESIGN.md): checked on the source, as an import linter would."""

import re
from pathlib import Path

import l1hsv

SRC = Path(l1hsv.__file__).resolve().parent
IMPORT = re.compile(r"^\s*(?:from|import)\s+(l1hsv(?:\.\w+)*)", re.M)


def _imports(path: Path) -> set[str]:
    return set(IMPORT.findall(path.read_text()))


def _package_imports(pkg: str) -> dict[str, set[str]]:
    return {str(p.relative_to(SRC)): _imports(p) for p in (SRC / pkg).rglob("*.py")}


def test_l1_library_knows_nothing_of_the_vehicle():
    for f, mods in _package_imports("l1").items():
        bad = {m for m in mods if m.startswith(("l1hsv.vehicle", "l1hsv.autopilot",
                                                "l1hsv.sim", "l1hsv.scenarios"))}
        assert not bad, (f, bad)


def test_vehicle_knows_nothing_of_control():
    for f, mods in _package_imports("vehicle").items():
        bad = {m for m in mods if m.startswith(("l1hsv.l1", "l1hsv.autopilot", "l1hsv.sim",
                                                "l1hsv.scenarios", "l1hsv.plots"))}
        assert not bad, (f, bad)


def test_compiled_core_imports_no_front_end():
    core = ["vehicle/kernel.py", "vehicle/atmosphere.py", "l1/core.py", "l1/projection.py",
            "sim/engine.py"]
    front = ("l1hsv.cli", "l1hsv.plots", "l1hsv.report", "l1hsv.scenarios", "l1hsv.metrics",
             "l1hsv.sim.cli", "l1hsv.vehicle.cli", "l1hsv.autopilot.cli")
    for f in core:
        bad = {m for m in _imports(SRC / f) if m.startswith(front)}
        assert not bad, (f, bad)
