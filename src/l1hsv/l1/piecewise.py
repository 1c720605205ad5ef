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
(10) with the matched estimate only: u = -k D(s)(omega_0 u + sigma_hat_m - k_g r). The unmatched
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
from l1hsv.l1.design import L1Design

_HEADER = 5  # n, nd, k, k_g, omega_0


def zoh_matrices(am: np.ndarray, ts: float) -> tuple[np.ndarray, np.ndarray]:
    """(e^{A_m T_s}, Phi(T_s) = int_0^{T_s} e^{A_m tau} d tau) from one block exponential."""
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
        ts = float(self.Ts)
        if not np.isfinite(ts) or ts <= 0.0:
            raise DesignError("Ts", f"sampling period must be > 0, got {self.Ts}")
        object.__setattr__(self, "Ts", ts)
        w0 = self.design.omega0 if self.omega0 is None else float(self.omega0)
        if w0 == 0.0 or not np.isfinite(w0):
            raise DesignError("omega0", "nominal input gain must be finite and nonzero")
        object.__setattr__(self, "omega0", w0)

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

    def pack(self) -> np.ndarray:
        d = self.design
        a_d, b_d, c_d = d.D.state_space()
        head = np.array([d.n, a_d.shape[0], d.k, d.k_g, self.omega0], dtype=float)
        return np.concatenate(
            [head, d.Am.ravel(), d.b, self.Bbar.ravel(), self.gain.ravel(), a_d.ravel(), b_d, c_d]
        )

    def state_size(self) -> int:
        return 2 * self.design.n + self.design.D.order

    def initial_state(self, x0=None) -> np.ndarray:
        n = self.design.n
        x0 = np.zeros(n) if x0 is None else np.asarray(x0, dtype=float).ravel()
        return np.concatenate([x0, np.zeros(n), np.zeros(self.design.D.order)])


@njit
def pc_control(x_pc, p):
    """u = -k C_D x_D."""
    n = int(p[0])
    nd = int(p[1])
    off_c = _HEADER + n * n + n + 2 * n * n + nd * nd + nd
    chi = 0.0
    for i in range(nd):
        chi += p[off_c + i] * x_pc[2 * n + i]
    return -p[2] * chi


@njit
def pc_deriv_into(x_pc, x, r, p, out):
    """Derivative of [x_hat, sigma_hat (held: zero derivative), x_D]; returns u."""
    n = int(p[0])
    nd = int(p[1])
    oa = _HEADER
    ob = oa + n * n
    obb = ob + n
    oad = obb + 2 * n * n
    obd = oad + nd * nd
    k_g = p[3]
    w0 = p[4]
    u = pc_control(x_pc, p)
    for i in range(n):
        acc = p[ob + i] * w0 * u
        for j in range(n):
            acc += p[oa + i * n + j] * x_pc[j] + p[obb + i * n + j] * x_pc[n + j]
        out[i] = acc
        out[n + i] = 0.0
    rbar = w0 * u + x_pc[n] - k_g * r
    for i in range(nd):
        acc = 0.0
        for j in range(nd):
            acc += p[oad + i * nd + j] * x_pc[2 * n + j]
        out[2 * n + i] = acc + p[obd + i] * rbar
    return u


@njit
def pc_sample(x_pc, x, p):
    """The sampling update: state in, state out, sigma_hat = K (x_hat - x)."""
    n = int(p[0])
    ok = _HEADER + n * n + n + n * n
    new = x_pc.copy()
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += p[ok + i * n + j] * (x_pc[j] - x[j])
        new[n + i] = acc
    return new
