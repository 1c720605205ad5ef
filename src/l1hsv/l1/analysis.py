"""Design checks: L1 norm, the L1 stability condition, the bounds of (7), C(0), delay margin.

L1 norm of a stable LTI system (A, B, C, D): ||G||_L1 = max_i sum_j (|D_ij| + int_0^inf |g_ij|),
g(t) = C e^{At} B. The impulse response is propagated exactly on a grid (x_{k+1} = e^{Ah} x_k);
inside every grid interval where g changes sign the zero is located by bisection with the exact
exponentials e^{A h / 2^j}; between consecutive zeros g has one sign, so int |g| = |S(z_{i+1}) -
S(z_i)| with the exact primitive S(t) = C A^-1 e^{At} B. The remaining errors are a sign change
hidden inside one grid interval (controlled by halving h until two levels agree to ``rtol``) and
the tail beyond the stopping time, bounded rigorously with the Lyapunov function x^T P x,
A^T P + P A = -I: int_T^inf |c x| <= ||c|| sqrt(x_T^T P x_T / lambda_min(P)) 2 lambda_max(P).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np
import scipy.linalg

from l1hsv._numba import njit
from l1hsv.errors import DesignError
from l1hsv.l1._checks import continuous, finite_vector, input_gain, number, real_array
from l1hsv.l1.design import L1Design

_BISECT_LEVELS = 40


@njit
def _l1_channel(e_h, ladder, a_inv_c, c, b, p_lyap, lam_min, lam_max, rtol, atol, max_steps):
    """int_0^inf |c e^{At} b| dt. Returns (integral, tail bound, steps, converged)."""
    n = b.shape[0]
    x = b.copy()
    g_prev = 0.0
    for i in range(n):
        g_prev += c[i] * x[i]
    s_last = 0.0
    for i in range(n):
        s_last += a_inv_c[i] * x[i]
    total = 0.0
    cnorm = 0.0
    for i in range(n):
        cnorm += c[i] * c[i]
    cnorm = math.sqrt(cnorm)
    xn = np.empty(n)
    xm = np.empty(n)
    xl = np.empty(n)
    tail = np.inf
    steps = 0
    for k in range(max_steps):
        steps = k + 1
        for i in range(n):
            acc = 0.0
            for j in range(n):
                acc += e_h[i, j] * x[j]
            xn[i] = acc
        g = 0.0
        for i in range(n):
            g += c[i] * xn[i]
        if g_prev * g < 0.0:
            for i in range(n):
                xl[i] = x[i]
            gl = g_prev
            for lev in range(ladder.shape[0]):
                for i in range(n):
                    acc = 0.0
                    for j in range(n):
                        acc += ladder[lev, i, j] * xl[j]
                    xm[i] = acc
                gm = 0.0
                for i in range(n):
                    gm += c[i] * xm[i]
                if gm * gl > 0.0:
                    for i in range(n):
                        xl[i] = xm[i]
            s_z = 0.0
            for i in range(n):
                s_z += a_inv_c[i] * xl[i]
            total += abs(s_z - s_last)
            s_last = s_z
        elif g == 0.0 and g_prev != 0.0:
            s_z = 0.0
            for i in range(n):
                s_z += a_inv_c[i] * xn[i]
            total += abs(s_z - s_last)
            s_last = s_z
        for i in range(n):
            x[i] = xn[i]
        if g != 0.0:
            g_prev = g
        if k % 32 == 31:
            v = 0.0
            for i in range(n):
                for j in range(n):
                    v += x[i] * p_lyap[i, j] * x[j]
            tail = cnorm * math.sqrt(max(v, 0.0) / lam_min) * 2.0 * lam_max
            s_now = 0.0
            for i in range(n):
                s_now += a_inv_c[i] * x[i]
            if tail <= max(atol, rtol * (total + abs(s_now - s_last))):
                break
    s_now = 0.0
    for i in range(n):
        s_now += a_inv_c[i] * x[i]
    total += abs(s_now - s_last)
    return total, tail, steps, tail < np.inf


@dataclass(frozen=True)
class L1NormResult:
    """||G||_L1 with its error estimate; ``per_row`` holds each output's row sum."""

    value: float
    per_row: tuple[float, ...]
    error_estimate: float
    grid_step: float
    refinements: int

    def to_dict(self) -> dict:
        return asdict(self)


def _as_abcd(sys):
    """``(A, B, C, D)`` as 2-D arrays of consistent shapes: a 1-D ``B`` is a column (one input,
    as :class:`L1Design` takes its ``b``), a 1-D ``C`` a row (one output), a scalar ``D`` fills
    (outputs x inputs). Raises :class:`~l1hsv.errors.DesignError` (field ``sys``) otherwise
    (the kernels read the arrays unchecked: a 1-D ``b`` taken as a row gave 4.0 for a norm of
    0.9)."""
    if isinstance(sys, tuple):
        if len(sys) != 4:
            raise DesignError("sys", f"an (A, B, C, D) tuple has 4 entries, got {len(sys)}")
        a, b, c, d = (real_array(m, "sys", f"an (A, B, C, D) tuple of real arrays ({name} is "
                                           f"{m!r:.40})")
                      for m, name in zip(sys, "ABCD", strict=True))
        a = np.atleast_2d(a)
        b = b[:, None] if b.ndim == 1 else np.atleast_2d(b)
        c = c[None, :] if c.ndim == 1 else np.atleast_2d(c)
        d = np.full((c.shape[0], b.shape[1]), float(d)) if d.ndim == 0 else np.atleast_2d(d)
    else:
        import control

        if not isinstance(sys, control.LTI):      # None, a list: an AttributeError from control
            raise DesignError("sys", f"must be a control LTI system (control.ss, control.tf) or "
                                     f"an (A, B, C, D) tuple, got {type(sys).__name__}")
        continuous(sys, "sys")
        try:
            ss = control.ss(sys)
        except ValueError as exc:                 # an improper transfer function
            raise DesignError("sys", f"has no state-space realisation ({exc})") from None
        a, b, c, d = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (ss.A, ss.B, ss.C, ss.D))
    if a.size == 0:
        a = np.zeros((0, 0))
    n = a.shape[0]
    if a.shape != (n, n) or b.shape[0] != n or c.shape[1] != n or \
            d.shape != (c.shape[0], b.shape[1]):
        raise DesignError("sys", f"inconsistent shapes: A {a.shape}, B {b.shape}, C {c.shape}, "
                                 f"D {d.shape} (A n x n, B n x m, C p x n, D p x m)")
    if not all(np.all(np.isfinite(m)) for m in (a, b, c, d)):
        raise DesignError("sys", "A, B, C, D must be finite")
    return a, b, c, d


#: Most integration steps :func:`l1_norm` takes on its first level (chosen: 800 times the paper's
#: stiffest loop, the velocity loop's 120,000; each refinement doubles them. Measured: a 2-state
#: loop with poles at 0.02 and 2000 1/s, 1.2e7 steps on its first level, took 1.7 s; at the
#: bound such a norm takes tens of seconds, beyond it hours).
MAX_L1_STEPS = 10**8


def l1_norm(sys, rtol: float = 1e-6, atol: float = 0.0, max_refinements: int = 8) -> L1NormResult:
    """L1 (induced L_inf) norm of a stable LTI system.

    ``sys`` is a ``control`` LTI object or an ``(A, B, C, D)`` tuple. Each channel's integral
    is cut where its tail bound falls below ``rtol`` of it, or below ``atol`` if larger (0 by
    default: relative accuracy at any scale; a floor of 1e-14 had cut a gain of 1e-13 at 2 %
    short). Raises
    :class:`~l1hsv.errors.DesignError` (field ``sys``) if A is not Hurwitz, or if it is too
    stiff for the integration (more than :data:`MAX_L1_STEPS` steps on the first level).
    """
    rtol = number(rtol, "rtol", 0.0, strict=True)
    atol = number(atol, "atol", 0.0)
    if isinstance(max_refinements, bool) or not isinstance(max_refinements, int | np.integer) \
            or max_refinements < 1:
        raise DesignError("max_refinements", f"must be a whole number >= 1 (the estimate compares "
                                             f"two levels), got {max_refinements!r}")
    a, b, c, d = _as_abcd(sys)
    n = a.shape[0]
    if n == 0:
        rows = np.abs(d).sum(axis=1)
        return L1NormResult(float(rows.max()), tuple(map(float, rows)), 0.0, 0.0, 0)
    eig = np.linalg.eigvals(a)
    if np.any(eig.real >= 0.0):
        raise DesignError("sys", f"L1 norm needs a stable system; eigenvalues {np.round(eig, 6)}")
    # the norm is the same in any state basis, the step budget (through the Lyapunov bound) is
    # not: balanced first (a third-order filter's canonical form had lambda_max(P) = 4e8 and
    # was refused as too stiff; balanced, 0.93)
    a, (scale, _) = scipy.linalg.matrix_balance(a, permute=False, separate=True)
    b, c = b / scale[:, None], c * scale[None, :]
    p_lyap = scipy.linalg.solve_continuous_lyapunov(a.T, -np.eye(n))
    p_lyap = 0.5 * (p_lyap + p_lyap.T)
    lam = np.linalg.eigvalsh(p_lyap)
    a_inv = np.linalg.inv(a)
    h = 0.5 / np.abs(eig).max()
    wmax = np.abs(eig.imag).max()
    if wmax > 0:
        h = min(h, np.pi / (8.0 * wmax))
    slow = np.abs(eig.real).min()

    def level_steps(h):
        """The steps of ``h`` (set by the fastest mode) the integral runs: by the decay of its
        Lyapunov bound, and until the slowest mode has died out."""
        return 2.0 * lam[-1] * (40.0 + np.log(1.0 + 1.0 / rtol)) / h, 60.0 / (slow * h)

    # the first level's, refused when too many (a stiff system: compiled, uninterruptible work
    # of hours, or an integer overflow), before any is done
    steps0 = max(level_steps(h))
    if not steps0 <= MAX_L1_STEPS:
        raise DesignError("sys", f"too stiff for the L1-norm integration: eigenvalues from "
                                 f"{slow:.3g} to {np.abs(eig).max():.3g} 1/s in magnitude need "
                                 f"{steps0:.3g} steps of {h:.3g} s, more than {MAX_L1_STEPS:.0e}")
    prev = None
    err = np.inf
    for level in range(max_refinements + 1):
        by_bound, by_decay = level_steps(h)
        max_steps = max(int(np.ceil(by_bound)) + 64, int(np.ceil(by_decay)))
        e_h = scipy.linalg.expm(a * h)
        ladder = np.array([scipy.linalg.expm(a * h / 2.0**j) for j in range(1, _BISECT_LEVELS)])
        vals = np.zeros((c.shape[0], b.shape[1]))
        for i in range(c.shape[0]):
            ci = np.ascontiguousarray(c[i])
            aic = np.ascontiguousarray(ci @ a_inv)
            for j in range(b.shape[1]):
                tot, _tail, _steps, _ok = _l1_channel(
                    e_h, ladder, aic, ci, np.ascontiguousarray(b[:, j]), p_lyap, lam[0], lam[-1],
                    rtol * 0.1, atol, max_steps,
                )
                vals[i, j] = tot
        rows = (vals + np.abs(d)).sum(axis=1)
        if prev is not None:
            err = float(np.abs(rows - prev).max())
            if err <= rtol * max(rows.max(), atol):
                return L1NormResult(float(rows.max()), tuple(map(float, rows)), err, h, level)
        prev = rows
        h *= 0.5
    raise DesignError("sys", f"L1 norm did not converge to rtol={rtol} (last change {err:.3g})")


# --------------------------------------------------------------------------- design checks
_number = number


def _design(design) -> L1Design:
    """``design`` if it is an :class:`L1Design`, else :class:`DesignError` (None had raised an
    AttributeError from inside)."""
    if not isinstance(design, L1Design):
        raise DesignError("design", f"must be an L1Design, got {type(design).__name__}")
    return design


def _omega(design: L1Design, omega) -> float:
    """An input gain at which C(s), and so G(s), is stable (it was refused as an unstable
    ``sys``, an argument the caller never gave)."""
    w = input_gain(omega)
    if np.any(np.linalg.eigvals(design.C_ss(w)[0]).real >= 0.0):
        raise DesignError("omega", f"C(s) = k w D/(1 + k w D) is not stable at w = {w:g} (the "
                                   f"design's set is omega_bounds {design.omega_bounds})")
    return w


@dataclass(frozen=True)
class StabilityCondition:
    """The L1 condition ||G||_L1 L < 1 (L = theta bound in the L1 sense)."""

    G_l1_norm: float
    theta_bound_used: float
    value: float
    satisfied: bool
    omega: float = 1.0

    def to_dict(self) -> dict:
        return asdict(self)


def stability_condition(design: L1Design, omega: float = 1.0) -> StabilityCondition:
    """lambda = ||G||_L1 L with G(s) = H(s)(1 - C(s)), C(s) for input gain ``omega`` (F = omega)."""
    omega = _omega(_design(design), omega)
    g = l1_norm(design.G_ss(omega)).value
    lb = design.theta_l1_bound
    lam = g * lb
    return StabilityCondition(g, lb, lam, lam < 1.0, omega)


#: Points of the input-gain set [omega_l, omega_h] the L1 condition is checked on (its ends and
#: the nominal 1 among them): lambda(omega) is smooth in omega, and on the paper's designs the
#: worst point of this grid is an end of the set.
OMEGA_POINTS = 17


def omega_conditions(design: L1Design, points: int = OMEGA_POINTS) -> list[StabilityCondition]:
    """:func:`stability_condition` at ``points`` input gains spread evenly over the design's
    ``omega_bounds`` (its ends included), and at omega = 1 if it lies inside. ``points`` is a
    whole number >= 2 (the set's two ends at least; 0 had given omega = 1 alone, outside any
    set that excludes it)."""
    lo, hi = _design(design).omega_bounds
    if isinstance(points, bool) or not isinstance(points, int | np.integer) or points < 2:
        raise DesignError("points", f"must be a whole number >= 2 (the set's ends at least), "
                                    f"got {points!r}")
    grid = np.linspace(lo, hi, points)
    if lo < 1.0 < hi:
        grid = np.unique(np.append(grid, 1.0))
    return [stability_condition(design, float(w)) for w in grid]


def _state(value, name: str, n: int) -> np.ndarray:
    """``n`` finite real numbers (a vector of the design's size), or :class:`DesignError`."""
    return finite_vector(value, name, n, " (the design's state size)")


def r0_linf(design: L1Design, x0) -> float:
    """||r_0||_L_inf = sup_t ||e^{A_m t} x0||_inf, sampled finely (exact propagation)."""
    x0 = _state(x0, "x0", _design(design).n)
    if not np.any(x0):
        return 0.0
    eig = np.linalg.eigvals(design.Am)
    h = 0.05 / np.abs(eig).max()
    t_end = 40.0 / np.abs(eig.real).min()
    steps = int(min(2_000_000, np.ceil(t_end / h)))
    e_h = scipy.linalg.expm(design.Am * h)
    return float(_sup_inf_norm(e_h, x0, steps))


@njit
def _sup_inf_norm(e_h, x0, steps):
    x = x0.copy()
    best = np.abs(x).max()
    for _ in range(steps):
        x = e_h @ x
        m = np.abs(x).max()
        if m > best:
            best = m
    return best


@dataclass(frozen=True)
class PerformanceBounds:
    """rho_r, rho_ur, rho_u of (7) and the sigma bound required below it."""

    L2: float
    r_max: float
    r0_linf: float
    G_l1_norm: float
    HCkg_l1_norm: float
    filter_l1_norm: float
    rho_r: float
    rho_ur: float
    rho_u: float
    gamma_margin: float
    sigma_bound_required: float
    sigma_bound_ok: bool

    def to_dict(self) -> dict:
        return asdict(self)


def performance_bounds(design: L1Design, L2: float, r_max: float, x0=None,
                       gamma_margin: float = 0.1, F=None) -> PerformanceBounds:
    """Bounds of (7), with F(s) = 1 unless given (``F`` as control LTI or static gain). ``F``
    enters the filter's norm ``||k D/(1 + k D F)||_L1`` and the sigma requirement; the L1
    condition, ``G`` and ``H C k_g`` are taken at F = 1 (for a static input gain omega, see
    :func:`stability_condition` with ``omega``).

    rho_r  = (||G||_L1 L2 + ||H C k_g||_L1 ||r||_Linf + ||r0||_Linf) / (1 - ||G||_L1 L1)
    rho_ur = ||k D/(1 + k D F)||_L1 (L1 rho_r + L2 + |k_g| ||r||_Linf)
    rho_u  = rho_ur + gamma,  sigma_b > L2 + ||F - (omega_l + omega_h)/2||_L1 rho_u
    (|k_g| is used: the paper writes k_g, which is negative for the pitch loop.)
    """
    _design(design)
    L2, r_max = _number(L2, "L2", 0.0), _number(r_max, "r_max", 0.0)
    gamma_margin = _number(gamma_margin, "gamma_margin", 0.0, strict=True)
    if isinstance(F, bool) or (F is not None and not isinstance(F, int | float | np.number)
                               and not hasattr(F, "ninputs")):
        raise DesignError("F", f"must be None, a static gain or a control LTI system, got "
                               f"{F!r:.60}")
    if F is not None and hasattr(F, "ninputs"):
        if (F.ninputs, F.noutputs) != (1, 1):
            raise DesignError("F", f"must be one input gain (1 input, 1 output), got a system "
                                   f"of {F.ninputs} input(s) and {F.noutputs} output(s)")
        continuous(F, "F")
    x0 = np.zeros(design.n) if x0 is None else _state(x0, "x0", design.n)
    cond = stability_condition(design)
    if not cond.satisfied:
        raise DesignError("theta_bound", f"L1 condition fails (lambda = {cond.value:.4g} >= 1)")
    if F is not None and not hasattr(F, "ninputs"):                      # a static gain
        import control

        F = control.tf([_number(F, "F")], [1.0])
    r0 = r0_linf(design, x0)
    hck = l1_norm(design.HCkg_ss()).value
    rho_r = (cond.G_l1_norm * L2 + hck * r_max + r0) / (1.0 - cond.value)
    # k D/(1 + k D F) with F = 1 is C(s)
    filt = l1_norm(design.C_ss()).value if F is None else _kdf_norm(design, F)
    # the L1 of (4): the bound on |theta^T x| / ||x||_inf (sqrt(n) theta_bound for a vector theta)
    rho_ur = filt * (design.theta_l1_bound * rho_r + L2 + abs(design.k_g) * r_max)
    rho_u = rho_ur + gamma_margin
    wc = 0.5 * sum(design.omega_bounds)
    if F is None:
        f_dev = abs(1.0 - wc)
    else:
        import control

        try:
            f_dev = l1_norm(control.ss(F) - wc).value
        except DesignError as exc:
            raise DesignError("F", f"||F - (omega_l + omega_h)/2||_L1: {exc.message}") from None
    req = L2 + f_dev * rho_u
    return PerformanceBounds(L2, r_max, r0, cond.G_l1_norm, hck, filt, rho_r, rho_ur, rho_u,
                             gamma_margin, req, design.sigma_bound > req)


def _kdf_norm(design: L1Design, F) -> float:
    """||k D/(1 + k D F)||_L1; its errors name ``F`` (they named ``sys``, an argument the
    caller never gave)."""
    import control

    d = control.tf(list(design.D.num), list(design.D.den))
    try:
        return l1_norm(control.feedback(design.k * d, control.ss(F))).value
    except DesignError as exc:
        raise DesignError("F", f"k D/(1 + k D F) with this F: {exc.message}") from None
    except ValueError as exc:                       # control: e.g. an improper F
        raise DesignError("F", f"k D/(1 + k D F) cannot be formed with this F ({exc})") from None


# ------------------------------------------------------------------------ delay margin
def loop_transfer(design: L1Design, theta=None, omega: float = 1.0):
    """Open loop of the L1 reference system broken at the plant input (numerator, denominator).

    With the uncertainty theta^T x (theta constant, sigma = 0) and input gain omega, the reference
    controller u = -k D(s)(omega u_p + theta^T x - k_g r) sees, in the fast-adaptation limit, the
    input u_p that actually reaches the plant; breaking the loop at u_p gives

        L(s) = k omega D(s) / (1 - theta^T H(s))
             = C(s)/(1 - C(s)) (1 + theta^T (sI - A_m - b theta^T)^-1 b)

    and the nominal loop (theta = 0) is L(s) = k omega D(s). For the paper's ||x||_inf regressor,
    theta ||x||_inf equals +-theta x_j wherever component j dominates, so vertices theta = +-L1 e_j
    are the linear cases.
    """
    import control

    _design(design)
    theta = np.zeros(design.n) if theta is None else _state(theta, "theta", design.n)
    omega = input_gain(omega)
    nd = np.asarray(design.D.num)
    dd = np.asarray(design.D.den)
    if np.any(theta):
        th = control.tf(control.ss(design.Am, design.b[:, None], theta[None, :], 0.0))
        nh = np.ravel(th.num[0][0])
        dh = np.ravel(th.den[0][0])
        num = design.k * omega * np.polymul(nd, dh)
        den = np.polymul(dd, np.polysub(dh, nh))
    else:
        num = design.k * omega * nd
        den = dd
    return np.trim_zeros(np.atleast_1d(num), "f"), np.trim_zeros(np.atleast_1d(den), "f")


@dataclass(frozen=True)
class DelayMargin:
    """Time-delay margin of a loop L(s): min over gain crossovers of PM_i / w_i (inf if none)."""

    time_delay_margin_s: float
    crossover_rad_s: tuple[float, ...]
    phase_margin_deg: tuple[float, ...]
    closed_loop_stable: bool
    theta: tuple[float, ...] = field(default=())

    def to_dict(self) -> dict:
        return asdict(self)


def delay_margin_tf(num, den) -> DelayMargin:
    """Delay margin of the negative-feedback loop with open loop num/den (proper, coefficients
    highest power first).

    Crossovers are the positive real roots w of |N(jw)|^2 = |M(jw)|^2 (exact polynomial roots);
    tau_i = ((arg L(j w_i) + pi) mod 2 pi) / w_i. A loop unstable at zero delay has margin 0, and
    so has a loop with |L(inf)| >= 1 (its high-frequency gain makes any delay destabilising).
    """
    import control

    for v, name in ((num, "num"), (den, "den")):
        if np.ndim(v) > 1:                   # a 2-D array raised a TypeError from inside
            raise DesignError(name, f"must be one polynomial's coefficients (1-D), got "
                                    f"{np.ndim(v)}-D")
    num, den = (np.trim_zeros(finite_vector(v, name, what=" (polynomial coefficients, highest "
                                                          "power first)"), "f")
                for v, name in ((num, "num"), (den, "den")))
    if den.size == 0:
        raise DesignError("den", "the denominator is identically zero")
    if num.size > den.size:
        raise DesignError("num", f"the loop must be proper: numerator degree {num.size - 1} > "
                                 f"denominator degree {den.size - 1}")
    if num.size == 0:     # no loop: a delay changes nothing; stable if den's roots are
        stable = bool(np.all(np.roots(den).real < 0.0))       # (a pole at +1 read stable)
        return DelayMargin(float("inf") if stable else 0.0, (), (), stable)
    cl = control.feedback(control.tf(num, den), 1)
    poles = np.atleast_1d(cl.poles())
    stable = bool(np.all(poles.real < 0.0))
    if num.size == den.size and abs(num[0] / den[0]) >= 1.0:
        # |L(inf)| >= 1: with any delay tau > 0, 1 + L(s) e^(-s tau) has roots of arbitrarily
        # large real part near infinity (a static gain 2: Re s = ln 2 / tau), so no delay is
        # tolerated (it read inf: no crossover)
        return DelayMargin(0.0, (), (), stable)

    def mirror(pc):
        k = np.arange(pc.size - 1, -1, -1)
        return pc * (-1.0) ** k

    poly = np.polysub(np.polymul(num, mirror(num)), np.polymul(den, mirror(den)))
    roots = np.roots(np.trim_zeros(poly, "f")) if np.any(poly) else np.array([])
    ws = []
    for s in roots:
        w = s.imag
        if w > 0 and abs(s.real) <= 1e-7 * max(1.0, abs(s)):
            ws.append(float(w))
    ws = sorted({float(w) for w in np.round(ws, 12)})
    taus, pms = [], []
    for w in ws:
        val = np.polyval(num, 1j * w) / np.polyval(den, 1j * w)
        pm = (np.angle(val) + np.pi) % (2 * np.pi)
        pms.append(float(np.degrees(pm)))
        taus.append(pm / w)
    if not stable:
        tdm = 0.0
    else:
        tdm = float(min(taus)) if taus else float("inf")
    return DelayMargin(tdm, tuple(ws), tuple(pms), stable)


def time_delay_margin(design: L1Design, theta=None, omega: float = 1.0) -> DelayMargin:
    """Time-delay margin of the L1 reference system's loop :func:`loop_transfer`."""
    num, den = loop_transfer(design, theta, omega)
    theta = None if theta is None else _state(theta, "theta", design.n)
    res = delay_margin_tf(num, den)
    th = () if theta is None else tuple(float(v) for v in np.ravel(theta))
    return DelayMargin(res.time_delay_margin_s, res.crossover_rad_s, res.phase_margin_deg,
                       res.closed_loop_stable, th)


# ------------------------------------------------------------------------- design check
@dataclass(frozen=True)
class DesignCheck:
    """Every check of one loop, labelled; :meth:`to_dict` is JSON-ready."""

    name: str
    Am: list
    b: list
    c: list
    P: list
    lyapunov_residual: float
    k_g: float
    C0: float
    G_l1_norm: float
    lambda_condition: dict
    theta_bound_admissible: float
    time_delay_margin_s: float
    time_delay_margin_worst_s: float
    delay_margin_detail: dict
    bounds: dict | None
    warnings: list[str]

    def to_dict(self) -> dict:
        """The fields as plain Python values, numbers as floats (an unbounded margin is
        ``inf``, as in every other result's ``to_dict``; the command line's ``--json`` writes
        it as null, strict JSON; it was the string "inf" here alone)."""
        return asdict(self)


def design_check(design: L1Design, L2: float | None = None, r_max: float | None = None,
                 x0=None, gamma_margin: float = 0.1) -> DesignCheck:
    """Run every design check; bounds of (7) only when ``L2`` and ``r_max`` are given (with
    ``x0`` and ``gamma_margin``), and the L1 condition holds.

    The delay margin is given nominal (theta = 0) and, as ``time_delay_margin_worst_s``, the
    least over the points theta = +-L1 e_j: for the paper's ||x||_inf regressor these are the
    linear cases of its uncertainty (see :func:`loop_transfer`); for ``regressor="state"``
    (the ball ||theta||_2 <= L1) they are samples of the ball's surface, and a point between
    them can give a slightly smaller margin (measured: 1 % on a 3-state plant)."""
    _design(design)
    if (L2 is None) != (r_max is None):
        raise DesignError("r_max" if r_max is None else "L2", "the bounds of (7) need both L2 "
                                                             "and r_max (or neither)")
    if L2 is None and x0 is not None:
        raise DesignError("x0", "enters only the bounds of (7): give L2 and r_max too")
    _number(gamma_margin, "gamma_margin", 0.0, strict=True)
    warnings: list[str] = []
    c0 = design.C0()
    if abs(c0 - 1.0) > 1e-9:
        warnings.append(
            f"C(0) = {c0:.6g} != 1: D(s) has no integrator, against Section III's requirement "
            "C(0) = 1; the reference system has a steady-state error to constant inputs"
        )
    # the nominal value, at omega = 1 (the paper's F(s) = 1), reported for reference
    cond = stability_condition(design)
    lo, hi = design.omega_bounds
    if not cond.satisfied and lo <= 1.0 <= hi:
        warnings.append(f"L1 condition fails: ||G||_L1 * L = {cond.value:.4g} >= 1")
    # the condition must hold for every input gain of the set [omega_l, omega_h] (omega = 1
    # among them when it lies inside), not at the nominal one alone (a design failing at
    # omega_l had passed --strict), and only there (a set excluding 1 had been judged at 1 too)
    over = omega_conditions(design)
    worst_w = max(over, key=lambda c: c.value)
    holds = all(c.satisfied for c in over)
    if not worst_w.satisfied:
        warnings.append(f"L1 condition fails at omega = {worst_w.omega:.4g} (the worst of "
                        f"{len(over)} points of omega_bounds {design.omega_bounds}): lambda = "
                        f"{worst_w.value:.4g}")
    lam_max = worst_w.value
    nominal = time_delay_margin(design)
    worst = nominal
    vertices = []
    for j in range(design.n):
        for sgn in (1.0, -1.0):
            th = np.zeros(design.n)
            th[j] = sgn * design.theta_bound
            dm = time_delay_margin(design, th)
            vertices.append(dm.to_dict())
            if dm.time_delay_margin_s < worst.time_delay_margin_s:
                worst = dm
    if not nominal.closed_loop_stable:
        warnings.append("nominal reference-system loop is unstable at zero delay")
    if worst.time_delay_margin_s == 0.0:
        warnings.append("reference-system loop unstable at zero delay for a theta vertex")
    bounds = None
    if L2 is not None and not holds:
        warnings.append("bounds of (7) not computed: they hold only under the L1 condition")
    if L2 is not None and holds and not lo <= 1.0 <= hi:
        warnings.append(f"bounds of (7) not computed: they are taken at F = 1, outside "
                        f"omega_bounds {design.omega_bounds}")
    elif L2 is not None and holds:
        pb = performance_bounds(design, L2, r_max, x0, gamma_margin)
        bounds = pb.to_dict()
        if not pb.sigma_bound_ok:
            warnings.append(
                f"sigma_bound {design.sigma_bound:.4g} <= required {pb.sigma_bound_required:.4g}"
            )
    return DesignCheck(
        name=design.name,
        Am=design.Am.tolist(),
        b=design.b.tolist(),
        c=design.c.tolist(),
        P=design.P.tolist(),
        lyapunov_residual=design.lyapunov_residual,
        k_g=design.k_g,
        C0=c0,
        G_l1_norm=cond.G_l1_norm,
        lambda_condition={"value": cond.value, "theta_bound_L1": cond.theta_bound_used,
                          "satisfied": holds, "value_worst": worst_w.value,
                          "omega_worst": worst_w.omega, "omega_points": len(over)},
        # the largest theta bound for which the condition holds over the whole set
        theta_bound_admissible=design.theta_bound / lam_max,
        time_delay_margin_s=nominal.time_delay_margin_s,
        time_delay_margin_worst_s=worst.time_delay_margin_s,
        delay_margin_detail={
            "loop": "L(s) = k D(s) / (1 - theta^T H(s)), broken at the plant input",
            "nominal": nominal.to_dict(),
            "theta_vertices": vertices,
        },
        bounds=bounds,
        warnings=warnings,
    )


@njit
def _lti_zoh_run(ad, bd, c, d, u):
    """y[k] of x[k+1] = ad x[k] + bd u[k], y = c x + d u, from x = 0 (one input, one output)."""
    n = ad.shape[0]
    x = np.zeros(n)
    xn = np.zeros(n)
    y = np.empty(u.size)
    for k in range(u.size):
        acc = d * u[k]
        for i in range(n):
            acc += c[i] * x[i]
        y[k] = acc
        for i in range(n):
            s = bd[i] * u[k]
            for j in range(n):
                s += ad[i, j] * x[j]
            xn[i] = s
        for i in range(n):
            x[i] = xn[i]
    return y


def reference_response(design: L1Design, r: np.ndarray, dt: float,
                       omega: float = 1.0) -> np.ndarray:
    """The design's L1 reference system answering the reference ``r`` (samples every ``dt``,
    from rest): the ideal closed loop x(s) = H(s) C(s) k_g r(s) (the uncertainty cancelled, the
    promise of the L1 architecture), its output c^T x at the samples; the reference held over
    each sample interval (zero-order hold, exact for the discretised system)."""
    omega = _omega(_design(design), omega)      # C(s) unstable at omega had given garbage
    r = np.ascontiguousarray(real_array(r, "r", "a finite 1-D array of samples"))
    if r.ndim != 1 or not np.all(np.isfinite(r)):
        raise DesignError("r", "must be a finite 1-D array of samples")
    dt = _number(dt, "dt", 0.0, strict=True)
    a, b, c, d = design.HCkg_ss(omega)
    n = a.shape[0]
    m = np.zeros((n + 1, n + 1))
    m[:n, :n] = a
    m[:n, n] = b[:, 0]
    e = scipy.linalg.expm(m * dt)
    cy = design.c @ c                   # the regulated output y = c^T x of the n states
    dy = float(design.c @ d[:, 0])
    return _lti_zoh_run(np.ascontiguousarray(e[:n, :n]), np.ascontiguousarray(e[:n, n]),
                        np.ascontiguousarray(cy, dtype=float), dy, r)
