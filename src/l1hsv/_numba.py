"""Numba settings in one place.

Every compiled function of l1hsv is decorated with :func:`njit` from here, so that caching and
math flags are the same everywhere. Set ``NUMBA_DISABLE_JIT=1`` to run the pure-Python versions
(coverage, debugging).
"""

from __future__ import annotations

import numba

#: Options shared by every compiled function. ``fastmath`` stays off: the energy-conservation
#: and linearisation tests compare results to 1e-8 and reassociation would blur them.
JIT_OPTIONS = {"cache": True, "nogil": True, "fastmath": False, "error_model": "numpy"}


def njit(*args, **kwargs):
    """``numba.njit`` with the project's options (explicit keyword arguments win)."""
    options = {**JIT_OPTIONS, **kwargs}
    if args and callable(args[0]) and len(args) == 1:
        return numba.njit(**options)(args[0])
    return numba.njit(*args, **options)
