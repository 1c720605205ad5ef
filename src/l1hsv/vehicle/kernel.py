"""Compiled equations of motion of the flexible vehicle (vector form for any number of modes).

State ``x`` (SI, angles in rad), the paper's Section II order::

    0 h        altitude [m]                 4 q        pitch rate [rad/s]
    1 V        speed [m/s]                  5 delta_e  elevator deflection [rad]
    2 gamma    flight-path angle [rad]      6 ddelta_e elevator rate [rad/s]
    3 theta    pitch angle [rad]            7 .. 7+n-1      xi_i   modal coordinates [m]
                                            7+n .. 7+2n-1   dxi_i  modal rates [m/s]

Input ``u = [T, M_a]``: thrust [N] along the body axis at the mid-fuselage centre of mass and the
actuator moment [N m] at the elevator hinge.

Formulation. Lagrange's equations (paper eq. (1)) for the generalised coordinates
``(X, Y, theta, delta_e, xi)`` are written as ``M(z) zdd + h(z, zd) = Q(z, zd, u)`` with the
translational rows resolved in the body frame ``{b1, b2}`` (``b1`` aft along the undeformed
beam, ``b2`` down): ``zdd = [R''.b1, R''.b2, theta'', delta_e'', xi'']``. The mass matrix and the
velocity terms are sums of ``m J^T J`` and ``m J^T a_bias`` over the mid-fuselage, the beam (its
integrals b1, b2, K1 of the mode shapes) and the elevator. The SymPy derivation in
:mod:`l1hsv.vehicle.derivation` builds the same equations from the kinetic energy, strain energy
and virtual work of Section II; ``tests/test_derivation.py`` proves the two equal for 1..3 modes.
Finally ``V' = R''.v``, ``V gamma' = R''.n`` with the wind axes ``v = (cos g, sin g)``,
``n = (-sin g, cos g)``.
"""

from __future__ import annotations

import numpy as np

from l1hsv._numba import kernel, njit
from l1hsv.errors import ParameterError
from l1hsv.vehicle.atmosphere import density_and_sound_speed, table_gravity
from l1hsv.vehicle.trig import sin_cos

# ---- state and input layout -------------------------------------------------------------------
H, V, GAMMA, THETA, Q, DE, DDE, XI0 = range(8)
N_RIGID = 7  # states before the modal coordinates
T_IN, MA_IN = 0, 1

# ---- packed parameter vector layout -----------------------------------------------------------
(P_M0, P_I0, P_SIGMA, P_L, P_A, P_EI, P_C, P_MT, P_IT, P_D, P_S, P_CBAR,
 P_CL0, P_CLA, P_CLD, P_CD0, P_CDA, P_CDA2, P_CDD, P_CDD2, P_CM0, P_CMA, P_CMD,
 P_G0, P_RE, P_N, P_SB, P_JB) = range(28)
N_SCALARS = 28
#: Scalars of the Schur-complement solve at the end of the packed vector (see
#: :func:`flex_offsets`): c1.F^-1 c1, c1.F^-1 c2, c1.F^-1 p, c2.F^-1 c2, c2.F^-1 p, p.F^-1 p.
S11, S12, S1P, S22, S2P, SPP = range(6)


def n_states(n_modes: int) -> int:
    return N_RIGID + 2 * n_modes


@njit(inline="always")
def flex_offsets(n):
    """Offsets in the packed vector of the mode data (``n`` modes): b1, b2, phi(l), phi'(l),
    K1, K3, then what the solve precomputes from them: ``F^-1`` (n x n, the inverse of the
    constant modal block ``F = sigma K1 + m_t phi(l) phi(l)^T`` of the mass matrix),
    ``F^-1 c1``, ``F^-1 c2``, ``F^-1 p`` (``c1 = sigma b1 + m_t phi(l)``,
    ``c2 = sigma (a b1 + b2)``, ``p = m_t phi(l)``), the six scalars :data:`S11` ...; and the
    end."""
    ob1 = N_SCALARS
    oK1 = ob1 + 4 * n
    oK3 = oK1 + n * n
    oFi = oK3 + n * n
    ou1 = oFi + n * n
    osc = ou1 + 3 * n
    return ob1, oK1, oK3, oFi, ou1, osc, osc + 6


def p_size(n_modes: int) -> int:
    """Length of the packed parameter vector for ``n_modes`` modes."""
    return flex_offsets(n_modes)[-1]


def _schur_data(params) -> list[np.ndarray]:
    """What :func:`solve_schur` precomputes of the constant modal block (see
    :func:`flex_offsets`)."""
    m = params.modes
    F = params.sigma * m.K1 + params.mt * np.outer(m.phi_tip, m.phi_tip)
    try:
        np.linalg.cholesky(F)
    except np.linalg.LinAlgError:
        raise ParameterError("modes", "the modal block sigma K1 + m_t phi(l) phi(l)^T of the "
                                      "mass matrix is not positive definite") from None
    Fi = np.linalg.inv(F)
    Fi = 0.5 * (Fi + Fi.T)
    c1 = params.sigma * m.b1 + params.mt * m.phi_tip
    c2 = params.sigma * (params.a * m.b1 + m.b2)
    p = params.mt * m.phi_tip
    u1, u2, up = Fi @ c1, Fi @ c2, Fi @ p
    scalars = np.array([c1 @ u1, c1 @ u2, c1 @ up, c2 @ u2, c2 @ up, p @ up])
    return [Fi.ravel(), u1, u2, up, scalars]


def pack_params(params) -> np.ndarray:
    """Pack a :class:`~l1hsv.vehicle.params.VehicleParams` into the kernel's float vector."""
    m = params.modes
    n = params.n_modes
    l, a = params.length, params.a
    scalars = [params.m0, params.I0, params.sigma, l, a, params.EI, params.damping, params.mt,
               params.It, params.d, params.S, params.cbar,
               params.CL0, params.CL_alpha, params.CL_delta,
               params.CD0, params.CD_alpha, params.CD_alpha2, params.CD_delta, params.CD_delta2,
               params.CM0, params.CM_alpha, params.CM_delta,
               params.g0, params.earth_radius, float(n),
               a * l + 0.5 * l * l, ((a + l) ** 3 - a**3) / 3.0]
    assert len(scalars) == N_SCALARS
    packed = np.concatenate([np.array(scalars), m.b1, m.b2, m.phi_tip, m.dphi_tip,
                             m.K1.ravel(), m.K3.ravel(), *_schur_data(params)])
    assert packed.size == p_size(n)
    packed.setflags(write=False)
    return packed


@njit
def _mode_views(P):
    n = int(P[P_N])
    o = N_SCALARS
    b1 = P[o : o + n]
    b2 = P[o + n : o + 2 * n]
    phl = P[o + 2 * n : o + 3 * n]
    dphl = P[o + 3 * n : o + 4 * n]
    K1 = P[o + 4 * n : o + 4 * n + n * n].reshape((n, n))
    K3 = P[o + 4 * n + n * n : o + 4 * n + 2 * n * n].reshape((n, n))
    return n, b1, b2, phl, dphl, K1, K3


@njit(inline="always")
def aero_coefficients(alpha, delta, P):
    """(C_L, C_D, C_M) as functions of angle of attack and elevator deflection [rad]."""
    cl = P[P_CL0] + P[P_CLA] * alpha + P[P_CLD] * delta
    cd = (P[P_CD0] + P[P_CDA] * alpha + P[P_CDA2] * alpha * alpha
          + P[P_CDD] * delta + P[P_CDD2] * delta * delta)
    cm = P[P_CM0] + P[P_CMA] * alpha + P[P_CMD] * delta
    return cl, cd, cm


@njit(inline="always")
def aero_forces(h, V, alpha, delta, P, atm):
    """(lift, drag [N], pitching moment [N m]) at the mid-fuselage centre of mass."""
    rho, _ = density_and_sound_speed(h, atm)
    qs = 0.5 * rho * V * V * P[P_S]
    cl, cd, cm = aero_coefficients(alpha, delta, P)
    return qs * cl, qs * cd, qs * P[P_CBAR] * cm


@njit(inline="always")
def angles(x):
    """The sines and cosines of theta, gamma, delta_e and alpha = theta - gamma (from theirs)
    at the state ``x``: (sin theta, cos theta, sin gamma, cos gamma, sin delta_e, cos delta_e,
    sin alpha, cos alpha)."""
    sth, cth = sin_cos(x[THETA])
    sg, cg = sin_cos(x[GAMMA])
    sd, cd = sin_cos(x[DE])
    return sth, cth, sg, cg, sd, cd, sth * cg - cth * sg, cth * cg + sth * sg


@njit
def assemble(x, u, P, atm, M, rhs):
    """Fill the mass matrix ``M`` and ``rhs = Q - h`` of ``M zdd = rhs`` (see module doc)."""
    sth, cth, _, _, sd, cd, sa, ca = angles(x)
    assemble_trig(x, u, P, atm, M, rhs, sd, cd, sth, cth, sa, ca, int(P[P_N]), True)


@njit(inline="always")
def assemble_trig(x, u, P, atm, M, rhs, sd, cd, sth, cth, sa, ca, n, full):
    """:func:`assemble` with the sines and cosines of delta_e, theta and alpha and the number
    of modes ``n`` (= ``P[P_N]``) given: a caller that knows ``n`` at compile time gets loops
    of constant length. Without ``full`` only the rigid 4 x 4 block of ``M`` is filled (what
    :func:`solve_schur` reads: the rest of the mass matrix is constant, precomputed in ``P``)."""
    # mode data read in place from P (views would cost more than the arithmetic)
    ob1, oK1, oK3, _, _, _, _ = flex_offsets(n)
    ob2, ophl, odphl = ob1 + n, ob1 + 2 * n, ob1 + 3 * n
    m0, I0, sig, l, a = P[P_M0], P[P_I0], P[P_SIGMA], P[P_L], P[P_A]
    mt, It, d = P[P_MT], P[P_IT], P[P_D]
    Sb, Jb = P[P_SB], P[P_JB]
    h, Vt, gam, th, q, de, dde = x[H], x[V], x[GAMMA], x[THETA], x[Q], x[DE], x[DDE]
    oxi, odxi = XI0, XI0 + n
    T, Ma = u[T_IN], u[MA_IN]
    alpha = th - gam

    wl = 0.0      # w(l) = phi(l)^T xi
    dwl = 0.0     # w_t(l)
    b1xi = 0.0    # b1^T xi
    b1dxi = 0.0   # b1^T xi'
    for i in range(n):
        wl += P[ophl + i] * x[oxi + i]
        dwl += P[ophl + i] * x[odxi + i]
        b1xi += P[ob1 + i] * x[oxi + i]
        b1dxi += P[ob1 + i] * x[odxi + i]
    xik1xi = 0.0   # xi^T K1 xi
    xik1dxi = 0.0  # xi'^T K1 xi
    for i in range(n):
        k1xi_i = 0.0
        for j in range(n):
            k1xi_i += P[oK1 + i * n + j] * x[oxi + j]
        xik1xi += x[oxi + i] * k1xi_i
        xik1dxi += x[odxi + i] * k1xi_i

    N = 4 + n
    mass = m0 + sig * l + mt
    lx = a + l + d * cd          # b1-lever of the elevator centre of mass
    ly = wl + d * sd             # b2-offset of the elevator centre of mass
    # ---- mass matrix (symmetric): the upper triangle entry by entry, then mirrored (no
    # zeroing pass: for small N, LLVM turns it into one memset call per row) ----
    M[0, 0] = mass
    M[0, 1] = 0.0
    M[1, 1] = mass
    M[0, 2] = -(sig * b1xi + mt * ly)
    M[1, 2] = sig * Sb + mt * lx
    M[0, 3] = -mt * d * sd
    M[1, 3] = mt * d * cd
    M[2, 2] = I0 + It + sig * (xik1xi + Jb) + mt * (ly * ly + lx * lx)
    M[2, 3] = It + mt * d * (ly * sd + lx * cd)
    M[3, 3] = It + mt * d * d
    if full:
        for i in range(n):
            M[0, 4 + i] = 0.0
            M[1, 4 + i] = sig * P[ob1 + i] + mt * P[ophl + i]
            M[2, 4 + i] = sig * (a * P[ob1 + i] + P[ob2 + i]) + mt * lx * P[ophl + i]
            M[3, 4 + i] = mt * d * cd * P[ophl + i]
            for j in range(n):
                M[4 + i, 4 + j] = sig * P[oK1 + i * n + j] + mt * P[ophl + i] * P[ophl + j]
    for i in range(N if full else 4):
        for j in range(i):
            M[i, j] = M[j, i]

    # ---- velocity (bias) terms h ----
    w = q + dde                       # elevator inertial rate
    t1 = -(a + l) * q * q - 2.0 * dwl * q - d * w * w * cd   # elevator c.m. bias acceleration, b1
    t2 = -wl * q * q - d * w * w * sd                         # ... b2
    hb0 = sig * (-Sb * q * q - 2.0 * q * b1dxi) + mt * t1
    hb1 = -sig * q * q * b1xi + mt * t2
    hb2 = 2.0 * sig * q * xik1dxi + mt * (-ly * t1 + lx * t2)
    hb3 = mt * d * (-sd * t1 + cd * t2)

    # ---- generalised forces Q ----
    g = table_gravity(h, atm, P[P_G0], P[P_RE])
    L, D, Mom = aero_forces(h, Vt, alpha, de, P, atm)
    F1 = D * ca - L * sa              # aerodynamic force along b1
    F2 = -L * ca - D * sa             # ... along b2
    mg = m0 + sig * l                 # the elevator's weight is neglected (paper, Section II)
    rhs[0] = F1 - T + mg * g * sth - hb0
    rhs[1] = F2 + mg * g * cth - hb1
    rhs[2] = Mom + sig * g * (Sb * cth - sth * b1xi) - hb2
    rhs[3] = Ma - hb3
    for i in range(n):
        k1xi_i = 0.0
        k1dxi_i = 0.0
        k3xi_i = 0.0
        for j in range(n):
            k1xi_i += P[oK1 + i * n + j] * x[oxi + j]
            k1dxi_i += P[oK1 + i * n + j] * x[odxi + j]
            k3xi_i += P[oK3 + i * n + j] * x[oxi + j]
        rhs[4 + i] = (sig * g * cth * P[ob1 + i] - P[P_EI] * k3xi_i - P[P_C] * k1dxi_i
                      - Ma * P[odphl + i] + sig * q * q * k1xi_i - mt * P[ophl + i] * t2)


@njit(inline="always")
def solve_spd(M, b, N):
    """Solve ``M y = b`` (``N x N``) in place (``b`` becomes ``y``) by an LDL^T factorisation (no
    square roots) that reads the lower triangle; ``M`` (symmetric positive definite) is
    overwritten. A non-positive pivot gives NaN."""
    for j in range(N):
        s = M[j, j]
        for k in range(j):
            s -= M[j, k] * M[j, k] * M[k, k]
        if s <= 0.0:
            for i in range(N):
                b[i] = np.nan
            return
        M[j, j] = s
        inv = 1.0 / s
        if j > 0:
            M[0, j] = inv         # 1/d_j kept in the (unread) upper triangle, row 0
        for i in range(j + 1, N):
            s2 = M[i, j]
            for k in range(j):
                s2 -= M[i, k] * M[j, k] * M[k, k]
            M[i, j] = s2 * inv
    for i in range(N):          # L y = b
        s = b[i]
        for k in range(i):
            s -= M[i, k] * b[k]
        b[i] = s
    b[0] /= M[0, 0]             # D z = y
    for i in range(1, N):
        b[i] *= M[0, i]
    for i in range(N - 1, -1, -1):   # L^T x = z
        s = b[i]
        for k in range(i + 1, N):
            s -= M[k, i] * b[k]
        b[i] = s


@njit
def vehicle_rhs(x, u, P, atm, dx):
    """State derivative ``dx = f(x, u)`` of the flexible vehicle (writes into ``dx``)."""
    n = int(P[P_N])
    vehicle_rhs_ws(x, u, P, atm, dx, np.empty((4 + n, 4 + n)), np.empty(4 + n))


@njit(inline="always")
def solve_schur(M, z, P, n, cd):
    """Solve ``M y = z`` (``z`` becomes ``y``) for the vehicle's mass matrix of which
    :func:`assemble_trig` filled the rigid block ``A = M[:4, :4]`` (its lower triangle; ``M``
    is N x N work space, N = 4 + n). The modal block ``F`` is constant and the coupling
    ``C = M[:4, 4:]`` has the rows ``0, c1, c2 + l_x p, d cos(delta_e) p`` (see
    :func:`flex_offsets`), so with ``F^-1`` and its products precomputed the solve is the
    Schur complement's: ``(A - C F^-1 C^T) y_r = z_r - C F^-1 z_f`` (4 x 4, LDL^T), then
    ``y_f = F^-1 z_f - F^-1 C^T y_r``: O(n^2) work instead of O((4 + n)^3). A non-positive
    pivot of the Schur complement (M not positive definite, F being so) gives NaN."""
    _, _, _, oFi, ou1, osc, _ = flex_offsets(n)
    ou2, oup = ou1 + n, ou1 + 2 * n
    lx = P[P_A] + P[P_L] + P[P_D] * cd
    e = P[P_D] * cd
    s1p, s2p, spp = P[osc + S1P], P[osc + S2P], P[osc + SPP]
    M[1, 1] -= P[osc + S11]
    M[2, 1] -= P[osc + S12] + lx * s1p
    M[3, 1] -= e * s1p
    M[2, 2] -= P[osc + S22] + lx * (2.0 * s2p + lx * spp)
    M[3, 2] -= e * (s2p + lx * spp)
    M[3, 3] -= e * e * spp
    a1 = 0.0
    a2 = 0.0
    ap = 0.0
    for i in range(n):
        r = z[4 + i]
        a1 += P[ou1 + i] * r
        a2 += P[ou2 + i] * r
        ap += P[oup + i] * r
        s = 0.0
        for j in range(n):                 # F^-1 z_f, kept in the unused column 0 below A
            s += P[oFi + i * n + j] * z[4 + j]
        M[4 + i, 0] = s
    z[1] -= a1
    z[2] -= a2 + lx * ap
    z[3] -= e * ap
    solve_spd(M, z, 4)
    c3 = z[2] * lx + z[3] * e
    for i in range(n):
        z[4 + i] = M[4 + i, 0] - z[1] * P[ou1 + i] - z[2] * P[ou2 + i] - c3 * P[oup + i]


@kernel
def vehicle_rhs_ws(x, u, P, atm, dx, M, z):
    """:func:`vehicle_rhs` with caller-provided work arrays ``M`` (N x N) and ``z`` (N),
    ``N = 4 + n_modes``: no allocation (a :func:`~l1hsv._numba.kernel`: no reference
    counting)."""
    vehicle_rhs_sized(x, u, P, atm, dx, M, z, int(P[P_N]))


@njit(inline="always")
def vehicle_rhs_sized(x, u, P, atm, dx, M, z, n):
    """:func:`vehicle_rhs_ws` with the number of modes ``n`` (= ``P[P_N]``) given, inlined: the
    compiled simulator passes a compile-time constant, and the loops over the modes and the
    mass matrix get constant lengths (measured: 121 -> 91 ns per evaluation with one mode)."""
    Vt = x[V]
    sth, cth, sg, cg, sd, cd, sa, ca = angles(x)
    assemble_trig(x, u, P, atm, M, z, sd, cd, sth, cth, sa, ca, n, False)
    solve_schur(M, z, P, n, cd)
    dx[H] = Vt * sg
    dx[V] = -z[0] * ca + z[1] * sa
    dx[GAMMA] = (-z[0] * sa - z[1] * ca) / Vt
    dx[THETA] = x[Q]
    dx[Q] = z[2]
    dx[DE] = x[DDE]
    dx[DDE] = z[3]
    for i in range(n):
        dx[XI0 + i] = x[XI0 + n + i]
        dx[XI0 + n + i] = z[4 + i]


@njit
def energy(x, P, atm):
    """Kinetic + strain + gravitational potential energy [J] (gravity of m0 and the beam)."""
    n, b1, b2, phl, dphl, K1, K3 = _mode_views(P)
    N = 4 + n
    M = np.empty((N, N))
    r = np.empty(N)
    assemble(x, np.zeros(2), P, atm, M, r)
    alpha = x[THETA] - x[GAMMA]
    v = np.empty(N)
    v[0] = -x[V] * np.cos(alpha)   # R'.b1
    v[1] = x[V] * np.sin(alpha)    # R'.b2
    v[2] = x[Q]
    v[3] = x[DDE]
    for i in range(n):
        v[4 + i] = x[XI0 + n + i]
    kin = 0.5 * (v @ (M @ v))
    xi = x[XI0 : XI0 + n]
    strain = 0.5 * P[P_EI] * (xi @ (K3 @ xi))
    h = x[H]
    # potential of inverse-square gravity, referenced to h = 0: g0 R h / (R + h); of a held
    # gravity (frozen atmosphere): g h
    Re = P[P_RE]
    sig, l = P[P_SIGMA], P[P_L]
    g_h = table_gravity(h, atm, P[P_G0], Re)
    if atm[3] > 0.0:
        pot = (P[P_M0] + sig * l) * g_h * h
    else:
        pot = (P[P_M0] + sig * l) * P[P_G0] * Re * h / (Re + h)
    # beam points sit (a+x) sin(theta) + w cos(theta) below the reference centre of mass
    pot += -sig * g_h * (P[P_SB] * np.sin(x[THETA]) + np.cos(x[THETA]) * (b1 @ xi))
    return kin + strain + pot
