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
            "sim/engine.py", "autopilot/cascade.py"]
    front = ("l1hsv.cli", "l1hsv.plots", "l1hsv.report", "l1hsv.scenarios", "l1hsv.metrics")
    for f in core:
        bad = {m for m in _imports(SRC / f) if m.startswith(front)}
        assert not bad, (f, bad)


def test_only_the_cli_imports_argparse_and_only_plots_matplotlib():
    for p in SRC.rglob("*.py"):
        rel = str(p.relative_to(SRC))
        text = p.read_text()
        if not rel.startswith("cli/"):
            assert not re.search(r"^\s*(?:import|from)\s+argparse", text, re.M), rel
        if rel != "plots.py":
            assert not re.search(r"^\s*(?:import|from)\s+matplotlib", text, re.M), rel


def test_the_engine_composes_and_the_autopilot_owns_its_layout():
    """The autopilot vector's layout is written and read in autopilot/cascade.py only."""
    for p in SRC.rglob("*.py"):
        rel = str(p.relative_to(SRC))
        if rel != "autopilot/cascade.py":
            assert not re.search(r"\bA_(?:KP_TH|OUTER_ALT|SXH)\b", p.read_text()), rel


def test_the_flat_namespace_reaches_every_subpackage_lazily():
    """``l1hsv.studies`` and the like work after ``import l1hsv`` alone (they raised
    AttributeError), and ``import l1hsv`` itself still loads neither numba nor matplotlib."""
    import subprocess
    import sys

    code = ("import sys, l1hsv; heavy = [m for m in ('numba', 'matplotlib') if m in sys.modules]; "
            "names = [n for n in ('vehicle', 'l1', 'autopilot', 'sim', 'scenarios', 'metrics', "
            "'plots', 'report', 'studies', 'units') if n in dir(l1hsv) and "
            "getattr(l1hsv, n).__name__ == 'l1hsv.' + n]; print(heavy, len(names))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "[] 10", out
