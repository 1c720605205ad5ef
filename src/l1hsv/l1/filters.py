"""The low-pass design filter D(s) and the derived C(s) = k w D(s) / (1 + k w D(s)).

D(s) is any strictly proper transfer function whose poles lie in the open left half-plane or at
the origin (integrators, as in D(s) = 1/s), such that the closed filter C(s) is stable. It is
realised in controllable canonical form ``(A_D, B_D, C_D)`` (no feedthrough, because D(s) is
strictly proper); the compiled controller integrates that realisation (see :mod:`l1hsv.l1.core`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from l1hsv.errors import DesignError
from l1hsv.l1._checks import continuous, real_array

#: A pole with |p| below this is an integrator; other poles must have Re(p) < -this.
POLE_TOL = 1e-12


def _trim(coeffs, field: str) -> np.ndarray:
    # real numbers: not complex (float() would drop the imaginary parts with a mere warning),
    # not strings, even of digits
    arr = np.atleast_1d(real_array(coeffs, field, "coefficients: real numbers"))
    if arr.ndim != 1 or arr.size == 0:
        raise DesignError(field, "coefficients must be a non-empty 1-D sequence")
    if not np.all(np.isfinite(arr)):
        raise DesignError(field, "coefficients must be finite")
    nz = np.flatnonzero(arr)
    if nz.size == 0:
        raise DesignError(field, "polynomial is identically zero")
    return arr[nz[0]:]


@dataclass(frozen=True)
class TransferFilter:
    """A strictly proper SISO filter ``num(s)/den(s)``; coefficients highest power first.

    Raises :class:`~l1hsv.errors.DesignError` (field ``D``) if the filter is not strictly proper
    or has a pole in the closed right half-plane other than integrators at s = 0.
    """

    num: tuple[float, ...]
    den: tuple[float, ...]

    def __post_init__(self):
        num = _trim(self.num, "D.num")
        den = _trim(self.den, "D.den")
        if num.size >= den.size:
            raise DesignError(
                "D",
                f"D(s) must be strictly proper: its numerator's degree ({num.size - 1}) must be "
                f"below its denominator's ({den.size - 1})",
            )
        poles = np.roots(den)
        for p in poles:
            if abs(p) <= POLE_TOL:
                continue
            if p.real >= -POLE_TOL:
                raise DesignError(
                    "D", f"D(s) has an unstable or imaginary-axis pole {p:.6g}; only s=0 allowed"
                )
        object.__setattr__(self, "num", tuple(float(v) for v in num))
        object.__setattr__(self, "den", tuple(float(v) for v in den))

    @classmethod
    def from_any(cls, value) -> TransferFilter:
        """Accept a TransferFilter, a ``(num, den)`` pair, a ``{"num": ..., "den": ...}``
        mapping (as :meth:`L1Design.to_dict` writes it), or a SISO ``control`` LTI system."""
        if isinstance(value, TransferFilter):
            return value
        if isinstance(value, dict):
            if set(value) != {"num", "den"}:
                raise DesignError("D", f"a mapping needs exactly 'num' and 'den', got "
                                       f"{sorted(value)}")
            value = (value["num"], value["den"])
        if hasattr(value, "ninputs"):
            continuous(value, "D")
        if hasattr(value, "ninputs") and hasattr(value, "noutputs") and \
                (value.ninputs, value.noutputs) != (1, 1):
            raise DesignError("D", f"D(s) is one filter (1 input, 1 output), got a system of "
                                   f"{value.ninputs} input(s) and {value.noutputs} output(s)")
        if hasattr(value, "num") and hasattr(value, "den") and not isinstance(value, tuple):
            # control.TransferFunction (SISO)
            return cls(tuple(np.ravel(value.num[0][0])), tuple(np.ravel(value.den[0][0])))
        if hasattr(value, "A") and hasattr(value, "B"):
            import control

            tf = control.tf(value)
            return cls(tuple(np.ravel(tf.num[0][0])), tuple(np.ravel(tf.den[0][0])))
        try:
            num, den = value
        except (TypeError, ValueError) as exc:
            raise DesignError("D", "expected (num, den), TransferFilter or control LTI") from exc
        return cls(tuple(np.atleast_1d(num)), tuple(np.atleast_1d(den)))

    @property
    def order(self) -> int:
        return len(self.den) - 1

    @property
    def n_integrators(self) -> int:
        return int(sum(1 for p in np.roots(self.den) if abs(p) <= POLE_TOL))

    def state_space(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Controllable canonical realisation (A_D, B_D, C_D): D(s) = C_D (sI - A_D)^-1 B_D."""
        den = np.asarray(self.den) / self.den[0]
        num = np.asarray(self.num) / self.den[0]
        m = den.size - 1
        a = np.zeros((m, m))
        if m > 1:
            a[:-1, 1:] = np.eye(m - 1)
        a[-1, :] = -den[1:][::-1]
        bvec = np.zeros(m)
        bvec[-1] = 1.0
        numpad = np.zeros(m)
        numpad[m - num.size:] = num
        cvec = numpad[::-1].copy()
        return a, bvec, cvec

    def dc_gain(self) -> float:
        """D(0); ``inf`` when D(s) has an integrator."""
        if self.n_integrators:
            return float("inf")
        return self.num[-1] / self.den[-1]

    def __call__(self, s):
        return np.polyval(self.num, s) / np.polyval(self.den, s)

    def closed_crossings(self, k: float) -> list[tuple[float, float]]:
        """Every ``(w, y)`` with y >= 0 at which C(s) = k w D(s)/(1 + k w D(s)) has a pole on
        the imaginary axis, s = jy, for a real input gain w: den(jy) + w k num(jy) = 0. The
        poles move continuously with w, so C(s) is stable over an interval of w when it is
        stable at one end and no crossing lies inside (exact polynomial roots: Im(den(jy)
        conj(num(jy))) = 0, and w = -Re(den conj(num)) / (k |num|^2) there)."""
        def on_axis(c):       # p(jy) as a polynomial in y: its real and imaginary parts
            powers = np.array([1, 1j, -1, -1j])[np.arange(len(c) - 1, -1, -1) % 4]
            c = np.asarray(c, dtype=float) * powers
            return c.real, c.imag
        nr, ni = on_axis(self.num)
        dr, di = on_axis(self.den)
        im = np.trim_zeros(np.polysub(np.polymul(di, nr), np.polymul(dr, ni)), "f")
        if im.size == 0:                     # real for every y: no crossing is isolated
            return []
        ys = np.roots(im) if im.size > 1 else np.array([])
        out = []
        for y in ys:
            if y.real < 0 or abs(y.imag) > 1e-9 * max(1.0, abs(y)):
                continue
            y = float(y.real)
            nv, dv = np.polyval(self.num, 1j * y), np.polyval(self.den, 1j * y)
            if abs(nv) == 0.0:
                continue
            out.append((float(-(dv * np.conj(nv)).real / (k * abs(nv) ** 2)), y))
        return sorted(out)


def closed_filter(filt: TransferFilter, k: float, omega: float = 1.0):
    """State space ``(A, B, C, D)`` of C(s) = k w D(s) / (1 + k w D(s)).

    Realisation: x' = (A_D - k w B_D C_D) x + B_D v, y = k w C_D x.
    """
    a_d, b_d, c_d = filt.state_space()
    kw = k * omega
    a = a_d - kw * np.outer(b_d, c_d)
    return a, b_d[:, None].copy(), (kw * c_d)[None, :], np.zeros((1, 1))


def one_minus_closed_filter(filt: TransferFilter, k: float, omega: float = 1.0):
    """State space of 1 - C(s) = 1 / (1 + k w D(s)) (feedthrough 1)."""
    a, b, c, _ = closed_filter(filt, k, omega)
    return a, b, -c, np.ones((1, 1))
