"""Signal helpers shared by the metrics and the figures (numpy only)."""

from __future__ import annotations

import math

import numpy as np

#: Flexible-mode frequency used when the result does not carry one (paper text, 1.9 Hz).
DEFAULT_FLEX_FREQUENCY_HZ = 1.9


def moving_average_residual(t: np.ndarray, y: np.ndarray, period_s: float):
    """``(t_c, y(t_c) - mean of y over the n samples centred on t_c)`` where a full window fits.

    The samples must be (nearly) uniform with step ``dt``; ``n = round(period_s / dt)``, so the
    window spans ``n dt`` (exactly one period when ``period_s`` is a multiple of ``dt``). For an
    even ``n`` the centre falls between two samples and ``y(t_c)`` is their mean. Returns empty
    arrays if the window does not fit or has fewer than 3 samples.
    """
    if t.size < 3:
        return np.empty(0), np.empty(0)
    dt = float(np.median(np.diff(t)))
    if not (math.isfinite(dt) and dt > 0 and math.isfinite(period_s) and period_s > 0):
        return np.empty(0), np.empty(0)
    n = round(period_s / dt)
    if n < 3 or n > t.size:
        return np.empty(0), np.empty(0)
    avg = np.convolve(y, np.full(n, 1.0 / n), mode="valid")
    lo, hi = (n - 1) // 2, n // 2
    m = avg.size
    y_c = 0.5 * (y[lo:lo + m] + y[hi:hi + m])
    t_c = 0.5 * (t[lo:lo + m] + t[hi:hi + m])
    return t_c, y_c - avg


class _DatasetLog:
    """An ``xarray.Dataset`` read as a :class:`~l1hsv.sim.simulate.Log` is: ``time``,
    ``attrs``, ``name in it`` and ``it[name]`` (its Variable's samples, no DataArray built for
    each look-up: the metrics of a run read about a hundred)."""

    def __init__(self, ds):
        self._ds = ds
        self.attrs = ds.attrs

    @property
    def time(self):
        return self._ds.variables["time"].values if "time" in self._ds.coords else None

    def __contains__(self, name) -> bool:
        return name in self._ds

    def __getitem__(self, name: str) -> np.ndarray:
        return self._ds.variables[name].values


def as_log(data):
    """What the metrics read of a result, from any of its forms: a
    :class:`~l1hsv.sim.simulate.SimResult` (its ``log``: plain arrays, no dataset built), its
    :class:`~l1hsv.sim.simulate.Log`, or an ``xarray.Dataset`` (a result's ``dataset``, or
    one read back from its netCDF file). The answer has ``time`` (None if there is none),
    ``attrs``, ``name in it`` and ``it[name]`` (the samples)."""
    log = getattr(data, "log", None)
    if log is not None:
        return log
    if hasattr(data, "data_vars"):
        return _DatasetLog(data)
    if not all(hasattr(data, a) for a in ("time", "attrs", "__getitem__", "__contains__")):
        # None, a dict, a path: an AttributeError from deep inside the metrics before
        from l1hsv.errors import ParameterError

        raise ParameterError("ds", f"must be a simulation result (SimResult), its log or its "
                                   f"dataset, got {type(data).__name__}")
    return data
