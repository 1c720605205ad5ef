"""SymPy derivation of the equations of motion from the paper's Section II.

The derivation follows the paper step by step:

1. position vectors of the mid-fuselage centre of mass ``r_m``, of a beam point ``r_p(x)`` and of
   the elevator's centre of mass ``r_t`` in the inertial frame (``e1`` horizontal, ``e2`` up;
   body axes ``b1`` aft along the undeformed beam, ``b2`` down);
2. kinetic energy ``K = 1/2 I0 th'^2 + 1/2 m0 |r_m'|^2 + 1/2 It (de' + th')^2 + 1/2 mt |r_t'|^2
   + 1/2 int sigma |r_p'|^2 dx``, strain energy ``Pi = 1/2 EI int w_xx^2 dx`` and the potential of
   gravity acting on the mid-fuselage and the beam (the elevator's weight is neglected, as in the
   paper);
3. virtual work of aerodynamic forces and moment at the mid-fuselage centre of mass, thrust along
   the body axis, the actuator moment ``M_a d(de) - M_a d(w_x(l))`` and the damping
   ``-int c w_t dw dx``;
4. Lagrange's equations for ``(X, Y, theta, delta_e, xi_1..n)``, then the transformation
   ``X' = V cos(gamma)``, ``Y' = V sin(gamma)`` into the paper's wind-body form
   ``H(x) q' + f(x) = 0``.

The beam integrals are not evaluated symbolically: the integrand is a polynomial in ``x`` and the
shape functions ``phi_i(x)``, and each monomial is replaced by its named integral (``l``, ``l^2/2``,
``b1_i``, ``b2_i``, ``K1_ij``; ``K3_ij`` for the strain energy). That keeps the derivation exact for
any number of modes.

``tests/test_derivation.py`` evaluates this derivation and the compiled vector-form kernel
(:mod:`l1hsv.vehicle.kernel`) at random states and parameters and proves them equal, and
:func:`compare_with_paper` lists where the paper's printed ``H(x)`` differs from the derivation.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import sympy as sp


@dataclass(frozen=True)
class Derivation:
    """Result of :func:`derive`: symbols and the equations ``M(z) z'' = F(z, z', u)``."""

    n: int
    t: sp.Symbol
    coords: tuple           # X, Y, theta, delta, xi_1..n (functions of t)
    params: dict            # name -> symbol
    b1: tuple
    b2: tuple
    K1: sp.Matrix
    K3: sp.Matrix
    phi_tip: tuple
    dphi_tip: tuple
    aero: tuple             # L, D, M symbols (forces evaluated outside)
    inputs: tuple           # T, M_a
    kinetic: sp.Expr
    potential: sp.Expr
    mass_matrix: sp.Matrix  # M(z) of the generalised accelerations
    forcing: sp.Matrix      # F = Q - (velocity terms) - dPotential/dz


def _beam_integral(expr, x, phis, l, b1, b2, K1):
    """Integrate over [0, l] a polynomial in ``x`` and the shape functions ``phis``."""
    poly = sp.Poly(sp.expand(expr), x, *phis)
    total = sp.Integer(0)
    for monom, coeff in poly.terms():
        px, pp = monom[0], monom[1:]
        order = sum(pp)
        if order == 0:
            total += coeff * l ** (px + 1) / (px + 1)
        elif order == 1:
            i = pp.index(1)
            if px == 0:
                total += coeff * b1[i]
            elif px == 1:
                total += coeff * b2[i]
            else:
                raise ValueError("beam integrand of degree > 1 in x times phi")
        elif order == 2 and px == 0:
            idx = [i for i, e in enumerate(pp) for _ in range(e)]
            total += coeff * K1[idx[0], idx[1]]
        else:
            raise ValueError(f"unexpected beam monomial {monom}")
    return total


@lru_cache(maxsize=8)
def derive(n: int = 1) -> Derivation:
    """Derive the equations of motion for ``n`` cantilever modes (cached)."""
    t = sp.Symbol("t")
    x = sp.Symbol("x")
    names = "m0 I0 sigma l a EI c mt It d g".split()
    P = {k: sp.Symbol(k, real=True) for k in names}
    m0, I0, sig, l, a, EI, c, mt, It, d, g = (P[k] for k in names)
    b1 = tuple(sp.Symbol(f"b1_{i}") for i in range(n))
    b2 = tuple(sp.Symbol(f"b2_{i}") for i in range(n))
    phl = tuple(sp.Symbol(f"phil_{i}") for i in range(n))
    dphl = tuple(sp.Symbol(f"dphil_{i}") for i in range(n))
    K1 = sp.Matrix(n, n, lambda i, j: sp.Symbol(f"K1_{min(i, j)}{max(i, j)}"))
    K3 = sp.Matrix(n, n, lambda i, j: sp.Symbol(f"K3_{min(i, j)}{max(i, j)}"))
    Lf, Df, Mf = sp.symbols("L D M_aero")
    T, Ma = sp.symbols("T M_a")

    X, Y, th, de = (sp.Function(s)(t) for s in ("X", "Y", "theta", "delta"))
    xi = [sp.Function(f"xi_{i}")(t) for i in range(n)]
    coords = (X, Y, th, de, *xi)

    e1 = sp.Matrix([1, 0])
    e2 = sp.Matrix([0, 1])
    nose = sp.Matrix([sp.cos(th), sp.sin(th)])
    bb1 = -nose                                    # aft along the undeformed beam
    bb2 = sp.Matrix([sp.sin(th), -sp.cos(th)])     # down, perpendicular to b1
    phis = [sp.Symbol(f"phi_{i}") for i in range(n)]   # phi_i(x) as placeholders
    w = sum(p * q for p, q in zip(phis, xi, strict=True))
    wl = sum(p * q for p, q in zip(phl, xi, strict=True))

    R = X * e1 + Y * e2
    r_p = R + (a + x) * bb1 + w * bb2
    r_t = R + (a + l + d * sp.cos(de)) * bb1 + (d * sp.sin(de) + wl) * bb2

    def vel(r):
        return r.diff(t)

    def sq(v):
        return (v.T * v)[0, 0]

    # The shape functions do not depend on t, so differentiating r_p with phis as symbols is exact.
    K = (sp.Rational(1, 2) * I0 * th.diff(t) ** 2 + sp.Rational(1, 2) * m0 * sq(vel(R))
         + sp.Rational(1, 2) * It * (de.diff(t) + th.diff(t)) ** 2
         + sp.Rational(1, 2) * mt * sq(vel(r_t)))
    K += sp.Rational(1, 2) * sig * _beam_integral(sq(vel(r_p)), x, phis, l, b1, b2, K1)
    xi_v = sp.Matrix(xi)
    strain = sp.Rational(1, 2) * EI * (xi_v.T * K3 * xi_v)[0, 0]
    grav = m0 * g * Y + sig * g * _beam_integral((r_p.T * e2)[0, 0], x, phis, l, b1, b2, K1)
    Pi = strain + grav

    # Virtual work of the non-conservative forces: Q_k = sum F . d r / d q_k.
    alpha = th - sp.atan2(Y.diff(t), X.diff(t))
    F1 = Df * sp.cos(alpha) - Lf * sp.sin(alpha)
    F2 = -Lf * sp.cos(alpha) - Df * sp.sin(alpha)
    F_aero = F1 * bb1 + F2 * bb2
    F_thrust = T * nose
    dxi = sp.Matrix([q.diff(t) for q in xi])
    Qnc = []
    for qk in coords:
        Qk = ((F_aero + F_thrust).T * R.diff(qk))[0, 0]
        if qk is th:
            Qk += Mf
        if qk is de:
            Qk += Ma
        if qk in xi:
            i = xi.index(qk)
            Qk += -Ma * dphl[i] - c * (K1[i, :] * dxi)[0, 0]
        Qnc.append(Qk)

    qdd = [q.diff(t, 2) for q in coords]
    Lag = K - Pi
    eqs = []
    for qk, Qk in zip(coords, Qnc, strict=True):
        qd = qk.diff(t)
        eqs.append(sp.expand(Lag.diff(qd).diff(t) - Lag.diff(qk) - Qk))
    Mmat = sp.Matrix([[sp.expand(e.coeff(a_)) for a_ in qdd] for e in eqs])
    rest = sp.Matrix([sp.expand(e - sum(Mmat[i, j] * qdd[j] for j in range(len(qdd))))
                      for i, e in enumerate(eqs)])
    return Derivation(n=n, t=t, coords=coords, params=P, b1=b1, b2=b2, K1=K1, K3=K3,
                      phi_tip=phl, dphi_tip=dphl, aero=(Lf, Df, Mf), inputs=(T, Ma),
                      kinetic=K, potential=Pi, mass_matrix=Mmat, forcing=-rest)


def _plain_symbols(der: Derivation):
    """Replace X(t), X'(t), ... by plain symbols; returns (subs list, symbols)."""
    t = der.t
    pos = sp.symbols(f"X Y theta delta xi0:{der.n}")
    vel = sp.symbols(f"Xd Yd thetad deltad xid0:{der.n}")
    subs = []
    for q, v in zip(der.coords, vel, strict=True):
        subs.append((q.diff(t), v))
    for q, p in zip(der.coords, pos, strict=True):
        subs.append((q, p))
    return subs, pos, vel


def numeric_model(n: int = 1):
    """A NumPy function ``f(q, qd, u, aero, par) -> qdd`` from the derivation (for tests).

    ``q``, ``qd``: generalised coordinates and rates ``(X, Y, theta, delta, xi...)``;
    ``aero`` = (L, D, M); ``par``: dict of the named parameters and mode integrals.
    """
    import numpy as np

    der = derive(n)
    subs, pos, vel = _plain_symbols(der)
    Mm = der.mass_matrix.subs(subs)
    Fm = der.forcing.subs(subs)
    par_syms = (list(der.params.values()) + list(der.b1) + list(der.b2) + list(der.phi_tip)
                + list(der.dphi_tip) + sorted(der.K1.free_symbols, key=str)
                + sorted(der.K3.free_symbols, key=str))
    args = [*pos, *vel, *der.inputs, *der.aero, *par_syms]
    fM = sp.lambdify(args, Mm, "numpy")
    fF = sp.lambdify(args, Fm, "numpy")

    def qdd(q, qd, u, aero, par):
        vals = [*q, *qd, *u, *aero]
        for s in par_syms:
            vals.append(par[str(s)])
        Mv = np.array(fM(*vals), dtype=float)
        Fv = np.array(fF(*vals), dtype=float).ravel()
        return np.linalg.solve(Mv, Fv)

    return qdd


def wind_form(n: int = 1):
    """The derivation in the paper's wind-body form ``H q' + f = 0``.

    Returns ``(H, f, symbols)`` with the rows ``[V, gamma, theta, delta_e, xi]`` (the translational
    Lagrange equations resolved along and normal to the velocity) and the columns
    ``[V', gamma', theta'', delta_e'', xi'']``. The sign follows the paper: ``H = -M``.
    """
    der = derive(n)
    subs, pos, vel = _plain_symbols(der)
    V, gam = sp.symbols("V gamma", real=True)
    Mm = der.mass_matrix.subs(subs)
    cg, sg = sp.cos(gam), sp.sin(gam)
    rot = sp.Matrix([[cg, sg], [-sg, cg]])
    N = 4 + n
    # rows: resolve X, Y rows along the wind axes
    Tr = sp.eye(N)
    Tr[0:2, 0:2] = rot
    # columns: [X'', Y''] = [cos g, -V sin g; sin g, V cos g] [V', gamma']
    Tc = sp.eye(N)
    Tc[0:2, 0:2] = sp.Matrix([[cg, -V * sg], [sg, V * cg]])
    H = -(Tr * Mm * Tc)
    H = H.subs({vel[0]: V * cg, vel[1]: V * sg})
    H = H.applyfunc(lambda e: sp.simplify(sp.expand_trig(e)))
    return H, (V, gam, pos, vel, der)


def paper_H(n: int = 1):
    """The paper's printed ``H(x)`` (eq. (2), appendix terms a1..a7, b1..b5), one mode.

    Transcribed as printed, with ``alpha = theta - gamma``; its misprints are kept so that
    :func:`compare_with_paper` can show them.
    """
    if n != 1:
        raise ValueError("the paper prints H(x) for one mode")
    H, (V, gam, pos, vel, der) = wind_form(1)
    P = der.params
    m0, I0, sig, l, a, mt, It, d = (P[k] for k in "m0 I0 sigma l a mt It d".split())
    th, de, xi = pos[2], pos[3], pos[4]
    b1, b2, phl, K1 = der.b1[0], der.b2[0], der.phi_tip[0], der.K1[0, 0]
    alpha = th - gam
    sa, ca = sp.sin(alpha), sp.cos(alpha)
    m = m0 + mt + sig * l
    wl = phl * xi
    am = sig * l**2 / 2 + mt * l + a * sig * l + a * mt
    a1 = -am * sa - (mt * wl + sig * xi * b1) * ca
    a2 = am * ca - (mt * wl + sig * xi * b1) * sa
    a3 = (a + l) * mt * d * sp.cos(de) + mt * d * wl * sp.sin(de)
    a5 = -sig / 3 * ((a + l) ** 3 - a**3) - mt * (l + a) ** 2 - d**2 * mt - I0 - It
    a6 = a5 - mt * wl**2 - 2 * a3 - xi * K1 * xi
    a7 = -It - d**2 * mt - a3
    b3 = -phl * mt * (a + l + d * sp.cos(de)) - a * b1 * sig
    b4 = phl * mt + b1 * sig
    b5 = -phl * mt * (a + l + d * sp.cos(de)) - sig * (a * b1 + b2) * sig
    K2 = phl * mt * phl
    Hp = sp.Matrix([
        [-m, 0, a1, -d * mt * sp.sin(alpha + de), -b4 * sa],
        [0, -m * V, a2, d * mt * sp.cos(de + alpha), b4 * ca],
        [a1, V * a2, a6, a7, b3],
        [-d * mt * sp.sin(alpha + de), d * mt * sp.cos(de + alpha) * V, a7, -It - d**2 * mt,
         -phl * d * mt * sp.cos(de)],
        [-b4 * sa, b4 * V * ca, b5, -phl * d * mt * sp.cos(de), -(sig * K1 + K2)],
    ])
    return Hp, H


def compare_with_paper():
    """Entry-by-entry comparison of the paper's H(x) with the derived one (one mode).

    Returns a list of ``(row, column, paper, derived, difference)`` strings; ``difference`` is
    ``"0"`` where they agree.
    """
    Hp, H = paper_H(1)
    rows = ["V", "gamma", "theta", "delta_e", "xi"]
    cols = ["V'", "gamma'", "theta''", "delta_e''", "xi''"]
    out = []
    for i in range(5):
        for j in range(5):
            diff = sp.simplify(sp.expand_trig(sp.expand(Hp[i, j] - H[i, j])))
            out.append((rows[i], cols[j], str(Hp[i, j]), str(H[i, j]), str(diff)))
    return out


def paper_forcing():
    """The paper's printed ``f1 + f2 + G u`` (eq. (2), one mode) beside the derivation's forcing.

    With ``H = -M`` the paper's ``H q' + f1 + f2 + G u = 0`` reads ``M q'' = f1 + f2 + G u``, the
    derivation's ``M q'' = F``. Returns ``(paper, derived, symbols)`` as lists over the rows
    ``[V, gamma, theta, delta_e, xi]`` (translational rows resolved along and normal to the
    velocity, ``X' = V cos(gamma)``, ``Y' = V sin(gamma)``).
    """
    der = derive(1)
    subs, pos, vel = _plain_symbols(der)
    V = sp.Symbol("V", positive=True)
    gam = sp.Symbol("gamma", real=True)
    X, Y, th, de, xi = pos
    Xd, Yd, thd, ded, xid = vel
    F = der.forcing.subs(subs).subs({Xd: V * sp.cos(gam), Yd: V * sp.sin(gam)})
    cg, sg = sp.cos(gam), sp.sin(gam)
    derived = [cg * F[0] + sg * F[1], -sg * F[0] + cg * F[1], F[2], F[3], F[4]]
    P = der.params
    m0, sig, l, a, mt, d, c, g, EI = (P[k] for k in "m0 sigma l a mt d c g EI".split())
    b1, phl, dphl, K1, K3 = der.b1[0], der.phi_tip[0], der.dphi_tip[0], der.K1[0, 0], \
        der.K3[0, 0]
    Lf, Df, Mf = der.aero
    T, Ma = der.inputs
    alpha = th - gam
    sa, ca = sp.sin(alpha), sp.cos(alpha)
    wl = phl * xi
    am = sig * l**2 / 2 + mt * l + a * sig * l + a * mt
    a1 = -am * sa - (mt * wl + sig * xi * b1) * ca
    a2 = am * ca - (mt * wl + sig * xi * b1) * sa
    a3 = (a + l) * mt * d * sp.cos(de) + mt * d * wl * sp.sin(de)
    a4 = (a + l) * mt * d * sp.sin(de) - mt * d * wl * sp.cos(de)
    c1 = -2 * mt * phl * xid - 2 * b1 * xid * sig
    c2 = -2 * phl * xid * mt * (d * sp.sin(de) + phl * xi) - 2 * xid * K1 * xi * sig
    f1 = [c1 * ca * thd - a2 * thd**2 - d * mt * sp.cos(de + alpha) * (ded + thd) ** 2,
          c1 * sa * thd + a1 * thd**2 - d * mt * sp.sin(de + alpha) * (ded + thd) ** 2,
          c2 * thd + a4 * ded**2 + 2 * a4 * thd * ded,
          -2 * d * mt * sp.sin(de) * phl * xid * thd + a4 * thd**2,
          a3 * thd**2 * xi + phl * d * mt * sp.sin(de) * (ded + thd) ** 2 - c * b1 * xid]
    f2 = [-Df - g * (m0 + l * sig) * sp.sin(gam), Lf - g * (m0 + l * sig) * sp.cos(gam),
          (a * g * l * sig + sig * g * l**2 / 2) * sp.cos(th) + sig * g * b1 * xi * sp.sin(th) + Mf,
          sp.Integer(0), sig * b1 * g * sp.cos(th) - EI * K3 * xi]
    Gu = [ca * T, sa * T, sp.Integer(0), Ma, -dphl * Ma]
    paper = [f1[i] + f2[i] + Gu[i] for i in range(5)]
    return paper, derived, {"V": V, "gamma": gam, "pos": pos, "vel": vel, "der": der}


def compare_forcing_with_paper():
    """Row by row ``derived - paper`` of the forcing (simplified; ``0`` where they agree)."""
    paper, derived, _ = paper_forcing()
    names = ["V", "gamma", "theta", "delta_e", "xi"]
    return {n: sp.simplify(sp.expand_trig(sp.expand(derived[i] - paper[i])))
            for i, n in enumerate(names)}
