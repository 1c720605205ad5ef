"""Numba settings in one place.

Every compiled function of l1hsv is decorated with :func:`njit` from here, so that caching and
math flags are the same everywhere. Set ``NUMBA_DISABLE_JIT=1`` to run the pure-Python versions
(coverage, debugging).

Cache staleness. Numba's on-disk cache checks only the modification stamp of the file that holds
the cached function; a compiled entry point that inlines functions from other files (the
closed-loop simulator calls the vehicle kernel, the L1 kernels, the atmosphere) would be served
stale after an edit of one of those files. Here every l1hsv function is cached under a
directory named by :data:`SOURCE_KEY`, a hash of the numba version and of the text of *all*
l1hsv source files, and that key is also the cache's freshness stamp: any source change gives a
new key, so a stale binary can never be loaded. Cache root: ``$L1HSV_CACHE_DIR``, else
``$NUMBA_CACHE_DIR/l1hsv``, else ``~/.cache/l1hsv/numba``. If numba's (private) cache locator
interface is not as expected, caching is switched off rather than risked.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numba

_PACKAGE_DIR = Path(__file__).resolve().parent


def _source_key() -> str:
    h = hashlib.sha256(numba.__version__.encode())
    for path in sorted(_PACKAGE_DIR.rglob("*.py")):
        h.update(str(path.relative_to(_PACKAGE_DIR)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


#: Hash of numba's version and every l1hsv source file: the cache key of all compiled code.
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
    return True


#: Whether compiled functions are cached on disk (False if numba's internals changed).
CACHING = _install_locator()

#: Options shared by every compiled function. ``fastmath`` stays off: the energy-conservation
#: and linearisation tests compare results to 1e-8 and reassociation would blur them.
JIT_OPTIONS = {"cache": CACHING, "nogil": True, "fastmath": False, "error_model": "numpy"}


def njit(*args, **kwargs):
    """``numba.njit`` with the project's options (explicit keyword arguments win)."""
    options = {**JIT_OPTIONS, **kwargs}
    if args and callable(args[0]) and len(args) == 1:
        return numba.njit(**options)(args[0])
    return numba.njit(*args, **options)
