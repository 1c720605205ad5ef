"""The compiled closed loop: plant + servo + four L1 loops in one fixed-step RK4 loop.

Everything the loop needs arrives as plain arrays packed at one boundary
(:func:`l1hsv.sim.simulate.pack_autopilot`): the vehicle's ``P`` and atmosphere table, each L1
loop's packed design, the autopilot vector ``ap`` (layout below) and the command tables,
concatenated by :func:`pack_data` into one vector ``D`` whose first entries are the blocks'
offsets (the derivative is called four times per step, and numba passes every array argument
as seven machine words: one vector instead of ten cuts that cost). The state ``z`` is
``[plant x, pitch L1, gamma L1, velocity L1, altitude L1]``.

Per derivative evaluation, outer to inner (each loop's control signal is a function of its own
filter state only, D(s) being strictly proper, so there is no algebraic loop):

1. commands gamma_c(t), V_c(t), h_c(t): piecewise-linear tables (a step is two breakpoints at
   one time; at that time the later value holds);
2. altitude loop (only when ``ap[OUTER_ALT] = 1``): x = s_x (h - h*), r = s_x (h_c - h*) ->
   gamma_cmd = gamma* + k x + s u; otherwise gamma_cmd = gamma_c(t) and its state is frozen;
3. flight-path loop: x = gamma - gamma*, r = gamma_cmd - gamma* -> theta_cmd;
4. speed loop: x = V - V*, r = V_c - V* -> thrust T;
5. pitch loop: x = [theta - theta*, q], r = theta_cmd - theta* -> delta_e_cmd;
6. servo: M_a = M_a* + J (omega^2 (delta_e_cmd - delta_e) - 2 zeta omega delta_e');
7. the vehicle's equations of motion with u = [T, M_a].

Each outer loop's state is its deviation times a unit factor ``s_x`` (``ap[A_SXG]``, ...: e.g.
1e-3 for an altitude loop in km). Commands are clipped to the limits in ``ap``; a loop whose
command is clipped drives its predictor and adaptive laws with the clipped signal (what the
plant receives) and holds its filter while it would push further into the limit (anti-windup).
After each step
every L1 state is put back into its projection sets (:func:`l1hsv.l1.core.l1_clip`), counted.

Sizes and offsets (the number of modes, each loop's sizes and place in ``z``) come from the
structure code (:func:`structure_code`), a numba literal: the kernels are compiled once per
structure with all of them constants. ``ap`` records the offsets too; packing checks that they
agree with the code, since the compiled loop indexes without bounds checks.
"""

from __future__ import annotations

import functools

import numba
import numpy as np

from l1hsv._numba import kernel, njit
from l1hsv.errors import ParameterError
from l1hsv.l1.core import l1_clip_at, l1_control_at, l1_deriv_applied_at, l1_filter_hold_at
from l1hsv.vehicle.kernel import DDE, DE, GAMMA, THETA, XI0, H, Q, V, vehicle_rhs_sized

# ---- autopilot vector layout ------------------------------------------------------------------
(A_H0, A_V0, A_G0, A_TH0, A_DE0, A_T0, A_MA0,
 A_KP_TH, A_KP_Q, A_SP, A_KG, A_SG, A_KV, A_SV, A_KH, A_SH,
 A_WS, A_ZS, A_JS, A_DEMAX, A_TMIN, A_TMAX, A_THMAX, A_GMAX, A_OUTER_ALT,
 A_NX, A_OFF_P, A_OFF_G, A_OFF_V, A_OFF_A, A_NZ, A_SXG, A_SXV, A_SXH) = range(34)
N_AP = 34

#: aux outputs logged beside the state
AUX_NAMES = ("gamma_cmd", "theta_cmd", "delta_e_cmd", "V_cmd", "h_cmd", "T", "M_a",
             "u_altitude", "u_gamma", "u_velocity", "u_pitch")
N_AUX = len(AUX_NAMES)

# ---- envelope vector layout (divergence detection) --------------------------------------------
E_VMIN, E_VMAX, E_HMIN, E_HMAX, E_ANG, E_Q, E_DE, E_XI = range(8)

STATUS_OK, STATUS_NONFINITE, STATUS_ENVELOPE = 0, 1, 2

# ---- data vector layout: D[i] is the offset of block i, D[N_BLOCKS] the end ------------------
(D_P, D_ATM, D_PP, D_PG, D_PV, D_PA, D_AP, D_CT, D_CV, D_CO) = range(10)
N_BLOCKS = 10


def pack_data(P, atm, l1, ap, ct, cv, co) -> np.ndarray:
    """One float vector holding every block the compiled loop reads (header: offsets)."""
    blocks = [P, atm, *l1, ap, ct, cv, co]
    assert len(blocks) == N_BLOCKS
    sizes = [np.asarray(b).size for b in blocks]
    offs = np.cumsum([N_BLOCKS + 1, *sizes])
    D = np.concatenate([offs.astype(float), *(np.asarray(b, dtype=float).ravel()
                                              for b in blocks)])
    D.setflags(write=False)
    return D


@njit(inline="always")
def scratch_size(n_modes):
    """Length of the derivative's work vector: the mass matrix's right-hand side, two buffers."""
    return 4 + n_modes + 4 + 2


@njit(inline="always")
def _block(D, i):
    return D[int(D[i]):int(D[i + 1])]


# ---- structure code: the closed loop's sizes as one compile-time constant ----------------------
#: The fields of :func:`structure_code`, 4 bits each (values 1..15).
STRUCTURE_FIELDS = ("n_modes",
                    *(f"{loop}_{k}" for loop in ("pitch", "gamma", "velocity", "altitude")
                      for k in ("n", "nd", "n_theta")))


def structure_code(n_modes: int, loop_sizes) -> int:
    """The closed loop's sizes as one integer: the number of modes, then (state size, filter
    order, size of theta) of the pitch, flight-path, speed and altitude loops, 4 bits each.

    The compiled kernels take it as a numba *literal* (``numba.literally``): each structure is
    compiled (and cached) once, with every loop length and state offset a constant, so LLVM
    unrolls the small loops over modes and loop states (measured: the vehicle's right-hand
    side 121 -> 91 ns per evaluation)."""
    fields = [n_modes, *(int(v) for sz in loop_sizes for v in sz)]
    if len(fields) != len(STRUCTURE_FIELDS):
        raise ParameterError("structure", f"needs {len(STRUCTURE_FIELDS)} sizes, got "
                             f"{len(fields)}")
    code = 0
    for k, (name, v) in enumerate(zip(STRUCTURE_FIELDS, fields, strict=True)):
        if not 1 <= v <= 15:
            raise ParameterError(name, f"the compiled simulator takes sizes 1..15, got {v}")
        code |= v << (4 * k)
    return code


@njit(inline="always")
def _field(code, k):
    return (code >> (4 * k)) & 15


@njit(inline="always")
def _layout(code):
    """Sizes and offsets from a structure code: (n_modes, nz, (op, og, ov, oa), and the sizes
    (n, nd, n_theta) of the pitch, flight-path, speed and altitude loops)."""
    n_modes = _field(code, 0)
    sp = (_field(code, 1), _field(code, 2), _field(code, 3))
    sg = (_field(code, 4), _field(code, 5), _field(code, 6))
    sv = (_field(code, 7), _field(code, 8), _field(code, 9))
    sa = (_field(code, 10), _field(code, 11), _field(code, 12))
    op = 7 + 2 * n_modes
    og = op + sp[0] + sp[2] + 2 + sp[1]
    ov = og + sg[0] + sg[2] + 2 + sg[1]
    oa = ov + sv[0] + sv[2] + 2 + sv[1]
    nz = oa + sa[0] + sa[2] + 2 + sa[1]
    return n_modes, nz, (op, og, ov, oa), sp, sg, sv, sa


@njit(inline="always")
def interp_command(t, ct, cv, lo, hi):
    """Piecewise-linear table lookup on ``ct[lo:hi]`` (last breakpoint <= t wins ties)."""
    if t <= ct[lo]:
        return cv[lo]
    if t >= ct[hi - 1]:
        return cv[hi - 1]
    a, b = lo, hi - 1            # invariant: ct[a] <= t < ct[b]
    while b - a > 1:
        m = (a + b) // 2
        if ct[m] <= t:
            a = m
        else:
            b = m
    t0, t1 = ct[a], ct[a + 1]
    if t1 <= t0:
        return cv[a + 1]
    f = (t - t0) / (t1 - t0)
    return (1.0 - f) * cv[a] + f * cv[a + 1]


@njit
def _clamp(v, lo, hi):
    if v < lo:
        return lo
    if v > hi:
        return hi
    return v


@njit(inline="always")
def _limited_loop(z, o, p, sz, xm, r, nominal, s, lo, hi, dz):
    """One loop (sizes ``sz``): its L1 signal u, the physical command ``nominal + s u`` clipped
    to [lo, hi], and the loop's derivative driven by the signal the plant really gets (the
    clipped one), with the filter held while it would push further into the limit
    (anti-windup)."""
    n, nd, nth = sz
    u = l1_control_at(z, o, p, n, nd, nth)
    raw = nominal + s * u
    cmd = _clamp(raw, lo, hi)
    l1_deriv_applied_at(z, o, xm, r, p, dz, u if cmd == raw else (cmd - nominal) / s, n, nd,
                        nth)
    if cmd != raw:
        l1_filter_hold_at(dz, o, p, (1.0 if raw > cmd else -1.0) * (1.0 if s > 0 else -1.0),
                          n, nd, nth)
    return cmd, u


@kernel
def closed_loop_deriv(t, z, D, dz, aux, M, ws, code):
    """dz/dt of the whole closed loop; fills ``aux`` (see :data:`AUX_NAMES`). ``D`` from
    :func:`pack_data`, ``code`` from :func:`structure_code` (compiled once per value); work
    arrays ``M`` (N x N, N = 4 + n_modes) and ``ws`` (:func:`scratch_size` entries)."""
    numba.literally(code)
    n_modes, nz, (op, og, ov, oa), sp, sg, sv, sa = _layout(code)
    P, atm, ap = _block(D, D_P), _block(D, D_ATM), _block(D, D_AP)
    pp, pg, pv, pa = _block(D, D_PP), _block(D, D_PG), _block(D, D_PV), _block(D, D_PA)
    ct, cv, co = _block(D, D_CT), _block(D, D_CV), _block(D, D_CO)
    N = 4 + n_modes
    zb = ws[:N]
    xm = ws[N:N + 4]
    ub = ws[N + 4:N + 6]
    h, Vt, gam, th, q, de, dde = z[H], z[V], z[GAMMA], z[THETA], z[Q], z[DE], z[DDE]
    g_c = interp_command(t, ct, cv, int(co[0]), int(co[1]))
    v_c = interp_command(t, ct, cv, int(co[1]), int(co[2]))
    h_c = interp_command(t, ct, cv, int(co[2]), int(co[3]))

    # altitude loop -> gamma command
    g0, gmax = ap[A_G0], ap[A_GMAX]
    xm[0] = ap[A_SXH] * (h - ap[A_H0])
    if ap[A_OUTER_ALT] != 0.0:
        gam_cmd, u_a = _limited_loop(z, oa, pa, sa, xm, ap[A_SXH] * (h_c - ap[A_H0]),
                                     g0 + ap[A_KH] * xm[0], ap[A_SH], g0 - gmax, g0 + gmax, dz)
    else:
        u_a = 0.0
        for i in range(oa, nz):
            dz[i] = 0.0
        gam_cmd = _clamp(g_c, g0 - gmax, g0 + gmax)

    # flight-path loop -> pitch command
    th0, thmax = ap[A_TH0], ap[A_THMAX]
    xm[0] = ap[A_SXG] * (gam - g0)
    th_cmd, u_g = _limited_loop(z, og, pg, sg, xm, ap[A_SXG] * (gam_cmd - g0),
                                th0 + ap[A_KG] * xm[0], ap[A_SG], th0 - thmax, th0 + thmax, dz)

    # speed loop -> thrust
    xm[0] = ap[A_SXV] * (Vt - ap[A_V0])
    T, u_v = _limited_loop(z, ov, pv, sv, xm, ap[A_SXV] * (v_c - ap[A_V0]),
                           ap[A_T0] + ap[A_KV] * xm[0], ap[A_SV], ap[A_TMIN], ap[A_TMAX], dz)

    # pitch loop -> elevator command
    xm[0] = th - th0
    xm[1] = q
    de_cmd, u_p = _limited_loop(z, op, pp, sp, xm, th_cmd - th0,
                                ap[A_DE0] + ap[A_KP_TH] * xm[0] + ap[A_KP_Q] * xm[1], ap[A_SP],
                                -ap[A_DEMAX], ap[A_DEMAX], dz)

    # servo -> actuator moment
    w_s = ap[A_WS]
    Ma = ap[A_MA0] + ap[A_JS] * (w_s * w_s * (de_cmd - de) - 2.0 * ap[A_ZS] * w_s * dde)

    ub[0] = T
    ub[1] = Ma
    vehicle_rhs_sized(z, ub, P, atm, dz, M, zb, n_modes)   # the first nx entries only

    aux[0] = gam_cmd
    aux[1] = th_cmd
    aux[2] = de_cmd
    aux[3] = v_c
    aux[4] = h_c
    aux[5] = T
    aux[6] = Ma
    aux[7] = u_a
    aux[8] = u_g
    aux[9] = u_v
    aux[10] = u_p


def check_structure(D, code, nz) -> None:
    """Raise :class:`~l1hsv.errors.ParameterError` unless the data vector ``D``, a state of size
    ``nz`` and the structure ``code`` describe the same loop (the compiled kernels index by the
    code's constants without bounds checks)."""
    from l1hsv.l1 import layout as L
    from l1hsv.vehicle.kernel import P_N

    n_modes, nz_code, _, *sizes = _layout(code)
    if int(nz) != nz_code:
        raise ParameterError("z", f"has {int(nz)} states; structure code {code} needs {nz_code}")
    if int(_block(D, D_P)[P_N]) != n_modes:
        raise ParameterError("D", f"holds a vehicle with {int(_block(D, D_P)[P_N])} modes; "
                                  f"structure code {code} has {n_modes}")
    for name, blk, sz in zip(("pitch", "gamma", "velocity", "altitude"),
                             (D_PP, D_PG, D_PV, D_PA), sizes, strict=True):
        p = _block(D, blk)
        got = (int(p[L.N]), int(p[L.ND]), int(p[L.NTH]))
        if got != tuple(sz):
            raise ParameterError(f"D.{name}", f"design sizes (n, nd, n_theta) {got}; structure "
                                              f"code {code} has {tuple(sz)}")


@functools.cache
def _bound_deriv(code: int):
    """A compiled wrapper of :func:`closed_loop_deriv` with ``code`` a constant (one per code)."""
    @njit(cache=False)
    def deriv(t, z, D, dz, aux, M, ws):
        closed_loop_deriv(t, z, D, dz, aux, M, ws, code)

    return deriv


def closed_loop_rhs(D, code):
    """``f(t, z) -> dz/dt``: the compiled derivative as a Python function (for adaptive
    solvers such as ``scipy.integrate.solve_ivp``; ``D`` and ``code`` as for
    :func:`run_closed_loop`, checked by :func:`check_structure`). Called from Python,
    :func:`closed_loop_deriv` would re-dispatch on the literal ``code`` at every call; this binds
    ``code`` as a compile-time constant in a small compiled wrapper, once per code."""
    n_modes, nz = _field(code, 0), _layout(code)[1]
    check_structure(D, code, nz)
    ws = np.empty(scratch_size(n_modes))
    M = np.empty((4 + n_modes, 4 + n_modes))
    aux = np.empty(N_AUX)
    deriv = _bound_deriv(code)

    def f(t, z):
        z = np.ascontiguousarray(z, dtype=float)
        if z.shape != (nz,):
            raise ParameterError("z", f"must have shape ({nz},), got {z.shape}")
        dz = np.empty(nz)
        deriv(t, z, D, dz, aux, M, ws)
        return dz

    return f


@njit(inline="always")
def _outside(z, env, n_modes):
    """Index of the first state outside the envelope, or -1."""
    if not (env[E_VMIN] <= z[V] <= env[E_VMAX]):
        return V
    if not (env[E_HMIN] <= z[H] <= env[E_HMAX]):
        return H
    if abs(z[GAMMA]) > env[E_ANG]:
        return GAMMA
    if abs(z[THETA]) > env[E_ANG]:
        return THETA
    if abs(z[Q]) > env[E_Q]:
        return Q
    if abs(z[DE]) > env[E_DE]:
        return DE
    for i in range(n_modes):
        if abs(z[XI0 + i]) > env[E_XI]:
            return XI0 + i
    return -1


@functools.cache
def runner(code: int):
    """:func:`run_closed_loop` with ``code`` bound: ``runner(code)(z0, dt, n_steps, log_every,
    D, env)``. A compiled wrapper holding ``code`` as a constant (numba caches it on disk per
    value), so that a call from Python goes straight to the specialisation instead of
    re-dispatching on the literal (about 12 ms a call). Inputs are trusted: check them with
    :func:`check_structure` (``simulate`` packs them consistently)."""
    @njit
    def run(z0, dt, n_steps, log_every, D, env):
        return run_closed_loop(z0, dt, n_steps, log_every, D, env, code)

    return run


@njit
def run_closed_loop(z0, dt, n_steps, log_every, D, env, code):
    """Fixed-step RK4 from t = 0 (``D`` from :func:`pack_data`, ``code`` from
    :func:`structure_code`). Returns (TL, Z, AUX, n_logged, status, fail_step, fail_index,
    clip_count): times, states and aux outputs logged every ``log_every`` steps (row 0 is
    t = 0) and at the step where a run leaves its envelope."""
    numba.literally(code)
    nz = z0.size
    n_modes = _field(code, 0)
    n_log = n_steps // log_every + 1
    TL = np.empty(n_log + 1)
    Z = np.empty((n_log + 1, nz))
    AUX = np.empty((n_log + 1, N_AUX))
    z = z0.copy()
    work = np.empty((5, nz))
    n_logged, status, fail_step, fail_index, clips = _integrate(
        z, dt, n_steps, log_every, D, env, TL, Z, AUX, work, np.empty(N_AUX),
        np.empty((4 + n_modes, 4 + n_modes)), np.empty(scratch_size(n_modes)), code)
    return TL, Z, AUX, n_logged, status, fail_step, fail_index, clips


@kernel
def _integrate(z, dt, n_steps, log_every, D, env, TL, Z, AUX, work, aux, M, ws, code):
    """The stepping of :func:`run_closed_loop` on preallocated arrays (a kernel: no reference
    counting in the loop). Advances ``z`` in place, fills the logs; returns (n_logged, status,
    fail_step, fail_index, clip_count)."""
    numba.literally(code)
    n_modes, nz, (op, og, ov, oa), sp, sg, sv, sa = _layout(code)
    pp, pg, pv, pa = _block(D, D_PP), _block(D, D_PG), _block(D, D_PV), _block(D, D_PA)
    n_log_rows = TL.size
    k1, k2, k3, k4, zt = work[0], work[1], work[2], work[3], work[4]
    closed_loop_deriv(0.0, z, D, k1, aux, M, ws, code)
    TL[0] = 0.0
    for i in range(nz):
        Z[0, i] = z[i]
    for i in range(N_AUX):
        AUX[0, i] = aux[i]
    n_logged = 1
    clips = 0
    h2 = 0.5 * dt
    h6 = dt / 6.0
    for step in range(1, n_steps + 1):
        t = (step - 1) * dt
        closed_loop_deriv(t, z, D, k1, aux, M, ws, code)
        for i in range(nz):
            zt[i] = z[i] + h2 * k1[i]
        closed_loop_deriv(t + h2, zt, D, k2, aux, M, ws, code)
        for i in range(nz):
            zt[i] = z[i] + h2 * k2[i]
        closed_loop_deriv(t + h2, zt, D, k3, aux, M, ws, code)
        for i in range(nz):
            zt[i] = z[i] + dt * k3[i]
        closed_loop_deriv(t + dt, zt, D, k4, aux, M, ws, code)
        bad = -1
        for i in range(nz):
            z[i] += h6 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
            if bad < 0 and not np.isfinite(z[i]):
                bad = i
        if bad >= 0:
            return n_logged, STATUS_NONFINITE, step, bad, clips
        clips += l1_clip_at(z, op, pp, sp[0], sp[2])
        clips += l1_clip_at(z, og, pg, sg[0], sg[2])
        clips += l1_clip_at(z, ov, pv, sv[0], sv[2])
        clips += l1_clip_at(z, oa, pa, sa[0], sa[2])
        out = _outside(z, env, n_modes)
        if step % log_every == 0 or out >= 0:
            closed_loop_deriv(step * dt, z, D, zt, aux, M, ws, code)
            if n_logged < n_log_rows:
                TL[n_logged] = step * dt
                for i in range(nz):
                    Z[n_logged, i] = z[i]
                for i in range(N_AUX):
                    AUX[n_logged, i] = aux[i]
                n_logged += 1
        if out >= 0:
            return n_logged, STATUS_ENVELOPE, step, out, clips
    return n_logged, STATUS_OK, n_steps, -1, clips
