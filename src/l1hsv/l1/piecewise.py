"""Piecewise-constant (sampled-data) adaptation law of the L1 literature.

Hovakimyan & Cao (2010), Section 3.3 / 4.x: with a sampling period T_s the predictor is

    x_hat' = A_m x_hat + b (omega_0 u + sigma_hat_m) + b_perp sigma_hat_um

and at every t_i = i T_s the estimate [sigma_hat_m; sigma_hat_um] is set, and held until the next
sample, to the value that would drive the prediction error x_tilde = x_hat - x to zero at t_i + T_s
under the error dynamics x_tilde' = A_m x_tilde + Bbar sigma_hat:

    sigma_hat(t_i) = -Bbar^-1 Phi(T_s)^-1 e^{A_m T_s} x_tilde(t_i),   Bbar = [b, b_perp],
    Phi(T_s) = int_0^{T_s} e^{A_m tau} d tau.

The matrices e^{A_m T_s}, Phi(T_s) and the gain K = -Bbar^-1 Phi^-1 e^{A_m T_s} are computed once
(Van Loan block exponential) when the :class:`PiecewiseConstantLaw` is built. The control law is
(10) with the matched estimate only: u = -k D(s)(omega_0 u + sigma_hat_m - k_g r). It packs to the
layout every law of :mod:`l1hsv.l1.layout` shares, so it runs through the same kernels of
:mod:`l1hsv.l1.core` (in the library's :func:`~l1hsv.l1.simulate` and in any loop of the
autopilot). The unmatched
compensation of the book's output-feedback/unmatched variants is not implemented; for matched
uncertainty sigma_hat_um only absorbs transients.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.linalg

from l1hsv._numba import njit
from l1hsv.errors import DesignError
from l1hsv.l1 import layout as L
from l1hsv.l1._checks import number, real_array
from l1hsv.l1.core import check_sizes, l1_control_at, l1_deriv_into, l1_sizes, law_sample_at
from l1hsv.l1.design import L1Design, _real, _vector


def zoh_matrices(am: np.ndarray, ts: float) -> tuple[np.ndarray, np.ndarray]:
    """(e^{A_m T_s}, Phi(T_s) = int_0^{T_s} e^{A_m tau} d tau) from one block exponential.
    ``am`` a square matrix of finite real numbers, ``ts`` > 0 (a string had raised an
    AttributeError from inside, ``ts`` = nan had given matrices of nan)."""
    am = np.atleast_2d(real_array(am, "am", "a square matrix of finite real numbers"))
    if am.ndim != 2 or am.shape[0] != am.shape[1] or not np.all(np.isfinite(am)):
        raise DesignError("am", f"must be a square matrix of finite real numbers, got shape "
                                f"{am.shape}")
    ts = number(ts, "ts", 0.0, strict=True)
    n = am.shape[0]
    m = np.zeros((2 * n, 2 * n))
    m[:n, :n] = am
    m[:n, n:] = np.eye(n)
    e = scipy.linalg.expm(m * ts)
    return e[:n, :n].copy(), e[:n, n:].copy()


@dataclass(frozen=True)
class PiecewiseConstantLaw:
    """The sampled-data L1 controller built on an :class:`L1Design` (uses A_m, b, D, k, k_g).

    ``omega0`` is the nominal input gain used in the predictor and control law (default: the
    design's initial omega estimate).
    """

    design: L1Design
    Ts: float
    omega0: float | None = None

    def __post_init__(self):
        if not isinstance(self.design, L1Design):
            raise DesignError("design", f"must be an L1Design, got {type(self.design).__name__}")
        ts = _real(self.Ts, "Ts")
        if not np.isfinite(ts) or ts <= 0.0:
            raise DesignError("Ts", f"sampling period must be > 0, got {self.Ts}")
        object.__setattr__(self, "Ts", ts)
        if self.design.predictor_gain != 0.0:
            raise DesignError("predictor_gain", f"the piecewise-constant law samples the "
                              f"prediction error of A_m alone; needs 0, got "
                              f"{self.design.predictor_gain}")
        w0 = self.design.omega0 if self.omega0 is None else _real(self.omega0, "omega0")
        lo, hi = self.design.omega_bounds
        if not (np.isfinite(w0) and lo <= w0 <= hi):
            # the nominal input gain outside the design's set: omega0 = 100 for a set [0.5,
            # 1.5] tracked 0.27 of the command with status "ok"
            raise DesignError("omega0", f"the nominal input gain must lie in the design's "
                                        f"omega_bounds [{lo:g}, {hi:g}], got {w0!r}")
        object.__setattr__(self, "omega0", w0)
        try:
            gain = self.gain
        except np.linalg.LinAlgError:                # Phi(Ts) singular: Ts = 5e-324
            gain = None
        if gain is None or not np.all(np.isfinite(gain)):    # Ts = 1e-310: beyond any double
            # (Ts = 1e300 overflows A_m Ts instead: it had been called too short as well)
            why = "too short" if ts < 1.0 else "so long that A_m Ts overflows"
            raise DesignError("Ts", f"the sampling period {ts:g} s gives no finite gain K = "
                                    f"-Phi(Ts)^-1 e^(A_m Ts): {why} for double precision")
        if not np.any(gain):       # e^(A_m Ts) = 0: a law that never adapts (Ts = 1e6 s)
            raise DesignError("Ts", f"the sampling period {ts:g} s is so long that e^(A_m Ts) "
                                    f"is 0 in double precision: the gain K is zero and the law "
                                    f"would never adapt")

    @cached_property
    def Bbar(self) -> np.ndarray:
        d = self.design
        return np.column_stack([d.b, d.b_perp]) if d.n > 1 else d.b[:, None].copy()

    @cached_property
    def zoh(self) -> tuple[np.ndarray, np.ndarray]:
        """(e^{A_m T_s}, Phi(T_s)), computed once."""
        return zoh_matrices(self.design.Am, self.Ts)

    @cached_property
    def gain(self) -> np.ndarray:
        """K = -Bbar^-1 Phi(T_s)^-1 e^{A_m T_s}: sigma_hat(t_i) = K x_tilde(t_i)."""
        ead, phi = self.zoh
        return -np.linalg.solve(self.Bbar, np.linalg.solve(phi, ead))

    @property
    def n_theta(self) -> int:
        """Size of the state's theta slot: the unmatched estimate sigma_um (n - 1, at least 1)."""
        return max(1, self.design.n - 1)

    def pack(self, law: str = "piecewise") -> np.ndarray:
        """The shared packed layout of :mod:`l1hsv.l1.layout` (law "piecewise"): the design's
        A_m, b, D(s), k, k_g, omega_0 and T_s, then b_perp and the gain K."""
        if law != "piecewise":
            raise DesignError("law", f"a PiecewiseConstantLaw packs as 'piecewise', got {law!r}")
        d = self.design
        p = d.pack("l1")
        p[L.LAW] = L.LAW_PIECEWISE
        p[L.NTH] = self.n_theta
        p[L.TS] = self.Ts
        bperp = self.Bbar[:, 1:] if d.n > 1 else np.zeros((1, 0))
        return np.concatenate([p, bperp.ravel(), self.gain.ravel()])

    def state_size(self) -> int:
        return L.state_size(self.design.n, self.design.D.order, self.n_theta)

    def initial_state(self, x0=None) -> np.ndarray:
        """[x_hat = x0, sigma_um = 0, sigma_m = 0, omega_0, x_D = 0]."""
        n = self.design.n
        x0 = np.zeros(n) if x0 is None else _vector(x0, "x0", n)
        return np.concatenate([x0, np.zeros(self.n_theta), [0.0, self.omega0],
                               np.zeros(self.design.D.order)])

    def split_state(self, x_pc: np.ndarray) -> dict[str, np.ndarray]:
        """Name the parts of a state (or of a time series of states, last axis): x_hat,
        sigma_hat (matched), sigma_um_hat (unmatched: the theta slot, :attr:`n_theta` entries;
        n - 1 of them, or one that stays 0 when n = 1 and there is no unmatched direction),
        omega_hat (omega_0), x_filter. Together they name every entry of the state."""
        n = self.design.n
        i_th, i_si, i_om, i_d = L.state_offsets(n, self.n_theta)
        x_pc = np.asarray(x_pc)
        return {"x_hat": x_pc[..., :i_th], "sigma_um_hat": x_pc[..., i_th:i_si],
                "sigma_hat": x_pc[..., i_si], "omega_hat": x_pc[..., i_om],
                "x_filter": x_pc[..., i_d:]}


@njit
def pc_control(x_pc, p):
    """u = -k C_D x_D."""
    check_sizes(x_pc, None, p)
    n, nd, nth = l1_sizes(p)
    return l1_control_at(x_pc, 0, p, n, nd, nth)


@njit
def pc_deriv_into(x_pc, x, r, p, out):
    """Derivative of the state between samples (estimates held); returns u."""
    return l1_deriv_into(x_pc, x, r, p, out)


@njit
def pc_sample(x_pc, x, p):
    """The sampling update: state in, state out, [sigma_m; sigma_um] = K (x_hat - x)."""
    check_sizes(x_pc, x, p)
    if p[L.LAW] != L.LAW_PIECEWISE:      # L1Design.pack() has no gain K: read past its end
        raise DesignError("p", "pc_sample needs a piecewise law's packed design "
                               "(PiecewiseConstantLaw.pack()); this one has no sampling gain")
    n, nd, nth = l1_sizes(p)
    new = x_pc.copy()
    law_sample_at(new, 0, p, x, n, nd, nth)
    return new
