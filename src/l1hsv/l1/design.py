"""Frozen, validated L1 design objects and the quantities derived from them.

Notation follows Section III of the paper (equations (3)-(10)) and Hovakimyan & Cao, *L1 Adaptive
Control Theory* (SIAM 2010):

* plant form (3):  x' = A_m x + b (mu + f(x, z, t)),  mu = F(s) u,  y = c^T x
* predictor (8), adaptive laws (9) with projection, control law (10)

Derived quantities (never stored as inputs): ``P`` from A_m^T P + P A_m = -Q,
``k_g = -1/(c^T A_m^-1 b)``, ``C(s) = k D(s)/(1 + k D(s))`` (F(s) = 1), ``H(s) = (sI-A_m)^-1 b``,
``G(s) = H(s)(1 - C(s))``. :meth:`L1Design.pack` turns the design into the flat float array the
compiled kernels of :mod:`l1hsv.l1.core` read.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property
from types import MappingProxyType

import numpy as np
import scipy.linalg

from l1hsv.errors import DesignError
from l1hsv.l1 import layout as L
from l1hsv.l1._checks import input_gain, real_array
from l1hsv.l1.filters import TransferFilter, closed_filter, one_minus_closed_filter

#: Regressor choices: the paper's scalar theta times ||x||_inf, or a vector theta^T x.
REGRESSORS = ("inf_norm", "state")


def _frozen(arr: np.ndarray) -> np.ndarray:
    arr = np.array(arr, dtype=float)
    arr.setflags(write=False)
    return arr


def _floats(value, name: str, what: str) -> np.ndarray:
    """``value`` as a float array, or :class:`DesignError` naming ``name``
    (:func:`~l1hsv.l1._checks.real_array`)."""
    return real_array(value, name, what)


def _matrix(value, name: str) -> np.ndarray:
    arr = np.atleast_2d(_floats(value, name, "a square matrix of real numbers"))
    if arr.ndim != 2 or arr.shape[0] != arr.shape[1]:
        raise DesignError(name, f"must be a square matrix, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise DesignError(name, "must be finite")
    return arr


def _vector(value, name: str, n: int) -> np.ndarray:
    arr = np.atleast_1d(_floats(value, name, f"a vector of {n} real numbers")).ravel()
    if arr.size != n:
        raise DesignError(name, f"must have {n} entries (the size of A_m), got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise DesignError(name, "must be finite")
    return arr


def _real(value, name: str) -> float:
    """A real number (not a bool, not a string of digits) as a float, or :class:`DesignError`."""
    if isinstance(value, bool | str | bytes):
        raise DesignError(name, f"must be a number, got {value!r}")
    try:
        return float(value)
    except (TypeError, ValueError, OverflowError) as exc:
        raise DesignError(name, f"must be a number, got {value!r:.80}") from exc


def _positive(value, name: str) -> float:
    v = _real(value, name)
    if not np.isfinite(v) or v <= 0.0:
        raise DesignError(name, f"must be finite and > 0, got {v}")
    return v


@dataclass(frozen=True, eq=False)
class L1Design:
    """One L1 adaptive controller design (paper Section III).

    Parameters
    ----------
    Am, b, c : the reference model ``A_m`` (n x n, Hurwitz), input vector ``b`` and output vector
        ``c`` of (3).
    Q : positive definite n x n weight of the Lyapunov equation.
    gamma_theta, gamma_sigma, gamma_omega : adaptation gains (> 0) of (9).
    D : the filter D(s): a :class:`TransferFilter`, a ``(num, den)`` pair or a SISO control LTI.
        Strictly proper; poles in the open left half-plane or at 0; C(s) must be stable.
    k : feedback gain (> 0) of the control law (10).
    theta_bound : L1 of (4). For ``regressor="inf_norm"`` the set is |theta| <= L1; for
        ``regressor="state"`` it is the Euclidean ball ||theta||_2 <= L1.
    sigma_bound : sigma_b, the set of sigma-hat is [-sigma_b, sigma_b].
    omega_bounds : (omega_l, omega_h), nonzero, one sign, omega_l < omega_h.
    theta0, sigma0, omega0 : initial estimates; each must lie inside its projection set.
    regressor : ``"inf_norm"`` (paper: theta ||x||_inf) or ``"state"`` (theta^T x).
    projection_eps : epsilon of the projection's convex function (> 0); estimates move freely
        in the inner set of radius bound/sqrt(1+eps) and are held inside the bound itself.
    predictor_gain : K_sp >= 0 of the state predictor x_hat' = A_m x_hat + b (...) -
        K_sp (x_hat - x) (0: the paper's (8)). It leaves the reference system and C(s) as they
        are and moves the prediction error's dynamics from A_m to A_m - K_sp I: with the
        sigma law they form an oscillation of frequency about sqrt(Gamma_sigma b^T P b) and
        damping (|a_m| + K_sp) / (2 sqrt(Gamma_sigma b^T P b)) in a scalar loop, nearly
        undamped with K_sp = 0 when A_m is slow and Gamma large (the predictor gain of the L1
        literature; the closed-loop reference model of MRAC plays the same part).
    name : label; provenance : field -> where its value comes from (paper section, chosen: why).
    """

    Am: np.ndarray
    b: np.ndarray
    c: np.ndarray
    Q: np.ndarray
    gamma_theta: float
    gamma_sigma: float
    gamma_omega: float
    D: TransferFilter
    k: float
    theta_bound: float
    sigma_bound: float
    omega_bounds: tuple[float, float]
    theta0: np.ndarray | float = 0.0
    sigma0: float = 0.0
    omega0: float | None = None
    regressor: str = "inf_norm"
    projection_eps: float = 0.1
    predictor_gain: float = 0.0
    name: str = "l1"
    provenance: Mapping[str, str] = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self):
        set_ = object.__setattr__
        am = _matrix(self.Am, "Am")
        n = am.shape[0]
        eig = np.linalg.eigvals(am)
        if np.any(eig.real >= 0.0):
            raise DesignError("Am", f"A_m must be Hurwitz; eigenvalues {np.round(eig, 6)}")
        b = _vector(self.b, "b", n)
        if not np.any(b):
            raise DesignError("b", "must be nonzero")
        c = _vector(self.c, "c", n)
        q = _matrix(self.Q, "Q")
        if q.shape != (n, n):
            raise DesignError("Q", f"must be {n}x{n}, got {q.shape}")
        if not np.allclose(q, q.T, rtol=0, atol=1e-12 * max(1.0, np.abs(q).max())):
            raise DesignError("Q", "must be symmetric")
        if np.linalg.eigvalsh(q).min() <= 0.0:
            raise DesignError("Q", "must be positive definite")
        for name in ("gamma_theta", "gamma_sigma", "gamma_omega", "k", "theta_bound",
                     "sigma_bound", "projection_eps"):
            set_(self, name, _positive(getattr(self, name), name))
        ksp = _real(self.predictor_gain, "predictor_gain")
        if not np.isfinite(ksp) or ksp < 0.0:
            raise DesignError("predictor_gain", f"must be finite and >= 0, got {ksp}")
        set_(self, "predictor_gain", ksp)
        if not isinstance(self.regressor, str) or self.regressor not in REGRESSORS:
            raise DesignError("regressor", f"must be one of {REGRESSORS}, got {self.regressor!r}")
        try:
            lo, hi = (_real(v, "omega_bounds") for v in self.omega_bounds)
        except (TypeError, ValueError) as exc:
            raise DesignError("omega_bounds", "must be a pair (omega_l, omega_h)") from exc
        if not (np.isfinite(lo) and np.isfinite(hi)) or lo == 0.0 or hi == 0.0 or lo * hi < 0.0:
            raise DesignError(
                "omega_bounds", f"omega_l, omega_h must be nonzero and of one sign, got {lo}, {hi}"
            )
        if not lo < hi:
            raise DesignError("omega_bounds", f"need omega_l < omega_h, got {lo}, {hi}")
        filt = TransferFilter.from_any(self.D)
        set_(self, "Am", _frozen(am))
        set_(self, "b", _frozen(b))
        set_(self, "c", _frozen(c))
        set_(self, "Q", _frozen(q))
        set_(self, "D", filt)
        set_(self, "omega_bounds", (lo, hi))
        # the closed filter C(s) stable for the nominal w = 1 (F = 1, the paper's) and for every
        # input gain in [omega_l, omega_h]: stable at the ends, and no pole crossing the
        # imaginary axis in between (a filter stable at 0.5 and 1.5 was unstable at 0.6-0.9)
        for w in (1.0, lo, hi):
            a_c = closed_filter(filt, self.k, w)[0]
            if np.any(np.linalg.eigvals(a_c).real >= 0.0):
                raise DesignError(
                    "D", f"C(s) = k w D/(1 + k w D) is unstable for w = {w} (k = {self.k})"
                )
        for w, y in filt.closed_crossings(self.k):
            if lo <= w <= hi:
                raise DesignError(
                    "D", f"C(s) = k w D/(1 + k w D) has a pole on the imaginary axis (s = "
                         f"{y:.6g}j) at w = {w:.6g}, inside omega_bounds [{lo}, {hi}] (k = "
                         f"{self.k}): it is not stable over the whole set")
        # k_g needs c^T A_m^-1 b != 0
        dc = float(c @ np.linalg.solve(am, b))
        if dc == 0.0:
            raise DesignError("c", "c^T A_m^-1 b = 0: k_g = -1/(c^T A_m^-1 b) is undefined")
        # initial estimates
        nth = 1 if self.regressor == "inf_norm" else n
        th0 = _floats(self.theta0, "theta0", "a real number or a vector of them")
        th0 = np.atleast_1d(th0).ravel()
        if th0.size == 1 and nth > 1:
            th0 = np.full(nth, th0[0])
        if th0.size != nth or not np.all(np.isfinite(th0)):
            raise DesignError("theta0", f"must have {nth} finite entries")
        if np.linalg.norm(th0) > self.theta_bound:
            raise DesignError("theta0", f"|theta0| = {np.linalg.norm(th0)} > theta_bound")
        set_(self, "theta0", _frozen(th0))
        s0 = _real(self.sigma0, "sigma0")
        if not np.isfinite(s0) or abs(s0) > self.sigma_bound:
            raise DesignError("sigma0", f"must satisfy |sigma0| <= sigma_bound, got {s0}")
        set_(self, "sigma0", s0)
        w0 = 0.5 * (lo + hi) if self.omega0 is None else _real(self.omega0, "omega0")
        if not (lo <= w0 <= hi):
            raise DesignError("omega0", f"must lie in [{lo}, {hi}], got {w0}")
        set_(self, "omega0", w0)
        if not isinstance(self.provenance, Mapping):
            raise DesignError("provenance", f"must be a mapping of field names to where their "
                                            f"values come from, got {self.provenance!r:.80}")
        set_(self, "provenance", MappingProxyType(dict(self.provenance)))

    def __reduce__(self):
        """Pickled (and deep-copied) through :meth:`to_dict`: the read-only provenance mapping
        cannot be pickled itself (worker processes take designs this way)."""
        return _from_dict, (self.to_dict(),)

    def __eq__(self, other) -> bool:
        """Equal designs: every field equal (arrays element-wise); provenance is not compared."""
        if not isinstance(other, L1Design):
            return NotImplemented
        import dataclasses

        for f in dataclasses.fields(self):
            if f.name == "provenance":
                continue
            a, b = getattr(self, f.name), getattr(other, f.name)
            if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
                if not np.array_equal(a, b):
                    return False
            elif a != b:
                return False
        return True

    __hash__ = None

    # ------------------------------------------------------------------ derived quantities
    @property
    def n(self) -> int:
        """State dimension n."""
        return self.Am.shape[0]

    @property
    def n_theta(self) -> int:
        return 1 if self.regressor == "inf_norm" else self.n

    @cached_property
    def P(self) -> np.ndarray:
        """Solution of A_m^T P + P A_m = -Q (symmetric positive definite)."""
        p = scipy.linalg.solve_continuous_lyapunov(self.Am.T, -self.Q)
        return _frozen(0.5 * (p + p.T))

    @property
    def lyapunov_residual(self) -> float:
        """max |A_m^T P + P A_m + Q| (should be at rounding level)."""
        return float(np.abs(self.Am.T @ self.P + self.P @ self.Am + self.Q).max())

    @cached_property
    def k_g(self) -> float:
        """Feedforward gain k_g = -1/(c^T A_m^-1 b)."""
        return float(-1.0 / (self.c @ np.linalg.solve(self.Am, self.b)))

    @property
    def theta_l1_bound(self) -> float:
        """L of the L1 condition: max over the theta set of ||theta||_1 (theta^T x form), or L1."""
        if self.regressor == "inf_norm":
            return self.theta_bound
        return float(np.sqrt(self.n) * self.theta_bound)

    @cached_property
    def b_perp(self) -> np.ndarray:
        """Orthonormal basis (n x n-1) of the complement of b (unmatched directions)."""
        if self.n == 1:
            return _frozen(np.zeros((1, 0)))
        return _frozen(scipy.linalg.null_space(self.b[None, :]))

    def C_ss(self, omega: float = 1.0):
        """State space (A, B, C, D) of C(s) = k w D(s)/(1 + k w D(s)); w = 1 means F(s) = 1
        (``omega``: a finite nonzero input gain, :func:`~l1hsv.l1._checks.input_gain`)."""
        return closed_filter(self.D, self.k, input_gain(omega))

    def C0(self, omega: float = 1.0) -> float:
        """DC gain C(0)."""
        a, b, c, _ = self.C_ss(omega)
        return float(-(c @ np.linalg.solve(a, b))[0, 0])

    def H_ss(self):
        """State space of H(s) = (sI - A_m)^-1 b (n outputs)."""
        return self.Am.copy(), self.b[:, None].copy(), np.eye(self.n), np.zeros((self.n, 1))

    def G_ss(self, omega: float = 1.0):
        """State space of G(s) = H(s)(1 - C(s)) (n outputs, 1 input)."""
        return series(one_minus_closed_filter(self.D, self.k, input_gain(omega)), self.H_ss())

    def HCkg_ss(self, omega: float = 1.0):
        """State space of H(s) C(s) k_g (used in rho_r of (7))."""
        a, b, c, d = series(self.C_ss(omega), self.H_ss())
        return a, b * self.k_g, c, d * self.k_g

    # ------------------------------------------------------------------ compiled boundary
    def pack(self, law: str = "l1") -> np.ndarray:
        """Flat float64 parameter array read by the compiled kernels (layout in ``layout.py``),
        for one of the laws of :data:`~l1hsv.l1.layout.LAWS`: "l1" (the design's own), "mrac"
        (the same predictor and adaptive laws, C(s) = 1) or "fixed" (adaptation off)."""
        if not isinstance(law, str) or law not in L.LAWS or law == "piecewise":
            raise DesignError("law", f"must be one of {sorted(set(L.LAWS) - {'piecewise'})} "
                                     f"(the piecewise law packs through PiecewiseConstantLaw), "
                                     f"got {law!r}")
        a_d, b_d, c_d = self.D.state_space()
        n, nd = self.n, a_d.shape[0]
        head = np.zeros(L.HEADER)
        head[L.N] = n
        head[L.ND] = nd
        head[L.NTH] = self.n_theta
        head[L.REG] = 0.0 if self.regressor == "inf_norm" else 1.0
        head[L.K] = self.k
        head[L.KG] = self.k_g
        head[L.G_TH] = self.gamma_theta
        head[L.G_SI] = self.gamma_sigma
        head[L.G_OM] = self.gamma_omega
        head[L.TH_MAX] = self.theta_bound
        head[L.SI_B] = self.sigma_bound
        head[L.OM_LO], head[L.OM_HI] = self.omega_bounds
        head[L.EPS] = self.projection_eps
        head[L.LAW] = L.LAWS[law]
        head[L.BPB] = float(self.b @ self.P @ self.b)
        head[L.KSP] = self.predictor_gain
        return np.concatenate(
            [head, self.Am.ravel(), self.b, self.P @ self.b, a_d.ravel(), b_d, c_d]
        )

    def state_size(self) -> int:
        return L.state_size(self.n, self.D.order, self.n_theta)

    def initial_state(self, x0=None) -> np.ndarray:
        """Controller state [x_hat, theta_hat, sigma_hat, omega_hat, x_D] at t = 0.

        x_hat(0) = x0 (the paper's predictor initial condition), filter state zero.
        """
        x0 = np.zeros(self.n) if x0 is None else _vector(x0, "x0", self.n)
        return np.concatenate(
            [x0, self.theta0, [self.sigma0, self.omega0], np.zeros(self.D.order)]
        )

    def split_state(self, x_l1: np.ndarray) -> dict[str, np.ndarray]:
        """Name the parts of a controller state (or of a time series of states, last axis)."""
        i_th, i_si, i_om, i_d = L.state_offsets(self.n, self.n_theta)
        x_l1 = np.asarray(x_l1)
        return {
            "x_hat": x_l1[..., :i_th],
            "theta_hat": x_l1[..., i_th:i_si],
            "sigma_hat": x_l1[..., i_si],
            "omega_hat": x_l1[..., i_om],
            "x_filter": x_l1[..., i_d:],
        }

    def to_dict(self) -> dict:
        """Every field (arrays as lists, D(s) as its numerator and denominator; JSON-ready)."""
        import dataclasses

        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name == "D":
                v = {"num": np.asarray(v.num, dtype=float).tolist(),
                     "den": np.asarray(v.den, dtype=float).tolist()}
            elif isinstance(v, np.ndarray):
                v = v.tolist()
            elif f.name == "provenance":
                v = dict(v)
            out[f.name] = list(v) if isinstance(v, tuple) else v
        return out

    def replace(self, **changes) -> L1Design:
        """A copy with some fields changed (validated again)."""
        import dataclasses

        names = [f.name for f in dataclasses.fields(self)]
        for key in changes:
            if key not in names:
                raise DesignError(key, f"is not a field of L1Design; fields: {', '.join(names)}")
        return dataclasses.replace(self, **changes)


def _from_dict(d: dict) -> L1Design:
    return L1Design(**d)


def series(first, second):
    """State space of ``second(s) first(s)`` (first's output drives second's input)."""
    a1, b1, c1, d1 = first
    a2, b2, c2, d2 = second
    n1, n2 = a1.shape[0], a2.shape[0]
    a = np.zeros((n1 + n2, n1 + n2))
    a[:n1, :n1] = a1
    a[n1:, :n1] = b2 @ c1
    a[n1:, n1:] = a2
    b = np.vstack([b1, b2 @ d1])
    c = np.hstack([d2 @ c1, c2])
    d = d2 @ d1
    return a, b, c, d
