"""Argument checks shared by the L1 library's entry points (numpy only): each raises
:class:`~l1hsv.errors.DesignError` naming the argument and what it may be."""

from __future__ import annotations

import math
import numbers

import numpy as np

from l1hsv.errors import DesignError


def real_array(value, name: str, what: str) -> np.ndarray:
    """``value`` as a float array, or :class:`DesignError` naming ``name``: None, strings
    (numeric ones too: ``"1.0"`` inside a matrix had been read as 1.0), booleans, complex numbers
    (float() would drop an imaginary part with a mere warning) and ragged rows are refused."""
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError):              # ragged rows (numpy >= 1.24)
        raw = None
    kind = None if raw is None else raw.dtype.kind
    ok = kind in ("i", "u", "f") or (kind == "O" and raw.size > 0 and all(
        isinstance(v, numbers.Real) and not isinstance(v, bool) for v in raw.flat))
    if ok:
        try:
            return raw.astype(float)
        except (TypeError, ValueError, OverflowError):
            pass
    raise DesignError(name, f"must be {what}, got {value!r:.80}")


def finite_vector(value, name: str, n: int | None = None, what: str = "") -> np.ndarray:
    """``value`` as a 1-D array of finite floats (of ``n`` entries when given), or
    :class:`DesignError` naming ``name`` (``what`` says what the size is)."""
    size = "" if n is None else f"{n} "
    need = f"{size}finite real number(s){what}"
    arr = np.atleast_1d(real_array(value, name, need)).ravel()
    if (n is not None and arr.size != n) or arr.size == 0 or not np.all(np.isfinite(arr)):
        raise DesignError(name, f"must be {need}, got {value!r:.60}")
    return arr


def number(value, name: str, lowest: float = -math.inf, strict: bool = False) -> float:
    """A finite real number (not a bool, not a string of digits) above ``lowest`` (or at it,
    unless ``strict``), or :class:`DesignError` naming ``name``."""
    ok = (isinstance(value, numbers.Real) and not isinstance(value, bool)) or (
        isinstance(value, np.ndarray) and value.ndim == 0 and value.dtype.kind in "iuf")
    try:
        v = float(value) if ok else math.nan
    except (TypeError, ValueError, OverflowError):
        v, ok = math.nan, False
    if not (ok and math.isfinite(v) and (v > lowest if strict else v >= lowest)):
        need = "finite" if lowest == -math.inf else f"finite and {'>' if strict else '>='} " \
                                                   f"{lowest:g}"
        raise DesignError(name, f"must be a number, {need}, got {value!r:.60}")
    return v


def input_gain(value, name: str = "omega") -> float:
    """An input gain ``omega`` (F(s) = omega): a finite, nonzero real number (at omega = 0 the
    control has no effect: there is no loop)."""
    w = number(value, name)
    if w == 0.0:
        raise DesignError(name, "must be a nonzero input gain (at 0 the control has no effect "
                                "on the plant: there is no loop)")
    return w


def continuous(system, name: str):
    """``system`` unchanged if it is a continuous-time ``control`` system (or has no time base),
    else :class:`DesignError`: the library's systems are continuous (a discrete-time one had been
    read as continuous: the L1 norm of 1/(z + 0.9) came out 1.11 for 10)."""
    dt = getattr(system, "dt", 0)
    if dt is not None and dt is not False and dt != 0:
        raise DesignError(name, f"is a discrete-time system (dt = {dt!r}); the L1 library works "
                                f"in continuous time (dt = 0)")
    return system
