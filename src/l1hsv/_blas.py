"""BLAS one thread per call, where the process's linear algebra is small.

The package's dense linear algebra is small (the mode shapes' 256 Gauss-Legendre nodes, trim's
Jacobians, a 30 x 30 eigenproblem, 4 x 4 Lyapunov equations). There, OpenBLAS's pool of
threads costs more than it gives, and on a loaded machine far more: numpy's ``leggauss(256)``
took 0.5-1.0 s with the default threads on this 2-core machine while other work ran, 18-50 ms
with one (measured), and after each call the pool's threads spin on the cores the compiled loop
runs on. The results are the same bit for bit (checked for the nodes and weights).
"""

from __future__ import annotations

import contextlib
import functools
import os
import threading

#: the environment variables that set BLAS's threads when it loads (OpenBLAS, OpenMP, MKL);
#: the command line sets each to 1 before numpy is imported
THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")

_lock = threading.Lock()
_holders = 0
_limit = None


@functools.cache
def _controller():
    """threadpoolctl's view of the BLAS libraries loaded in this process (scipy's own loaded
    first, so that it is limited too): found once per process (finding them walks the loaded
    libraries, about 1.8 ms; a campaign's worker limits them once per task)."""
    import scipy.linalg  # noqa: F401
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()


def limit_blas():
    """BLAS one thread per call from now on; returns threadpoolctl's limiter, whose
    ``restore_original_limits`` undoes it."""
    return _controller().limit(limits=1, user_api="blas")


@contextlib.contextmanager
def one_blas_thread():
    """BLAS (numpy's and scipy's OpenBLAS, or whichever is loaded) one thread per call while
    any holder runs, in any thread: the first in sets it, the last out gives back the setting
    it found (so holders that overlap without nesting, or run in several threads, leave no
    limit behind and lift none early). Nothing to do (and threadpoolctl not loaded: finding
    the libraries took 10-45 ms of a command on a loaded machine) when the environment started
    BLAS with one thread, as the command line does."""
    if all(os.environ.get(v) == "1" for v in THREAD_VARIABLES):
        yield
        return
    global _holders, _limit
    with _lock:
        if _holders == 0:
            _limit = limit_blas()
        _holders += 1
    try:
        yield
    finally:
        with _lock:
            _holders -= 1
            if _holders == 0:
                _limit.restore_original_limits()
                _limit = None
