"""Numba settings in one place.

Every compiled function of l1hsv is decorated with :func:`njit` from here, so that caching and
math flags are the same everywhere. Set ``NUMBA_DISABLE_JIT=1`` to run the pure-Python versions
(coverage, debugging).

Cache staleness. Numba's on-disk cache checks only the modification stamp of the file that holds
the cached function; a compiled entry point that inlines functions from other files (the
closed-loop simulator calls the vehicle kernel, the L1 kernels, the atmosphere) would be served
stale after an edit of one of those files. Here every l1hsv function is cached under a
directory named by :data:`SOURCE_KEY`, a hash of the numba version and of the text of every
source compiled code can depend on (the files that use this module and everything they import
from l1hsv, transitively), and that key is also the cache's freshness stamp: any change to such
a file gives a new key, so a stale binary can never be loaded; an edit of the CLI, the plots or
the docs does not force a recompile. Cache root: ``$L1HSV_CACHE_DIR``, else
``$NUMBA_CACHE_DIR/l1hsv``, else ``~/.cache/l1hsv/numba``. If numba's (private) cache locator
interface is not as expected, caching is switched off rather than risked.
"""

from __future__ import annotations

import hashlib
import os
import re
from pathlib import Path

import numba

_PACKAGE_DIR = Path(__file__).resolve().parent


_IMPORT = re.compile(r"^[ \t]*(?:from[ \t]+(l1hsv(?:\.\w+)*)[ \t]+import[ \t]+(\([^)]*\)|[^\n#]+)"
                     r"|import[ \t]+(l1hsv(?:\.\w+)*))", re.M)


def _module_file(name: str) -> Path | None:
    rel = Path(*name.split(".")[1:])
    if not rel.parts:                    # "import l1hsv", "from l1hsv import x": the package
        return _PACKAGE_DIR / "__init__.py"
    for cand in (_PACKAGE_DIR / rel.with_suffix(".py"), _PACKAGE_DIR / rel / "__init__.py"):
        if cand.is_file():
            return cand
    return None


def compiled_sources() -> list[Path]:
    """The source files compiled code can depend on: every l1hsv file that uses this module
    (``l1hsv._numba``), and, transitively, every l1hsv module those import (their functions
    and module constants are frozen into the compiled code)."""
    texts = {p: p.read_text() for p in _PACKAGE_DIR.rglob("*.py")}
    todo = [p for p, t in texts.items() if "l1hsv._numba" in t or p.name == "_numba.py"]
    seen: set[Path] = set()
    while todo:
        p = todo.pop()
        if p in seen:
            continue
        seen.add(p)
        for m in _IMPORT.finditer(texts[p]):
            base = m.group(1) or m.group(3)
            names = [base]
            if m.group(2):   # from l1hsv.x import y: y may be a submodule
                names += [f"{base}.{n.split()[0]}" for n in m.group(2).replace("(", " ")
                          .replace(")", " ").split(",") if n.strip()]
            for name in names:
                f = _module_file(name)
                if f is not None and f not in seen:
                    todo.append(f)
    return sorted(seen)


def _source_key() -> str:
    h = hashlib.sha256(numba.__version__.encode())
    for path in compiled_sources():
        h.update(str(path.relative_to(_PACKAGE_DIR)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


#: Hash of numba's version and of every source compiled code can depend on
#: (:func:`compiled_sources`): the cache key of all compiled code.
SOURCE_KEY = _source_key()


def cache_root() -> Path:
    if os.environ.get("L1HSV_CACHE_DIR"):
        return Path(os.environ["L1HSV_CACHE_DIR"])
    if os.environ.get("NUMBA_CACHE_DIR"):
        return Path(os.environ["NUMBA_CACHE_DIR"]) / "l1hsv"
    return Path.home() / ".cache" / "l1hsv" / "numba"


def _install_locator() -> bool:
    from numba.core import caching

    impl = getattr(caching, "CacheImpl", None) or getattr(caching, "_CacheImpl", None)
    base = getattr(caching, "_CacheLocator", None)
    if impl is None or base is None:  # pragma: no cover - numba internals moved
        return False

    class SourceKeyedLocator(base):
        """Caches l1hsv functions under ``cache_root()/SOURCE_KEY``, stamped with the key."""

        def __init__(self, py_func, py_file):
            self._lineno = py_func.__code__.co_firstlineno
            rel = Path(py_file).resolve().relative_to(_PACKAGE_DIR)
            self._path = cache_root() / SOURCE_KEY / rel.parent / rel.stem

        def get_cache_path(self):
            return str(self._path)

        def get_source_stamp(self):
            return SOURCE_KEY

        def get_disambiguator(self):
            return str(self._lineno)

        @classmethod
        def from_function(cls, py_func, py_file):
            try:
                Path(py_file).resolve().relative_to(_PACKAGE_DIR)
            except (ValueError, TypeError, OSError):
                return None  # not ours: numba's own locators decide
            self = cls(py_func, py_file)
            try:
                self.ensure_cache_path()
            except OSError:
                return None
            return self

    classes = getattr(impl, "_locator_classes", None)
    if not isinstance(classes, list):  # pragma: no cover
        return False
    if not any(c.__name__ == "SourceKeyedLocator" for c in classes):
        classes.insert(0, SourceKeyedLocator)
    _heal_on_load(caching)
    return True


#: Whether a cache entry that could not be read has been reported in this process (once).
_WARNED = []


def _heal_on_load(caching) -> None:
    """A cache entry of ours that cannot be read (garbage, an empty or truncated file: numba
    raises ``UnpicklingError``, ``EOFError``, ...) is a cache miss: it is reported once on
    stderr, its files removed, and the function compiled again (and saved anew). Numba writes
    each file to a unique temporary name and renames it, so processes compiling at once never
    leave a half-written one; this covers what was damaged by other means."""
    cache_cls = getattr(caching, "Cache", None)
    original = getattr(cache_cls, "load_overload", None)
    if original is None or getattr(original, "_l1hsv_heals", False):  # pragma: no cover
        return

    def load_overload(self, sig, target_context):
        try:
            return original(self, sig, target_context)
        except Exception as exc:
            locator = getattr(getattr(self, "_impl", None), "locator", None)
            if type(locator).__name__ != "SourceKeyedLocator":
                raise
            cache_file = getattr(self, "_cache_file", None)
            index = getattr(cache_file, "_index_path", None)
            removed = _remove_entry(index)
            if not _WARNED:
                _WARNED.append(True)
                import sys

                sys.stderr.write(f"l1hsv: warning: the compiled-code cache entry {index} could "
                                 f"not be read ({type(exc).__name__}); "
                                 f"{'removed, ' if removed else ''}compiling again\n")
            return None

    load_overload._l1hsv_heals = True
    cache_cls.load_overload = load_overload


def _remove_entry(index_path) -> bool:
    """Remove a function's cache index and its data files (``<stem>.*.nbi`` / ``.nbc``)."""
    if not index_path:
        return False
    index = Path(index_path)
    stem = index.name[: -len(".nbi")] if index.name.endswith(".nbi") else index.stem
    removed = False
    for f in index.parent.glob(f"{stem}*"):
        if f.suffix in (".nbi", ".nbc"):
            try:
                f.unlink()
                removed = True
            except OSError:
                pass
    return removed


#: How many source keys' caches to keep (older ones, from earlier versions, are removed).
KEEP_CACHES = 8


def prune_caches(keep: int = KEEP_CACHES) -> None:
    """Remove all but the ``keep`` most recently used key folders under :func:`cache_root`."""
    import shutil

    root = cache_root()
    try:
        dirs = [d for d in root.iterdir() if d.is_dir() and len(d.name) == 16]
    except OSError:
        return
    dirs.sort(key=lambda d: d.stat().st_mtime, reverse=True)
    for d in dirs[keep:]:
        if d.name != SOURCE_KEY:
            shutil.rmtree(d, ignore_errors=True)


#: Whether compiled functions are cached on disk (False if numba's internals changed).
CACHING = _install_locator()
if CACHING:
    try:
        (cache_root() / SOURCE_KEY).mkdir(parents=True, exist_ok=True)
        os.utime(cache_root() / SOURCE_KEY)   # mark this key as the most recently used
    except OSError:
        pass
    prune_caches()

#: Options shared by every compiled function. ``fastmath`` stays off: the energy-conservation
#: and linearisation tests compare results to 1e-8 and reassociation would blur them.
JIT_OPTIONS = {"cache": CACHING, "nogil": True, "fastmath": False, "error_model": "numpy"}


def njit(*args, **kwargs):
    """``numba.njit`` with the project's options (explicit keyword arguments win)."""
    options = {**JIT_OPTIONS, **kwargs}
    if args and callable(args[0]) and len(args) == 1:
        return numba.njit(**options)(args[0])
    return numba.njit(*args, **options)


def named_for(value):
    """Decorator (below :func:`njit`) for a closure compiled once per ``value`` of a constant
    it captures: puts the value in the function's name (``run`` -> ``run__v1234``).

    Why: numba names compiled code after the function's qualified name, a per-process counter
    and the argument types. Two processes that compile the closure for two values can draw the
    same counter value, and then both cache entries define the same symbols (the function and
    its environment) with different bodies; a process that loads both runs the second with the
    first one's environment. Measured: after a parallel test run had filled the cache, a 5-mode
    ``simulate`` after a 1-mode one in the same process failed with ``SystemError``
    ("'descr' is NULL"). With the value in the name the symbols differ whenever the bodies do
    (and each value gets its own cache index file)."""
    tag = f"__v{value}"

    def rename(func):
        func.__name__ += tag
        func.__qualname__ += tag
        return func

    return rename


#: Whether numba accepts the ``_nrt`` target option (its runtime switched off per function).
try:
    from numba.core.cpu import CPUTargetOptions as _CPUOptions

    NO_REFCOUNT = hasattr(_CPUOptions, "_nrt")
except ImportError:  # pragma: no cover - numba internals moved
    NO_REFCOUNT = False


def kernel(func=None, **kwargs):
    """:func:`njit` for hot functions that neither allocate nor return arrays: compiled without
    numba's reference-counting runtime (``_nrt=False``).

    Why: every array a compiled function receives, and every array argument of a function
    inlined into it, is incref'ed and decref'ed (atomic calls into the runtime); numba's
    refcount-pruning pass removes those pairs only when the control flow between them is
    simple, and an inlined function with a branch defeats it. Measured on the closed loop's
    derivative: one L1 loop cost 56 ns with the pairs left inside, 15 ns without; the whole
    derivative 510 ns against 284 ns. A kernel may take arrays, index and slice them; it may
    not create arrays (numba refuses to compile that without the runtime) and must not return
    one. Each function's flags must be fixed: the cache does not key on them. Falls back to a
    plain :func:`njit` if numba drops the option."""
    if NO_REFCOUNT:
        kwargs = {"_nrt": False, **kwargs}
    if func is None:
        return lambda f: njit(f, **kwargs)
    return njit(func, **kwargs)
