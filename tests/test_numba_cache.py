"""The on-disk Numba cache never serves a stale binary after a source change in another file."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import l1hsv

SRC = Path(l1hsv.__file__).resolve().parent

PROBE = """
import numpy as np
from l1hsv._numba import SOURCE_KEY
from l1hsv.vehicle import kernel
from l1hsv.vehicle.atmosphere import atmosphere_table
from l1hsv.vehicle.model import Vehicle
P, atm = Vehicle.paper().packed
L, D, M = kernel.aero_forces(25908.0, 2380.0, 0.03, 0.2, P, atm)
print(SOURCE_KEY, repr(L))
"""


def _probe(root: Path, cache: Path) -> tuple[str, float]:
    env = {**os.environ, "PYTHONPATH": str(root), "L1HSV_CACHE_DIR": str(cache)}
    env.pop("NUMBA_DISABLE_JIT", None)
    out = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True, text=True,
                         check=True, timeout=300).stdout.split()
    return out[0], float(out[1])


def test_edit_in_a_called_file_recompiles(tmp_path):
    root = tmp_path / "src"
    shutil.copytree(SRC, root / "l1hsv", ignore=shutil.ignore_patterns("__pycache__"))
    cache = tmp_path / "cache"
    key1, lift1 = _probe(root, cache)
    key1b, lift1b = _probe(root, cache)          # second run: served from the cache
    assert (key1b, lift1b) == (key1, lift1)
    assert any((cache / key1).rglob("*.nbi"))
    # aero_forces lives in kernel.py; change the density it calls, in atmosphere.py only
    atm = root / "l1hsv" / "vehicle" / "atmosphere.py"
    text = atm.read_text()
    assert "return rho, a" in text
    atm.write_text(text.replace("return rho, a", "return 2.0 * rho, a"))
    key2, lift2 = _probe(root, cache)
    assert key2 != key1
    assert lift2 == 2.0 * lift1                  # the edit is seen: no stale binary


def test_key_covers_what_compiled_code_depends_on():
    from l1hsv._numba import compiled_sources

    rel = {str(p.relative_to(SRC)) for p in compiled_sources()}
    # compiled kernels and the modules whose constants they freeze in
    for f in ("_numba.py", "vehicle/kernel.py", "vehicle/atmosphere.py", "l1/core.py",
              "l1/layout.py", "l1/projection.py", "sim/engine.py", "autopilot/cascade.py"):
        assert f in rel, f
    # front-end modules do not force a recompile when edited
    for f in ("cli/__init__.py", "plots.py", "report.py", "cli/simulate.py", "cli/vehicle.py",
              "sim/simulate.py", "sim/ensemble.py", "metrics.py", "studies/campaign.py"):
        assert f not in rel, f


def test_a_compiled_module_may_import_the_package_itself():
    """``import l1hsv`` or ``from l1hsv import x`` in a compiled module names the package's
    ``__init__.py`` (it used to raise inside the key's computation, breaking every import)."""
    from l1hsv._numba import _module_file

    assert _module_file("l1hsv") == SRC / "__init__.py"
    assert _module_file("l1hsv.sim.engine") == SRC / "sim" / "engine.py"
    assert _module_file("l1hsv.sim") == SRC / "sim" / "__init__.py"
    assert _module_file("l1hsv.nothing_here") is None


def test_old_caches_are_pruned(tmp_path):
    import time

    for i in range(12):
        d = tmp_path / f"{i:016x}"
        d.mkdir()
        t = time.time() - 1000 + i
        os.utime(d, (t, t))
    env = {**os.environ, "L1HSV_CACHE_DIR": str(tmp_path)}
    key = subprocess.run([sys.executable, "-c", "import l1hsv._numba as n; print(n.SOURCE_KEY)"],
                         env=env, capture_output=True, text=True, check=True).stdout.strip()
    left = sorted(d.name for d in tmp_path.iterdir())
    assert key in left and len(left) == 8
    assert f"{11:016x}" in left and f"{0:016x}" not in left   # the newest kept, the oldest gone


def test_hot_kernels_run_without_reference_counting():
    """The closed loop's derivative, its stepping loop and the vehicle's right-hand side are
    compiled without numba's runtime (see ``l1hsv._numba.kernel``)."""
    import numba
    import numpy as np
    import pytest

    from l1hsv import _numba
    from l1hsv.l1 import core
    from l1hsv.sim import engine
    from l1hsv.vehicle import kernel

    if not _numba.NO_REFCOUNT:
        pytest.skip("this numba has no _nrt option")
    for f in (engine.closed_loop_deriv, engine._integrate, kernel.vehicle_rhs_ws,
              core.l1_deriv_into, core.l1_control, core.l1_clip):
        assert f.targetoptions.get("_nrt") is False, f

    @_numba.kernel(cache=False)
    def allocates(n):
        a = np.ones(n)
        return a[0]

    @_numba.njit(cache=False)
    def allocates_with_runtime(n):
        a = np.ones(n)
        return a[0]

    assert allocates_with_runtime(3) == 1.0
    with pytest.raises(numba.core.errors.TypingError):   # no runtime: no array creation
        allocates(3)


def _trim_cli(cache: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "L1HSV_CACHE_DIR": str(cache)}
    env.pop("NUMBA_DISABLE_JIT", None)
    return subprocess.run([sys.executable, "-m", "l1hsv.cli", "trim", "--json"], env=env,
                          capture_output=True, text=True, timeout=600)


def test_a_corrupt_cache_heals_itself_with_one_warning(tmp_path):
    cache = tmp_path / "cache"
    first = _trim_cli(cache)
    assert first.returncode == 0, first.stderr
    entries = sorted(cache.rglob("*.nb[ic]"))
    assert entries
    for i, f in enumerate(entries):       # garbage, empty and truncated files
        f.write_bytes(b"" if i % 3 == 0 else b"\x00garbage\xff" * (i % 3))
    second = _trim_cli(cache)
    assert second.returncode == 0, second.stderr
    assert second.stdout == first.stdout                     # the same numbers
    warnings = [ln for ln in second.stderr.splitlines() if ln.strip()]
    assert len(warnings) == 1 and "could not be read" in warnings[0], second.stderr
    assert "Traceback" not in second.stderr
    third = _trim_cli(cache)                                 # healed: silent
    assert third.returncode == 0 and not third.stderr.strip(), third.stderr


def test_two_processes_compiling_into_one_empty_cache_do_not_corrupt_it(tmp_path):
    cache = tmp_path / "cache"
    env = {**os.environ, "L1HSV_CACHE_DIR": str(cache)}
    env.pop("NUMBA_DISABLE_JIT", None)
    procs = [subprocess.Popen([sys.executable, "-m", "l1hsv.cli", "trim", "--json"], env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(2)]
    outs = [p.communicate(timeout=600) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], [o[1] for o in outs]
    assert outs[0][0] == outs[1][0]
    after = _trim_cli(cache)                     # the cache both wrote reads back cleanly
    assert after.returncode == 0 and not after.stderr.strip(), after.stderr
    assert after.stdout == outs[0][0]
    assert not list(cache.rglob("*.tmp.*"))      # no temporary left behind


def test_each_closure_compiled_per_code_has_its_own_name():
    """Numba names compiled code after the qualified name, a per-process counter and the
    argument types: two processes compiling one closure for two codes can give both cache
    entries the same symbols with different bodies (one process loading both then fails, as
    a 1-mode and a 5-mode run did after a parallel test run). The code must be in the name."""
    from l1hsv.sim import engine as E
    from l1hsv.sim import lanes as VL

    for factory in (E.runner, E._bound_deriv, VL.runner):
        a, b = factory(0x101), factory(0x105)
        assert a.py_func.__qualname__ != b.py_func.__qualname__
        assert a.py_func.__qualname__.endswith("__v257")
        assert a.py_func.__name__.endswith("__v257")
