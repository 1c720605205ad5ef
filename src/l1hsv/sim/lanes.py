"""The closed loop in vector lanes: :data:`B` runs of one structure advance together.

The same loop as :mod:`l1hsv.sim.engine` (plant, controller, RK4 with split steps, step check,
divergence, logging), with each run in a lane: every quantity of a run is one element of a
row of :data:`B` values, and the arithmetic runs as loops over the lanes that LLVM turns into
packed vector instructions. Each lane does the same IEEE operations in the same order as the
single-run kernels (fastmath stays off), so a lane's results equal its single run's bit for
bit (``tests/test_lanes.py``).

**Layout.** Everything the vector loops touch lives in one flat buffer ``W`` with the lane index
innermost, ``W[k * B + lane]``, and every offset ``k`` a compile-time constant of the structure
code (:func:`offsets`): the states, the RK4 stages' sum, the mass matrices, the signals between
the controller's loops, then the runs' vehicle parameters ``P`` and controller block ``C``. LLVM
vectorises such loops only when it can prove that the loads and stores of different lanes do
not overlap: with one buffer and constant offsets it can; with one array per quantity its
alias checks give up.

**Scalar parts.** What cannot run in packed form is done lane by lane before each evaluation:
the commands (table lookups; once for all lanes when their tables are the same), the sensors'
noise, the input delays and the atmosphere (table lookups); and after each step the logging,
and the fix-up of subnormal or non-finite states when one vectorised test finds any. The sines
and cosines (the polynomials of :mod:`l1hsv.vehicle.trig`, which the single-run loop calls
too), the projection's clips and the envelope check run in lanes.

**Branches.** A test that can differ from run to run is computed on both sides and selected
per lane (the projection operator, the limits, anti-windup, the law of each loop). Only the
structural filter's sections (their number, order and channel) must be the same in every lane:
:func:`lane_key` says which runs can share a batch (the same structure, data layout, step
breakpoints and filter sections).

**Failed lanes.** A lane that diverges records its status and step and stops being logged; its
state is set back to its initial one so that it keeps computing finite numbers (its results
are not used). The batch ends when no lane is running.
"""

from __future__ import annotations

import functools
from collections import namedtuple

import numba
import numpy as np

from l1hsv._numba import kernel, named_for, njit
from l1hsv.autopilot import cascade as ctrl
from l1hsv.l1 import layout as L
from l1hsv.sim import engine as E
from l1hsv.vehicle import kernel as VK
from l1hsv.vehicle.atmosphere import density_and_sound_speed, table_gravity
from l1hsv.vehicle.trig import SMALL_ANGLE, sin_cos_poly

#: Lanes per batch (a compile-time constant: 8 doubles are two AVX2 or one AVX-512 vector;
#: a smaller batch fills the rest with copies of its first lane, not logged).
B = 8

_LAW_MRAC, _LAW_FIXED, _LAW_PW = float(L.LAW_MRAC), float(L.LAW_FIXED), float(L.LAW_PIECEWISE)


# ---- layout ---------------------------------------------------------------------------------
@njit(inline="always")
def design_size(n, nd):
    """Length of a packed design of the projection laws (:meth:`L1Design.pack`)."""
    return L.HEADER + n * n + 2 * n + nd * nd + 2 * nd


#: The row offsets of :func:`offsets`, by name (multiply by :data:`B`).
Rows = namedtuple("Rows", ["z", "k1", "zt", "z0", "m", "r", "trig", "air", "cmd", "y", "ud",
                           "flags", "ub", "aux", "xm", "sig", "p", "c", "ap", "designs", "pf",
                           "dz", "clips", "out", "badz", "env"])


@njit(inline="always")
def offsets(code):
    """Row offsets in ``W`` (multiply by :data:`B`): states z, the RK4 stages' running sum, stage
    state zt, initial state z0, mass matrix work M (N x N: the rigid block, and
    F^-1 R_f in column 0 below it), its right-hand side R, trig (sin/cos of
    theta, gamma, delta_e), air (rho, g), commands (3), measurement (5), delayed outputs (2), delay
    flags, plant input (2), aux, filtered pitch measurement (2), the loops' signals, then P and
    C (offsets of P, of C, of C's autopilot vector and four designs, of its sensor filter)."""
    n_modes, nx, nz, ccode = E._layout(code)
    _, lo, sp, sg, sv, sa = ctrl.layout(ccode, nx)
    N = 4 + n_modes
    oz = 0
    ok1 = oz + nz
    ozt = ok1 + nz
    oz0 = ozt + nz
    om = oz0 + nz
    orr = om + N * N
    otr = orr + N
    oair = otr + 6
    orc = oair + 2
    oy = orc + 3
    oud = oy + 5
    ofl = oud + 2
    oub = ofl + 1
    oaux = oub + 2
    oxm = oaux + E.N_AUX
    osig = oxm + 2
    odz = osig + ctrl.N_SIG
    ocl = odz + nz             # clips of the step, per lane
    oout = ocl + 1             # first state outside the envelope (-1: none)
    obz = oout + 1             # first non-finite state (-1: none)
    oenv = obz + 1             # the envelope (8)
    op = oenv + 8
    oc = op + VK.flex_offsets(n_modes)[6]
    oap = oc + ctrl.N_CBLOCKS + 1
    opp = oap + ctrl.N_AP
    opg = opp + design_size(sp[0], sp[1])
    opv = opg + design_size(sg[0], sg[1])
    opa = opv + design_size(sv[0], sv[1])
    opf = opa + design_size(sa[0], sa[1])
    return Rows(oz, ok1, ozt, oz0, om, orr, otr, oair, orc, oy, oud, ofl, oub, oaux, oxm, osig,
                op, oc, oap, (opp, opg, opv, opa), opf, odz, ocl, oout, obz, oenv)




# ---- which runs can share a batch (Python) ------------------------------------------------
def lane_key(code: int, D: np.ndarray):
    """A key equal for runs that can share a batch, or None for a run the vector lanes do not
    take (the piecewise law). Runs of the structure ``code`` with data vectors ``D``
    (:func:`l1hsv.sim.engine.pack_data`) share a batch when their keys are equal: the same
    data layout (block offsets), the same breakpoint times and structural filters with the
    same sections; :func:`offsets` must also describe their packed controller."""
    offs = offsets(code)
    C = E._block(D, E.D_C)
    rel = [offs.ap - offs.c, *(o - offs.c for o in offs.designs), offs.pf - offs.c]
    if [int(C[i]) for i in range(ctrl.N_CBLOCKS)] != rel \
            or E._block(D, E.D_P).size != offs.c - offs.p:
        return None
    if any(E._block(C, blk)[L.LAW] == _LAW_PW
           for blk in (ctrl.C_PP, ctrl.C_PG, ctrl.C_PV, ctrl.C_PA)):
        return None
    F = E._block(C, ctrl.C_PF)
    sections = tuple((F[b], F[b + 1]) for b in range(1, F.size, ctrl.SECTION_WIDTH))
    return (code, D.size, D[:E.N_BLOCKS + 1].tobytes(), E._block(D, E.D_TB).tobytes(),
            C[:ctrl.N_CBLOCKS + 1].tobytes(), sections)


# ---- scalar parts, lane by lane ------------------------------------------------------------------
@kernel
def _prepass(W, Dl, HIST, UDl, t, code, left, blocks, same_cmd):
    """What the vector loops read, at the states of the rows of zt: per lane the commands, the
    measurement, the delayed outputs and the air; then the sines and cosines in lanes. With
    ``same_cmd`` (every lane has the same command tables) the commands are looked up once."""
    numba.literally(code)
    (oz_, ok1, ozt, oz0, om, orr, otr, oair, orc, oy, oud, ofl, oub, oaux, oxm, osig,
     op, oc, oap, odes, opf, odz, ocl, oout, obz, oenv) = offsets(code)
    oz = ozt
    bct, bcv, bco, bsn, batm = blocks
    if same_cmd:
        D = Dl[0]
        ct, cv, co = D[bct[0]:bct[1]], D[bcv[0]:bcv[1]], D[bco[0]:bco[1]]
        for k in range(3):
            v = E.interp_command(t, ct, cv, int(co[k]), int(co[k + 1]), left)
            for lane in range(B):
                W[(orc + k) * B + lane] = v
    for lane in range(B):
        D = Dl[lane]
        sn, atm = D[bsn[0]:bsn[1]], D[batm[0]:batm[1]]
        if not same_cmd:
            ct, cv, co = D[bct[0]:bct[1]], D[bcv[0]:bcv[1]], D[bco[0]:bco[1]]
            for k in range(3):
                W[(orc + k) * B + lane] = E.interp_command(t, ct, cv, int(co[k]),
                                                           int(co[k + 1]), left)
        nnoise = int(sn[E.SN_N])
        jn = -1
        if nnoise > 0:
            x = t / sn[E.SN_PERIOD]
            j = int(np.ceil(x - 1e-9)) - 1 if left else int(np.floor(x + 1e-9))
            jn = E.SN_HEADER + E.N_MEASURED * min(max(j, 0), nnoise - 1)
        for k in range(E.N_MEASURED):
            v = W[(oz + k) * B + lane]
            if jn >= 0:
                v += sn[jn + k]
            W[(oy + k) * B + lane] = v
        hist = HIST[lane]
        flags = E._delay_flags(sn, hist)
        W[ofl * B + lane] = flags
        if flags:
            ud = UDl[lane]
            E._delayed(t, sn, hist, ud)
            W[oud * B + lane] = ud[0]
            W[(oud + 1) * B + lane] = ud[1]
        h = W[(oz + VK.H) * B + lane]
        rho, _ = density_and_sound_speed(h, atm)
        W[oair * B + lane] = rho
        W[(oair + 1) * B + lane] = table_gravity(h, atm, W[(op + VK.P_G0) * B + lane],
                                                 W[(op + VK.P_RE) * B + lane])
    # the sines and cosines of theta, gamma, delta_e (vehicle.trig.sin_cos): the polynomials in
    # every lane (packed), the C library's only in a lane with an angle beyond them
    far = (_trig_row(W, oz + VK.THETA, otr) + _trig_row(W, oz + VK.GAMMA, otr + 2)
           + _trig_row(W, oz + VK.DE, otr + 4))
    if far:
        for k, row in enumerate((VK.THETA, VK.GAMMA, VK.DE)):
            for lane in range(B):
                x = W[(oz + row) * B + lane]
                if not abs(x) <= SMALL_ANGLE:
                    W[(otr + 2 * k) * B + lane] = np.sin(x)
                    W[(otr + 2 * k + 1) * B + lane] = np.cos(x)


@njit(inline="always")
def _trig_row(W, src, dst):
    """Rows ``dst, dst + 1`` = the polynomial sine and cosine of row ``src`` in every lane
    (:func:`l1hsv.vehicle.trig.sin_cos_poly`); returns the number of lanes whose angle is
    beyond :data:`~l1hsv.vehicle.trig.SMALL_ANGLE` (or not finite)."""
    far = 0
    for lane in range(B):
        x = W[src * B + lane]
        s, c = sin_cos_poly(x)
        W[dst * B + lane] = s
        W[(dst + 1) * B + lane] = c
        far += 0 if abs(x) <= SMALL_ANGLE else 1
    return far


# ---- the plant, in lanes -----------------------------------------------------------------
@kernel
def _plant(W, code):
    """The vehicle's derivative (:func:`l1hsv.vehicle.kernel.vehicle_rhs_sized`) of every
    lane at the states of the rows of zt into the rows of dz: the mass matrix's rigid block,
    the right-hand side, the structured solve (:func:`l1hsv.vehicle.kernel.solve_schur`),
    state derivative."""
    numba.literally(code)
    n_modes = code & 15
    n = n_modes
    N = 4 + n
    offs = offsets(code)
    om, orr, otr, oair, oub, op = offs.m, offs.r, offs.trig, offs.air, offs.ub, offs.p
    oz, odz = offs.zt, offs.dz
    ob1, oK1, oK3, oFi, ou1, osc, _ = VK.flex_offsets(n)
    ob1, oK1, oK3, oFi, ou1, osc = op + ob1, op + oK1, op + oK3, op + oFi, op + ou1, op + osc
    ophl, odphl = ob1 + 2 * n, ob1 + 3 * n
    oxi, odxi = oz + VK.XI0, oz + VK.XI0 + n
    for l in range(B):
        m0, I0, sig, ll, a = (W[(op + VK.P_M0) * B + l], W[(op + VK.P_I0) * B + l],
                              W[(op + VK.P_SIGMA) * B + l], W[(op + VK.P_L) * B + l],
                              W[(op + VK.P_A) * B + l])
        mt, It, d = (W[(op + VK.P_MT) * B + l], W[(op + VK.P_IT) * B + l],
                     W[(op + VK.P_D) * B + l])
        Sb, Jb = W[(op + VK.P_SB) * B + l], W[(op + VK.P_JB) * B + l]
        Vt = W[(oz + VK.V) * B + l]
        q = W[(oz + VK.Q) * B + l]
        de = W[(oz + VK.DE) * B + l]
        dde = W[(oz + VK.DDE) * B + l]
        T, Ma = W[oub * B + l], W[(oub + 1) * B + l]
        sth, cth = W[otr * B + l], W[(otr + 1) * B + l]
        sg, cg = W[(otr + 2) * B + l], W[(otr + 3) * B + l]
        sd, cd = W[(otr + 4) * B + l], W[(otr + 5) * B + l]
        sa, ca = sth * cg - cth * sg, cth * cg + sth * sg
        alpha = W[(oz + VK.THETA) * B + l] - W[(oz + VK.GAMMA) * B + l]

        wl = 0.0
        dwl = 0.0
        b1xi = 0.0
        b1dxi = 0.0
        for i in range(n):
            phl = W[(ophl + i) * B + l]
            b1 = W[(ob1 + i) * B + l]
            xi = W[(oxi + i) * B + l]
            dxi = W[(odxi + i) * B + l]
            wl += phl * xi
            dwl += phl * dxi
            b1xi += b1 * xi
            b1dxi += b1 * dxi
        xik1xi = 0.0
        xik1dxi = 0.0
        for i in range(n):
            k1xi_i = 0.0
            for j in range(n):
                k1xi_i += W[(oK1 + i * n + j) * B + l] * W[(oxi + j) * B + l]
            xik1xi += W[(oxi + i) * B + l] * k1xi_i
            xik1dxi += W[(odxi + i) * B + l] * k1xi_i

        mass = m0 + sig * ll + mt
        lx = a + ll + d * cd
        ly = wl + d * sd
        # the mass matrix's rigid block: its lower triangle and diagonal (what the solve
        # reads; the modal block is constant, its part of the solve precomputed in P)
        W[(om + 0) * B + l] = mass
        W[(om + N + 0) * B + l] = 0.0
        W[(om + N + 1) * B + l] = mass
        W[(om + 2 * N + 0) * B + l] = -(sig * b1xi + mt * ly)
        W[(om + 2 * N + 1) * B + l] = sig * Sb + mt * lx
        W[(om + 3 * N + 0) * B + l] = -mt * d * sd
        W[(om + 3 * N + 1) * B + l] = mt * d * cd
        W[(om + 2 * N + 2) * B + l] = (I0 + It + sig * (xik1xi + Jb)
                                       + mt * (ly * ly + lx * lx))
        W[(om + 3 * N + 2) * B + l] = It + mt * d * (ly * sd + lx * cd)
        W[(om + 3 * N + 3) * B + l] = It + mt * d * d

        w = q + dde
        t1 = -(a + ll) * q * q - 2.0 * dwl * q - d * w * w * cd
        t2 = -wl * q * q - d * w * w * sd
        hb0 = sig * (-Sb * q * q - 2.0 * q * b1dxi) + mt * t1
        hb1 = -sig * q * q * b1xi + mt * t2
        hb2 = 2.0 * sig * q * xik1dxi + mt * (-ly * t1 + lx * t2)
        hb3 = mt * d * (-sd * t1 + cd * t2)

        g = W[(oair + 1) * B + l]
        rho = W[oair * B + l]
        qs = 0.5 * rho * Vt * Vt * W[(op + VK.P_S) * B + l]
        cl = (W[(op + VK.P_CL0) * B + l] + W[(op + VK.P_CLA) * B + l] * alpha
              + W[(op + VK.P_CLD) * B + l] * de)
        cdr = (W[(op + VK.P_CD0) * B + l] + W[(op + VK.P_CDA) * B + l] * alpha
               + W[(op + VK.P_CDA2) * B + l] * alpha * alpha
               + W[(op + VK.P_CDD) * B + l] * de + W[(op + VK.P_CDD2) * B + l] * de * de)
        cm = (W[(op + VK.P_CM0) * B + l] + W[(op + VK.P_CMA) * B + l] * alpha
              + W[(op + VK.P_CMD) * B + l] * de)
        Lf, Df, Mom = qs * cl, qs * cdr, qs * W[(op + VK.P_CBAR) * B + l] * cm
        F1 = Df * ca - Lf * sa
        F2 = -Lf * ca - Df * sa
        mg = m0 + sig * ll
        W[orr * B + l] = F1 - T + mg * g * sth - hb0
        W[(orr + 1) * B + l] = F2 + mg * g * cth - hb1
        W[(orr + 2) * B + l] = Mom + sig * g * (Sb * cth - sth * b1xi) - hb2
        W[(orr + 3) * B + l] = Ma - hb3
        for i in range(n):
            k1xi_i = 0.0
            k1dxi_i = 0.0
            k3xi_i = 0.0
            for j in range(n):
                k1 = W[(oK1 + i * n + j) * B + l]
                k1xi_i += k1 * W[(oxi + j) * B + l]
                k1dxi_i += k1 * W[(odxi + j) * B + l]
                k3xi_i += W[(oK3 + i * n + j) * B + l] * W[(oxi + j) * B + l]
            W[(orr + 4 + i) * B + l] = (
                sig * g * cth * W[(ob1 + i) * B + l] - W[(op + VK.P_EI) * B + l] * k3xi_i
                - W[(op + VK.P_C) * B + l] * k1dxi_i - Ma * W[(odphl + i) * B + l]
                + sig * q * q * k1xi_i - mt * W[(ophl + i) * B + l] * t2)

    # the solve of M z = R as the engine's (solve_schur): the Schur complement of the constant
    # modal block, an LDL^T solve of it (solve_spd, N = 4), the modal rows, then the state
    # derivative. One lane loop with the 4 x 4 factorisation written out (every index a
    # constant, the entries in locals): the same IEEE operations in the same order as
    # solve_spd's loops, straight-line code that LLVM vectorises over the lanes (with the
    # factorisation's loops over j, i, k left as loops it kept the lane loops inside them
    # scalar: their offsets depend on the loop counters).
    ou2, oup = ou1 + n, ou1 + 2 * n
    for l in range(B):
        cd = W[(otr + 5) * B + l]
        lx = W[(op + VK.P_A) * B + l] + W[(op + VK.P_L) * B + l] + W[(op + VK.P_D) * B + l] * cd
        e = W[(op + VK.P_D) * B + l] * cd
        s1p = W[(osc + VK.S1P) * B + l]
        s2p = W[(osc + VK.S2P) * B + l]
        spp = W[(osc + VK.SPP) * B + l]
        m00 = W[om * B + l]
        m10 = W[(om + N) * B + l]
        m20 = W[(om + 2 * N) * B + l]
        m30 = W[(om + 3 * N) * B + l]
        m11 = W[(om + N + 1) * B + l] - W[(osc + VK.S11) * B + l]
        m21 = W[(om + 2 * N + 1) * B + l] - (W[(osc + VK.S12) * B + l] + lx * s1p)
        m31 = W[(om + 3 * N + 1) * B + l] - e * s1p
        m22 = (W[(om + 2 * N + 2) * B + l]
               - (W[(osc + VK.S22) * B + l] + lx * (2.0 * s2p + lx * spp)))
        m32 = W[(om + 3 * N + 2) * B + l] - e * (s2p + lx * spp)
        m33 = W[(om + 3 * N + 3) * B + l] - e * e * spp
        a1 = 0.0
        a2 = 0.0
        ap = 0.0
        for i in range(n):
            r = W[(orr + 4 + i) * B + l]
            a1 += W[(ou1 + i) * B + l] * r
            a2 += W[(ou2 + i) * B + l] * r
            ap += W[(oup + i) * B + l] * r
            s = 0.0
            for j in range(n):
                s += W[(oFi + i * n + j) * B + l] * W[(orr + 4 + j) * B + l]
            W[(om + (4 + i) * N) * B + l] = s          # F^-1 z_f
        r0 = W[orr * B + l]
        r1 = W[(orr + 1) * B + l] - a1
        r2 = W[(orr + 2) * B + l] - (a2 + lx * ap)
        r3 = W[(orr + 3) * B + l] - e * ap
        # LDL^T: d_j the pivots, l_ij the multipliers (solve_spd's M[j, j], M[i, j])
        d0 = m00
        inv0 = 1.0 / d0
        l10 = m10 * inv0
        l20 = m20 * inv0
        l30 = m30 * inv0
        d1 = m11 - l10 * l10 * d0
        inv1 = 1.0 / d1
        l21 = (m21 - l20 * l10 * d0) * inv1
        l31 = (m31 - l30 * l10 * d0) * inv1
        d2 = m22 - l20 * l20 * d0 - l21 * l21 * d1
        inv2 = 1.0 / d2
        l32 = (m32 - l30 * l20 * d0 - l31 * l21 * d1) * inv2
        d3 = m33 - l30 * l30 * d0 - l31 * l31 * d1 - l32 * l32 * d2
        inv3 = 1.0 / d3
        bad = (d0 <= 0.0) | (d1 <= 0.0) | (d2 <= 0.0) | (d3 <= 0.0)
        # L y = b, D z = y, L^T x = z
        y0 = r0
        y1 = r1 - l10 * y0
        y2 = r2 - l20 * y0 - l21 * y1
        y3 = r3 - l30 * y0 - l31 * y1 - l32 * y2
        y0 = y0 / d0
        y1 = y1 * inv1
        y2 = y2 * inv2
        y3 = y3 * inv3
        x3 = y3
        x2 = y2 - l32 * x3
        x1 = y1 - l21 * x2 - l31 * x3
        x0 = y0 - l10 * x1 - l20 * x2 - l30 * x3
        # a non-positive pivot: NaN (solve_spd's)
        x0 = np.nan if bad else x0
        x1 = np.nan if bad else x1
        x2 = np.nan if bad else x2
        x3 = np.nan if bad else x3
        c3 = x2 * lx + x3 * e
        # the state derivative (vehicle_rhs_sized)
        Vt = W[(oz + VK.V) * B + l]
        sth, cth = W[otr * B + l], W[(otr + 1) * B + l]
        sg, cg = W[(otr + 2) * B + l], W[(otr + 3) * B + l]
        sa, ca = sth * cg - cth * sg, cth * cg + sth * sg
        W[(odz + VK.H) * B + l] = Vt * sg
        W[(odz + VK.V) * B + l] = -x0 * ca + x1 * sa
        W[(odz + VK.GAMMA) * B + l] = (-x0 * sa - x1 * ca) / Vt
        W[(odz + VK.THETA) * B + l] = W[(oz + VK.Q) * B + l]
        W[(odz + VK.Q) * B + l] = x2
        W[(odz + VK.DE) * B + l] = W[(oz + VK.DDE) * B + l]
        W[(odz + VK.DDE) * B + l] = x3
        for i in range(n):
            yf = (W[(om + (4 + i) * N) * B + l] - x1 * W[(ou1 + i) * B + l]
                  - x2 * W[(ou2 + i) * B + l] - c3 * W[(oup + i) * B + l])
            W[(odz + VK.XI0 + i) * B + l] = W[(oz + VK.XI0 + n + i) * B + l]
            W[(odz + VK.XI0 + n + i) * B + l] = np.nan if bad else yf


# ---- the controller, in lanes ------------------------------------------------------------
@njit(inline="always")
def _proj(theta, y, centre, half_width, eps):
    """:func:`l1hsv.l1.projection.proj_scalar` without branches."""
    d = theta - centre
    w2 = half_width * half_width
    num = (eps + 1.0) * d * d - w2
    res = y * (1.0 - num / (eps * w2))
    return y if (d * y <= 0.0) | (num <= 0.0) else res


@njit(inline="always")
def _layer2(theta, y, centre, half_width, eps, gain):
    """:func:`l1hsv.l1.core._layer_rate2` without branches."""
    d = theta - centre
    w2 = half_width * half_width
    g = gain * y * 2.0 * (eps + 1.0) * d / (eps * w2)
    return 0.0 if (d * y <= 0.0) | ((eps + 1.0) * d * d <= w2) else g * g


@kernel
def _law(W, code, k, monitor):
    """Loop ``k`` of :data:`l1hsv.autopilot.cascade.LOOPS` in every lane, compiled per
    structure and loop (every offset a constant): its measured state, reference, nominal
    command, limits and scale (:func:`l1hsv.autopilot.cascade.lane_inputs`), the law
    (:func:`l1hsv.autopilot.cascade._limited_loop` with :func:`l1hsv.l1.core.law_deriv_at`),
    and what the next loop reads (:func:`l1hsv.autopilot.cascade.lane_outputs`); the pitch
    loop ends with the servo. The autopilot vector is read by the cascade's lane functions
    only (:func:`l1hsv.autopilot.cascade.lane_inputs`)."""
    numba.literally(code)
    numba.literally(k)
    numba.literally(monitor)
    n_modes, nx, nz, ccode = E._layout(code)
    end, ostates, sp, sg, sv, sa = ctrl.layout(ccode, nx)
    offs = offsets(code)
    osig = offs.sig
    o = ostates[k]
    n, nd, nth = (sp, sg, sv, sa)[k]
    p = offs.designs[k]
    ox = (offs.xm, osig + ctrl.S_XG, osig + ctrl.S_XV, osig + ctrl.S_XA)[k]
    oa, ob, opb, oad, obd, occ = L.param_offsets(n, nd)
    i_th, i_si, i_om, i_d = L.state_offsets(n, nth)
    zo, dzo = offs.zt + o, offs.dz + o
    R = _controller_rows(offs)
    for l in range(B):
        r, nominal, lo, hi, s = ctrl.lane_inputs(W, R, k, l, B)
        rate2 = 0.0
        law = W[(p + L.LAW) * B + l]
        eps = W[(p + L.EPS) * B + l]
        # regressor: inf-norm, or theta^T x
        regn = 0.0
        for i in range(n):
            ax = abs(W[(ox + i) * B + l])
            regn = ax if ax > regn else regn
        thr_st = 0.0
        for i in range(nth):
            thr_st += W[(zo + i_th + i) * B + l] * W[(ox + i) * B + l]
        by_norm = W[(p + L.REG) * B + l] == 0.0
        reg = regn if by_norm else 0.0
        thr = W[(zo + i_th) * B + l] * regn if by_norm else thr_st
        sigma = W[(zo + i_si) * B + l]
        omega = W[(zo + i_om) * B + l]
        # the law's signal
        chi = 0.0
        for i in range(nd):
            chi += W[(p + occ + i) * B + l] * W[(zo + i_d + i) * B + l]
        u_l1 = -W[(p + L.K) * B + l] * chi
        u_mr = (W[(p + L.KG) * B + l] * r - thr - sigma) / omega
        u = u_mr if law == _LAW_MRAC else u_l1
        # the limited command, the signal the plant gets
        raw = nominal + s * u
        cmd = lo if raw < lo else (hi if raw > hi else raw)
        ua = u if cmd == raw else (cmd - nominal) / s
        # adaptive laws
        e = 0.0
        for i in range(n):
            e += (W[(zo + i) * B + l] - W[(ox + i) * B + l]) * W[(p + opb + i) * B + l]
        adapt = law != _LAW_FIXED
        g_th = W[(p + L.G_TH) * B + l]
        g_si = W[(p + L.G_SI) * B + l]
        g_om = W[(p + L.G_OM) * B + l]
        th_max = W[(p + L.TH_MAX) * B + l]
        si_b = W[(p + L.SI_B) * B + l]
        om_lo, om_hi = W[(p + L.OM_LO) * B + l], W[(p + L.OM_HI) * B + l]
        # the ball projection (regressor = state)
        nrm2 = 0.0
        for i in range(nth):
            ti = W[(zo + i_th + i) * B + l]
            nrm2 += ti * ti
        tm2 = th_max * th_max
        fb = ((eps + 1.0) * nrm2 - tm2) / (eps * tm2)
        cb = 2.0 * (eps + 1.0) / (eps * tm2)
        ytg = 0.0
        for i in range(nth):
            ytg += -e * W[(ox + i) * B + l] * cb * W[(zo + i_th + i) * B + l]
        scale = ytg * fb / (cb * cb * nrm2) if (fb > 0.0) & (ytg > 0.0) else 0.0
        th_sc = g_th * _proj(W[(zo + i_th) * B + l], -e * reg, 0.0, th_max, eps)
        for i in range(nth):
            ball = g_th * (-e * W[(ox + i) * B + l] - cb * W[(zo + i_th + i) * B + l] * scale)
            v = (th_sc if i == 0 else 0.0) if by_norm else ball
            W[(dzo + i_th + i) * B + l] = v if adapt else 0.0
        dsi = g_si * _proj(sigma, -e, 0.0, si_b, eps)
        dom = g_om * _proj(omega, -e * ua, 0.5 * (om_lo + om_hi), 0.5 * (om_hi - om_lo), eps)
        W[(dzo + i_si) * B + l] = dsi if adapt else 0.0
        W[(dzo + i_om) * B + l] = dom if adapt else 0.0
        if monitor:
            x2s = 0.0
            for i in range(n):
                xi = W[(ox + i) * B + l]
                x2s += xi * xi
            x2 = reg * reg if by_norm else x2s
            rate2 = abs(W[(p + L.BPB) * B + l]) * (g_th * x2 + g_si + g_om * ua * ua)
            ksp = W[(p + L.KSP) * B + l]
            rate2 = max(rate2, ksp * ksp)
            rate2 = max(rate2, _layer2(sigma, -e, 0.0, si_b, eps, g_si))
            rate2 = max(rate2, _layer2(omega, -e * ua, 0.5 * (om_lo + om_hi),
                                       0.5 * (om_hi - om_lo), eps, g_om))
            lt = _layer2(W[(zo + i_th) * B + l], -e * reg, 0.0, th_max, eps, g_th)
            rate2 = max(rate2, lt) if by_norm else rate2
            rate2 = rate2 if adapt else 0.0
        # predictor
        eta = omega * ua + thr + sigma
        ksp = W[(p + L.KSP) * B + l]
        for i in range(n):
            acc = 0.0
            for j in range(n):
                acc += W[(p + oa + i * n + j) * B + l] * W[(zo + j) * B + l]
            v = acc + W[(p + ob + i) * B + l] * eta
            vk = v - ksp * (W[(zo + i) * B + l] - W[(ox + i) * B + l])
            W[(dzo + i) * B + l] = vk if ksp != 0.0 else v
        # the control law's filter, held while it would push further into a limit
        rbar = eta - W[(p + L.KG) * B + l] * r
        is_mrac = law == _LAW_MRAC
        held = cmd != raw
        direction = (1.0 if raw > cmd else -1.0) * (1.0 if s > 0 else -1.0)
        du = 0.0
        for i in range(nd):
            acc = 0.0
            for j in range(nd):
                acc += W[(p + oad + i * nd + j) * B + l] * W[(zo + i_d + j) * B + l]
            v = 0.0 if is_mrac else acc + W[(p + obd + i) * B + l] * rbar
            W[(dzo + i_d + i) * B + l] = v
            du -= W[(p + L.K) * B + l] * W[(p + occ + i) * B + l] * v
        stop = held & (du * direction > 0.0) & (not is_mrac)
        for i in range(nd):
            v = W[(dzo + i_d + i) * B + l]
            W[(dzo + i_d + i) * B + l] = 0.0 if stop else v
        ctrl.lane_outputs(W, R, k, l, cmd, u, rate2, monitor, dzo, L.state_size(n, nd, nth), B)


@njit(inline="always")
def _controller_rows(offs):
    """The rows :data:`l1hsv.autopilot.cascade.LANE_ROWS` names, from :func:`offsets`."""
    return (offs.zt, offs.cmd, offs.y, offs.ud, offs.flags, offs.ub, offs.aux, offs.xm,
            offs.sig, offs.ap)


@kernel
def _cascade(W, code, monitor):
    """The autopilot of every lane (:func:`l1hsv.autopilot.cascade.cascade_deriv`) at the
    states of the rows of zt into the rows of dz: altitude, flight-path and speed loops, the
    structural filter on the pitch measurement, the pitch loop and the servo."""
    numba.literally(code)
    numba.literally(monitor)
    n_modes, nx, nz, ccode = E._layout(code)
    end, (op_, og, ov, oa_, of), sp, sg, sv, sa = ctrl.layout(ccode, nx)
    offs = offsets(code)
    oz, odz, oxm, opf = offs.zt, offs.dz, offs.xm, offs.pf
    _law(W, code, 3, monitor)
    _law(W, code, 1, monitor)
    _law(W, code, 2, monitor)
    # the sensor filter on the pitch measurement (sections alike in every lane)
    ctrl.lane_pitch_measured(W, _controller_rows(offs), B)
    k = of
    for i in range(int(W[opf * B])):
        b = opf + 1 + ctrl.SECTION_WIDTH * i
        ch = 0 if W[b * B] == 0.0 else 1
        second = W[(b + 1) * B] == 2.0
        for l in range(B):
            w, c1, c2 = W[(b + 2) * B + l], W[(b + 3) * B + l], W[(b + 4) * B + l]
            b0, a1 = W[(b + 5) * B + l], W[(b + 6) * B + l]
            u = W[(oxm + ch) * B + l]
            s1 = W[(oz + k) * B + l]
            if second:
                s2 = W[(oz + k + 1) * B + l]
                y = c1 * s1 + c2 * s2 + b0 * u
                W[(odz + k) * B + l] = w * s2
                W[(odz + k + 1) * B + l] = w * (u - s1) - a1 * s2
            else:
                y = c1 * s1 + b0 * u
                W[(odz + k) * B + l] = w * (u - s1)
            W[(oxm + ch) * B + l] = y
        k += 2 if second else 1
    _law(W, code, 0, monitor)


@kernel
def _deriv(W, Dl, HIST, UDl, t, code, left, monitor, blocks, same_cmd):
    """dz/dt of every lane's closed loop at ``t``: states at the rows of zt, derivative to
    the rows of dz (fixed rows: every offset a constant; the integrator copies in and out).
    The scalar pre-pass, the controller, the plant."""
    numba.literally(code)
    numba.literally(monitor)
    _prepass(W, Dl, HIST, UDl, t, code, left, blocks, same_cmd)
    _cascade(W, code, monitor)
    _plant(W, code)


@kernel
def _eval(W, Dl, HIST, UDl, t, code, left, monitor, blocks, same_cmd):
    """:func:`_deriv` on the states at rows z (copied into its fixed rows zt)."""
    numba.literally(code)
    numba.literally(monitor)
    offs = offsets(code)
    nz = E._layout(code)[2]
    for i in range(nz * B):
        W[offs.zt * B + i] = W[offs.z * B + i]
    _deriv(W, Dl, HIST, UDl, t, code, left, monitor, blocks, same_cmd)


# ---- the integrator, in lanes ------------------------------------------------------------
@njit(inline="always")
def _stage(W, oz, ozt, oacc, odz, h, w, nz):
    """After a stage's derivative (rows ``odz``): the sum of the stages so far into rows
    ``oacc`` (``w`` times the derivative added; the first stage, ``w = 0``, sets it) and the
    next stage's state ``zt = z + h * dz``. The sum is formed in the order of the single-run
    step, ``((k1 + 2 k2) + 2 k3) + k4``, so the results are the same bit for bit."""
    for i in range(nz * B):
        d = W[odz * B + i]
        W[oacc * B + i] = d if w == 0.0 else W[oacc * B + i] + w * d
        W[ozt * B + i] = W[oz * B + i] + h * d


@kernel
def _integrate(W, Dl, HIST, UDl, dt, n_steps, log_every, TL, ZL, AL, NL, OUT, live,
               pending, blocks, same_cmd, tb, code):
    """The stepping of :func:`run_lanes_compiled` on preallocated arrays: the loop of
    :func:`l1hsv.sim.engine._integrate` for every lane, ``live[lane]`` 1 while a lane runs.
    Fills the logs ``TL[lane]``, ``ZL[lane]``, ``AL[lane]`` (variable-major: ``ZL[lane, i,
    row]``, as the single loop's), the rows logged ``NL[lane]`` and
    ``OUT[lane] = [status, fail_step, fail_index, clip_count, stiff_step, max_rate_dt]``."""
    numba.literally(code)
    n_modes, nx, nz, ccode = E._layout(code)
    (oz, ok1, ozt, oz0, om, orr, otr, oair, orc, oy, oud, ofl, oub, oaux, oxm, osig,
     op, oc, oap, odes, opf, odz, ocl, oout, obz, oenv) = offsets(code)
    end, (op_, og, ov, oa_, of), sp, sg, sv, sa = ctrl.layout(ccode, nx)
    n_log_rows = TL.shape[1]
    delays = False
    for lane in range(B):
        if HIST[lane, 0] > 0.0:
            delays = True
    if delays:                           # the delay lines hold the outputs at 0 before 0
        _eval(W, Dl, HIST, UDl, 0.0, code, False, True, blocks, same_cmd)
        for lane in range(B):
            hist = HIST[lane]
            if hist[0] > 0.0:
                E.fill_outputs(hist, W[(oaux + ctrl.AUX_T) * B + lane],
                               W[(oaux + ctrl.AUX_DE_CMD) * B + lane])
    _eval(W, Dl, HIST, UDl, 0.0, code, False, True, blocks, same_cmd)
    n_live = 0
    for lane in range(B):
        TL[lane, 0] = 0.0
        for i in range(nz):
            ZL[lane, i, 0] = W[(oz + i) * B + lane]
        for i in range(E.N_AUX):
            AL[lane, i, 0] = W[(oaux + i) * B + lane]
        NL[lane] = 1
        OUT[lane, 0] = E.STATUS_OK
        OUT[lane, 1] = n_steps
        OUT[lane, 2] = -1
        OUT[lane, 3] = 0.0
        OUT[lane, 4] = -1
        OUT[lane, 5] = 0.0
        pending[lane] = -1
        n_live += live[lane]
    ib = 0
    nb = tb.size
    h_ = 0.0
    for step in range(1, n_steps + 1):
        if n_live == 0:
            break
        t0 = (step - 1) * dt
        t1 = step * dt
        while ib < nb and tb[ib] <= t0:
            ib += 1
        a = t0
        while True:                      # split the step at breakpoints strictly inside it
            b, h_, ib = E.split_step(tb, ib, a, t0, t1, dt)
            h2 = 0.5 * h_
            _eval(W, Dl, HIST, UDl, a, code, False, True, blocks, same_cmd)
            for lane in range(B):
                if not live[lane]:
                    continue
                rdt = W[(oaux + ctrl.AUX_RATE) * B + lane] * h_
                if a == t0:
                    row = pending[lane]
                    if row >= 0:
                        for i in range(E.N_AUX):
                            AL[lane, i, row] = W[(oaux + i) * B + lane]
                    if HIST[lane, 0] > 0.0:
                        E.record_outputs(HIST[lane], step, W[(oaux + ctrl.AUX_T) * B + lane],
                                         W[(oaux + ctrl.AUX_DE_CMD) * B + lane])
                if rdt > OUT[lane, 5]:
                    OUT[lane, 5] = rdt
                if rdt > E.STIFF_LIMIT and OUT[lane, 4] < 0:
                    OUT[lane, 4] = step
            # the stages' sum in rows ok1, the stage state in rows ozt: no copies in or out
            _stage(W, oz, ozt, ok1, odz, h2, 0.0, nz)
            _deriv(W, Dl, HIST, UDl, a + h2, code, False, False, blocks, same_cmd)
            _stage(W, oz, ozt, ok1, odz, h2, 2.0, nz)
            _deriv(W, Dl, HIST, UDl, a + h2, code, False, False, blocks, same_cmd)
            _stage(W, oz, ozt, ok1, odz, h_, 2.0, nz)
            _deriv(W, Dl, HIST, UDl, b, code, True, False, blocks, same_cmd)
            h6 = h_ / 6.0
            for i in range(nz * B):
                W[oz * B + i] = W[oz * B + i] + h6 * (W[ok1 * B + i] + W[odz * B + i])
            rare = _rare(W, oz, obz, nz)     # subnormal: zero; the first non-finite state
            for lane in range(B):
                bad = int(W[obz * B + lane]) if rare else -1
                if bad >= 0 and live[lane]:
                    OUT[lane, 0] = E.STATUS_NONFINITE
                    OUT[lane, 1] = step
                    OUT[lane, 2] = bad
                    live[lane] = 0
                    n_live -= 1
                if bad >= 0:             # failed lanes go on from their start, unlogged
                    for i in range(nz):
                        W[(oz + i) * B + lane] = W[(oz0 + i) * B + lane]
            if b >= t1:
                break
            a = b
        # after the step: the estimates back into their sets, the envelope, the log
        explicit = False
        for l in range(B):
            W[ocl * B + l] = 0.0
        _clip(W, oz + op_, odes[0], sp[0], sp[2], ocl)
        _clip(W, oz + og, odes[1], sg[0], sg[2], ocl)
        _clip(W, oz + ov, odes[2], sv[0], sv[2], ocl)
        _clip(W, oz + oa_, odes[3], sa[0], sa[2], ocl)
        _outside(W, oz, oout, oenv, n_modes)
        for lane in range(B):
            if not live[lane]:
                continue
            OUT[lane, 3] += W[ocl * B + lane]
            pending[lane] = -1
            outside = int(W[oout * B + lane])
            if (step % log_every == 0 or step == n_steps or outside >= 0) \
                    and NL[lane] < n_log_rows:
                row = NL[lane]
                TL[lane, row] = t1
                for i in range(nz):
                    ZL[lane, i, row] = W[(oz + i) * B + lane]
                if outside >= 0 or step == n_steps:
                    explicit = True
                    pending[lane] = -2 - row     # filled below
                else:
                    pending[lane] = row
                NL[lane] = row + 1
            if outside >= 0:
                OUT[lane, 0] = E.STATUS_ENVELOPE
                OUT[lane, 1] = step
                OUT[lane, 2] = outside
        if explicit:                     # no next step for these lanes: evaluate them here
            _eval(W, Dl, HIST, UDl, t1, code, False, True, blocks, same_cmd)
            for lane in range(B):
                if pending[lane] <= -2:
                    row = -2 - pending[lane]
                    for i in range(E.N_AUX):
                        AL[lane, i, row] = W[(oaux + i) * B + lane]
                    pending[lane] = -1
        for lane in range(B):
            if live[lane] and OUT[lane, 0] != E.STATUS_OK:
                live[lane] = 0
                n_live -= 1
                for i in range(nz):
                    W[(oz + i) * B + lane] = W[(oz0 + i) * B + lane]


@njit(inline="always")
def _rare(W, oz, obz, nz):
    """The rare values after a step, as :func:`l1hsv.sim.engine._rk4` treats them: whether any
    lane holds a subnormal or non-finite state (one vectorised pass); if so, subnormal states
    set to zero and each lane's first non-finite state in row ``obz`` (-1: none)."""
    count = 0
    for i in range(nz * B):
        v = W[oz * B + i]
        a = abs(v)
        count += 1 if ((a < E.TINY) & (v != 0.0)) | (not a <= E.HUGE) else 0
    if count == 0:
        return False
    for lane in range(B):
        bad = -1
        for i in range(nz):
            v = W[(oz + i) * B + lane]
            if not E.TINY <= abs(v) <= E.HUGE:
                if v == 0.0:
                    pass
                elif abs(v) < E.TINY:
                    W[(oz + i) * B + lane] = 0.0
                elif bad < 0:
                    bad = i
        W[obz * B + lane] = bad
    return True


@njit(inline="always")
def _clip(W, zo, p, n, nth, ocl):
    """:func:`l1hsv.l1.core.l1_clip_at` of one loop in every lane (the projection laws); adds
    the clips to row ``ocl``."""
    i_si = L.state_offsets(n, nth)[1]
    if nth == 1:
        _clip_row(W, zo + n, p + L.TH_MAX, -1.0, p + L.TH_MAX, ocl)
    else:
        for lane in range(B):
            th_max = W[(p + L.TH_MAX) * B + lane]
            nrm2 = 0.0
            for i in range(nth):
                v = W[(zo + n + i) * B + lane]
                nrm2 += v * v
            if nrm2 > th_max * th_max:
                s = th_max / np.sqrt(nrm2)
                for i in range(nth):
                    W[(zo + n + i) * B + lane] *= s
                W[ocl * B + lane] += 1.0
    _clip_row(W, zo + i_si, p + L.SI_B, -1.0, p + L.SI_B, ocl)
    _clip_row(W, zo + i_si + 1, p + L.OM_LO, 1.0, p + L.OM_HI, ocl)


@njit(inline="always")
def _clip_row(W, row, olo, slo, ohi, ocl):
    """Row ``row`` put into [slo * W[olo], W[ohi]] in every lane
    (:func:`l1hsv.l1.projection.clip_interval`), the clips counted in row ``ocl``."""
    for l in range(B):
        v = W[row * B + l]
        lo = slo * W[olo * B + l]
        hi = W[ohi * B + l]
        W[row * B + l] = hi if v > hi else (lo if v < lo else v)
        W[ocl * B + l] += 1.0 if (v > hi) | (v < lo) else 0.0


@njit(inline="always")
def _outside(W, oz, oout, oenv, n_modes):
    """:func:`l1hsv.sim.engine._outside` in every lane: the first state outside the envelope
    (rows ``oenv``) in row ``oout`` (-1: none)."""
    for l in range(B):
        v = W[(oz + VK.V) * B + l]
        h = W[(oz + VK.H) * B + l]
        ang = W[(oenv + E.E_ANG) * B + l]
        k = -1.0
        k = float(VK.V) if (k < 0) & (not (W[(oenv + E.E_VMIN) * B + l] <= v
                                           <= W[(oenv + E.E_VMAX) * B + l])) else k
        k = float(VK.H) if (k < 0) & (not (W[(oenv + E.E_HMIN) * B + l] <= h
                                           <= W[(oenv + E.E_HMAX) * B + l])) else k
        k = float(VK.GAMMA) if (k < 0) & (abs(W[(oz + VK.GAMMA) * B + l]) > ang) else k
        k = float(VK.THETA) if (k < 0) & (abs(W[(oz + VK.THETA) * B + l]) > ang) else k
        k = float(VK.Q) if (k < 0) & (abs(W[(oz + VK.Q) * B + l]) > W[(oenv + E.E_Q) * B + l]) \
            else k
        k = float(VK.DE) if (k < 0) & (abs(W[(oz + VK.DE) * B + l])
                                       > W[(oenv + E.E_DE) * B + l]) else k
        W[oout * B + l] = k
    for i in range(n_modes):
        for l in range(B):
            k = W[oout * B + l]
            far = abs(W[(oz + VK.XI0 + i) * B + l]) > W[(oenv + E.E_XI) * B + l]
            W[oout * B + l] = float(VK.XI0 + i) if (k < 0) & far else k


@njit
def run_lanes_compiled(Z0, Dl, ENV, live, dt, n_steps, log_every, code):
    """:func:`l1hsv.sim.engine.run_closed_loop` for :data:`B` lanes at once: ``Z0`` (B x nz),
    ``Dl`` (B x len(D), one data vector per lane, of equal :func:`lane_key`),
    ``ENV`` (B x 8), ``live`` (B, 1 for the lanes to run and log). Returns (TL, ZL, AL, NL,
    OUT): per lane the times, states and aux outputs logged (``ZL[lane].T`` and ``AL[lane].T``
    are the single loop's ``Z`` and ``AUX``), the rows logged and
    ``[status, fail_step, fail_index, clip_count, stiff_step, max_rate_dt]``."""
    numba.literally(code)
    n_modes, nx, nz, ccode = E._layout(code)
    offs = offsets(code)
    op, oc = offs.p, offs.c
    D0 = Dl[0]
    pa, pb = int(D0[E.D_P]), int(D0[E.D_P + 1])
    ca, cb = int(D0[E.D_C]), int(D0[E.D_C + 1])
    W = np.zeros((oc + cb - ca) * B)
    for lane in range(B):
        for k in range(pb - pa):
            W[(op + k) * B + lane] = Dl[lane, pa + k]
        for k in range(cb - ca):
            W[(oc + k) * B + lane] = Dl[lane, ca + k]
        for i in range(nz):
            W[(offs.z + i) * B + lane] = Z0[lane, i]
            W[(offs.z0 + i) * B + lane] = Z0[lane, i]
    blocks = ((int(D0[E.D_CT]), int(D0[E.D_CT + 1])), (int(D0[E.D_CV]), int(D0[E.D_CV + 1])),
              (int(D0[E.D_CO]), int(D0[E.D_CO + 1])), (int(D0[E.D_SN]), int(D0[E.D_SN + 1])),
              (int(D0[E.D_ATM]), int(D0[E.D_ATM + 1])))
    tb = D0[int(D0[E.D_TB]):int(D0[E.D_TB + 1])].copy()
    same_cmd = True
    for lane in range(1, B):
        for k in range(blocks[0][0], blocks[2][1]):
            if Dl[lane, k] != D0[k]:
                same_cmd = False
    for lane in range(B):
        for k in range(8):
            W[(offs.env + k) * B + lane] = ENV[lane, k]
    hl = 2
    for lane in range(B):
        hist = E.new_history(Dl[lane, blocks[3][0]:blocks[3][1]], dt)
        hl = max(hl, hist.size)
    HIST = np.zeros((B, hl))
    for lane in range(B):
        hist = E.new_history(Dl[lane, blocks[3][0]:blocks[3][1]], dt)
        HIST[lane, :hist.size] = hist
    UDl = np.zeros((B, 2))
    n_log = n_steps // log_every + 1
    TL = np.empty((B, n_log + 1))
    ZL = np.empty((B, nz, n_log + 1))
    AL = np.empty((B, E.N_AUX, n_log + 1))
    NL = np.zeros(B, dtype=np.int64)
    OUT = np.zeros((B, 6))
    lv = live.copy()
    _integrate(W, Dl, HIST, UDl, dt, n_steps, log_every, TL, ZL, AL, NL, OUT, lv,
               np.zeros(B, dtype=np.int64), blocks, same_cmd, tb, code)
    return TL, ZL, AL, NL, OUT


@functools.cache
def runner(code: int):
    """:func:`run_lanes_compiled` with ``code`` bound (as :func:`l1hsv.sim.engine.runner`)."""
    @njit
    @named_for(code)
    def run(Z0, Dl, ENV, live, dt, n_steps, log_every):
        return run_lanes_compiled(Z0, Dl, ENV, live, dt, n_steps, log_every, code)

    return run
