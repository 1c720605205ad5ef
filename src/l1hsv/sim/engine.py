"""The compiled closed loop: plant + servo + four L1 loops in one fixed-step RK4 loop.

Everything the loop needs arrives as plain arrays packed at one boundary
(:func:`l1hsv.sim.simulate.pack_autopilot`): the vehicle's ``P`` and atmosphere table, each L1
loop's packed design, the autopilot vector ``ap`` (layout below) and the command tables. The
state ``z`` is ``[plant x, pitch L1, gamma L1, velocity L1, altitude L1]``.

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
"""

from __future__ import annotations

import numpy as np

from l1hsv._numba import kernel, njit
from l1hsv.l1.core import l1_clip_at, l1_control_at, l1_deriv_applied_at, l1_filter_hold_at
from l1hsv.vehicle.kernel import DDE, DE, GAMMA, THETA, XI0, H, Q, V, vehicle_rhs_ws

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


@njit(inline="always")
def _clamp(v, lo, hi):
    if v < lo:
        return lo
    if v > hi:
        return hi
    return v


@njit(inline="always")
def _limited_loop(z, o, p, xm, r, nominal, s, lo, hi, dz):
    """One loop: its L1 signal u, the physical command ``nominal + s u`` clipped to [lo, hi],
    and the loop's derivative driven by the signal the plant really gets (the clipped one), with
    the filter held while it would push further into the limit (anti-windup)."""
    u = l1_control_at(z, o, p)
    raw = nominal + s * u
    cmd = _clamp(raw, lo, hi)
    if cmd == raw:
        l1_deriv_applied_at(z, o, xm, r, p, dz, u)
    else:
        l1_deriv_applied_at(z, o, xm, r, p, dz, (cmd - nominal) / s)
        l1_filter_hold_at(dz, o, p, (1.0 if raw > cmd else -1.0) * (1.0 if s > 0 else -1.0))
    return cmd, u


@kernel
def closed_loop_deriv(t, z, P, atm, pp, pg, pv, pa, ap, ct, cv, co, dz, aux, M, zb, xm, ub):
    """dz/dt of the whole closed loop; fills ``aux`` (see :data:`AUX_NAMES`)."""
    op, og, ov, oa, nz = (int(ap[A_OFF_P]), int(ap[A_OFF_G]), int(ap[A_OFF_V]),
                          int(ap[A_OFF_A]), int(ap[A_NZ]))
    h, Vt, gam, th, q, de, dde = z[H], z[V], z[GAMMA], z[THETA], z[Q], z[DE], z[DDE]
    g_c = interp_command(t, ct, cv, int(co[0]), int(co[1]))
    v_c = interp_command(t, ct, cv, int(co[1]), int(co[2]))
    h_c = interp_command(t, ct, cv, int(co[2]), int(co[3]))

    # altitude loop -> gamma command
    g0, gmax = ap[A_G0], ap[A_GMAX]
    xm[0] = ap[A_SXH] * (h - ap[A_H0])
    if ap[A_OUTER_ALT] != 0.0:
        gam_cmd, u_a = _limited_loop(z, oa, pa, xm, ap[A_SXH] * (h_c - ap[A_H0]),
                                     g0 + ap[A_KH] * xm[0], ap[A_SH], g0 - gmax, g0 + gmax, dz)
    else:
        u_a = 0.0
        for i in range(oa, nz):
            dz[i] = 0.0
        gam_cmd = _clamp(g_c, g0 - gmax, g0 + gmax)

    # flight-path loop -> pitch command
    th0, thmax = ap[A_TH0], ap[A_THMAX]
    xm[0] = ap[A_SXG] * (gam - g0)
    th_cmd, u_g = _limited_loop(z, og, pg, xm, ap[A_SXG] * (gam_cmd - g0),
                                th0 + ap[A_KG] * xm[0], ap[A_SG], th0 - thmax, th0 + thmax, dz)

    # speed loop -> thrust
    xm[0] = ap[A_SXV] * (Vt - ap[A_V0])
    T, u_v = _limited_loop(z, ov, pv, xm, ap[A_SXV] * (v_c - ap[A_V0]),
                           ap[A_T0] + ap[A_KV] * xm[0], ap[A_SV], ap[A_TMIN], ap[A_TMAX], dz)

    # pitch loop -> elevator command
    xm[0] = th - th0
    xm[1] = q
    de_cmd, u_p = _limited_loop(z, op, pp, xm, th_cmd - th0,
                                ap[A_DE0] + ap[A_KP_TH] * xm[0] + ap[A_KP_Q] * xm[1], ap[A_SP],
                                -ap[A_DEMAX], ap[A_DEMAX], dz)

    # servo -> actuator moment
    ws = ap[A_WS]
    Ma = ap[A_MA0] + ap[A_JS] * (ws * ws * (de_cmd - de) - 2.0 * ap[A_ZS] * ws * dde)

    ub[0] = T
    ub[1] = Ma
    vehicle_rhs_ws(z, ub, P, atm, dz, M, zb)   # reads and writes the first nx entries only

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


@njit
def run_closed_loop(z0, dt, n_steps, log_every, P, atm, pp, pg, pv, pa, ap, ct, cv, co, env):
    """Fixed-step RK4 from t = 0. Returns (TL, Z, AUX, n_logged, status, fail_step, fail_index,
    clip_count): times, states and aux outputs logged every ``log_every`` steps (row 0 is
    t = 0) and at the step where a run leaves its envelope."""
    nz = z0.size
    n_modes = (int(ap[A_NX]) - 7) // 2
    N = 4 + n_modes
    n_log = n_steps // log_every + 1
    TL = np.empty(n_log + 1)
    Z = np.empty((n_log + 1, nz))
    AUX = np.empty((n_log + 1, N_AUX))
    z = z0.copy()
    work = np.empty((6, nz))
    n_logged, status, fail_step, fail_index, clips = _integrate(
        z, dt, n_steps, log_every, P, atm, pp, pg, pv, pa, ap, ct, cv, co, env, TL, Z, AUX,
        work, np.empty(N_AUX), np.empty((N, N)), np.empty(N), np.empty(4), np.empty(2))
    return TL, Z, AUX, n_logged, status, fail_step, fail_index, clips


@kernel
def _integrate(z, dt, n_steps, log_every, P, atm, pp, pg, pv, pa, ap, ct, cv, co, env, TL, Z,
               AUX, work, aux, M, zb, xm, ub):
    """The stepping of :func:`run_closed_loop` on preallocated arrays (a kernel: no reference
    counting in the loop). Advances ``z`` in place, fills the logs; returns (n_logged, status,
    fail_step, fail_index, clip_count)."""
    nz = z.size
    n_modes = (int(ap[A_NX]) - 7) // 2
    n_log_rows = TL.size
    k1, k2, k3, k4, zt = work[0], work[1], work[2], work[3], work[4]
    op, og, ov, oa = int(ap[A_OFF_P]), int(ap[A_OFF_G]), int(ap[A_OFF_V]), int(ap[A_OFF_A])
    closed_loop_deriv(0.0, z, P, atm, pp, pg, pv, pa, ap, ct, cv, co, k1, aux, M, zb, xm, ub)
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
        closed_loop_deriv(t, z, P, atm, pp, pg, pv, pa, ap, ct, cv, co, k1, aux, M, zb, xm, ub)
        for i in range(nz):
            zt[i] = z[i] + h2 * k1[i]
        closed_loop_deriv(t + h2, zt, P, atm, pp, pg, pv, pa, ap, ct, cv, co, k2, aux, M, zb,
                          xm, ub)
        for i in range(nz):
            zt[i] = z[i] + h2 * k2[i]
        closed_loop_deriv(t + h2, zt, P, atm, pp, pg, pv, pa, ap, ct, cv, co, k3, aux, M, zb,
                          xm, ub)
        for i in range(nz):
            zt[i] = z[i] + dt * k3[i]
        closed_loop_deriv(t + dt, zt, P, atm, pp, pg, pv, pa, ap, ct, cv, co, k4, aux, M, zb,
                          xm, ub)
        bad = -1
        for i in range(nz):
            z[i] += h6 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
            if bad < 0 and not np.isfinite(z[i]):
                bad = i
        if bad >= 0:
            return n_logged, STATUS_NONFINITE, step, bad, clips
        clips += l1_clip_at(z, op, pp)
        clips += l1_clip_at(z, og, pg)
        clips += l1_clip_at(z, ov, pv)
        clips += l1_clip_at(z, oa, pa)
        out = _outside(z, env, n_modes)
        if step % log_every == 0 or out >= 0:
            closed_loop_deriv(step * dt, z, P, atm, pp, pg, pv, pa, ap, ct, cv, co, zt, aux, M,
                              zb, xm, ub)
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
