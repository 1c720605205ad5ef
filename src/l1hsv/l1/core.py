"""Compiled L1 controller kernels: plain functions on float arrays, no object state.

Every function reads the packed design ``p`` (:meth:`L1Design.pack`, layout in
:mod:`l1hsv.l1.layout`) and the controller state ``x_l1 = [x_hat, theta_hat, sigma_hat,
omega_hat, x_D]``. A closed-loop simulator that integrates a plant and several L1 loops in one
RK4 loop calls :func:`l1_deriv_into` for each loop at each stage, then :func:`l1_clip` after the
step.

Equations (paper Section III):

* control law (10):   u = -k chi,  chi = C_D x_D,   x_D' = A_D x_D + B_D rbar,
                      rbar = omega_hat u + theta_hat ||x||_inf + sigma_hat - k_g r
* predictor (8):      x_hat' = A_m x_hat + b (omega_hat u + theta_hat ||x||_inf + sigma_hat)
* adaptive laws (9):  theta_hat' = G_theta Proj(theta_hat, -x_tilde^T P b ||x||_inf)
                      sigma_hat' = G_sigma Proj(sigma_hat, -x_tilde^T P b)
                      omega_hat' = G_omega Proj(omega_hat, -x_tilde^T P b u)

with ``x_tilde = x_hat - x``. With ``regressor = state`` the term theta_hat ||x||_inf becomes
theta_hat^T x and the theta law's signal is -x_tilde^T P b x (vector projection on a ball).

The same kernels run the two comparison laws of :data:`l1hsv.l1.layout.LAWS` (``p[LAW]``):
"mrac" (C(s) = 1, the control cancels the whole estimate) and "fixed" (adaptation off). Every
law shares one small interface: :func:`law_control_at` (control output),
:func:`l1_deriv_applied_at` (derivative), :func:`l1_filter_hold_at` (anti-windup),
:func:`law_post_step_at` (after a step: clip, or sample) and :func:`law_deriv_at` (the
derivative, with the rate a step must resolve).
"""

from __future__ import annotations

import numpy as np

from l1hsv._numba import kernel, njit
from l1hsv._rk4 import combine, stage
from l1hsv.errors import DesignError
from l1hsv.l1 import layout as L
from l1hsv.l1.projection import clip_ball_at, clip_interval, proj_ball_at, proj_scalar


@njit(inline="always")
def l1_sizes(p):
    """(n, nd, n_theta): state size, filter order and size of theta of the packed design.

    The ``*_at`` kernels take these as arguments: a caller that knows them at compile time
    (the closed-loop simulator) gets loops of constant length and constant offsets; the
    generic entry points read them from ``p`` with this function."""
    return int(p[L.N]), int(p[L.ND]), int(p[L.NTH])


@njit(inline="always")
def check_sizes(x_l1, x, p):
    """The exported entry points' arguments against the packed design (the ``*_at`` kernels
    trust their caller): ``p`` a whole packed design, ``x_l1`` its controller state and ``x``
    (when not None) its n measured states. A state one entry too long had been read past its
    end (u = -9.3e-309 from the memory beyond). Raises :class:`~l1hsv.errors.DesignError`."""
    if p.shape[0] < L.HEADER:
        raise DesignError("p", "is not a packed design (shorter than its header): "
                               "L1Design.pack() or PiecewiseConstantLaw.pack() gives one")
    n, nd, nth = int(p[L.N]), int(p[L.ND]), int(p[L.NTH])
    need = L.param_offsets(n, nd)[5] + nd
    if p[L.LAW] == L.LAW_PIECEWISE:
        need = L.piecewise_offsets(n, nd)[1] + n * n
    if n < 1 or nd < 1 or nth < 1 or p.shape[0] != need:
        raise DesignError("p", "is not a whole packed design (its length does not match the "
                               "sizes in its header): L1Design.pack() gives one")
    if x_l1.shape[0] != L.state_size(n, nd, nth):
        raise DesignError("x_l1", "must have the controller state's size for this design "
                                  "(L1Design.state_size(), n + n_theta + 2 + filter order)")
    if x is not None and x.shape[0] != n:
        raise DesignError("x", "must have the design's n measured states")


@njit(inline="always")
def _regressor(z, o, x, p, n, nth):
    """(||x||_inf, theta_hat ||x||_inf) or (0, theta_hat^T x), by the design's regressor."""
    i_th = o + n
    if p[L.REG] == 0.0:
        reg = 0.0
        for i in range(n):
            a = abs(x[i])
            if a > reg:
                reg = a
        return reg, z[i_th] * reg
    thr = 0.0
    for i in range(nth):
        thr += z[i_th + i] * x[i]
    return 0.0, thr


@njit(inline="always")
def l1_control_at(z, o, p, n, nd, nth):
    """Control law (10) for the controller state stored at ``z[o:]`` (sizes: :func:`l1_sizes`):
    ``u = -k C_D x_D``. For the "l1" and "fixed" laws only: see :func:`law_control_at`."""
    off_c = L.param_offsets(n, nd)[5]
    off_x = L.state_offsets(n, nth)[3]
    chi = 0.0
    for i in range(nd):
        chi += p[off_c + i] * z[o + off_x + i]
    return -p[L.K] * chi


@njit(inline="always")
def law_control_at(z, o, p, x, r, n, nd, nth):
    """The law's control signal at the controller state ``z[o:]``, measured state ``x`` and
    reference ``r``: the filter's output ``-k C_D x_D`` ("l1", "fixed"), or the estimate-
    cancelling ``(k_g r - theta_hat ||x|| - sigma_hat) / omega_hat`` ("mrac", C(s) = 1)."""
    if p[L.LAW] == L.LAW_MRAC:
        _, thr = _regressor(z, o, x, p, n, nth)
        i_si = L.state_offsets(n, nth)[1]
        return (p[L.KG] * r - thr - z[o + i_si]) / z[o + i_si + 1]
    return l1_control_at(z, o, p, n, nd, nth)


@kernel
def l1_control(x_l1, p):
    """Control law (10): u = -k C_D x_D (D(s) strictly proper, so u depends on x_D only)."""
    check_sizes(x_l1, None, p)
    n, nd, nth = l1_sizes(p)
    return l1_control_at(x_l1, 0, p, n, nd, nth)


@njit(inline="always")
def l1_deriv_at(z, o, x, r, p, dz):
    """:func:`l1_deriv_into` for the controller state stored at ``z[o:]``, its derivative
    written to ``dz[o:]`` (no array views: the compiled simulator packs several loops in one
    state vector)."""
    n, nd, nth = l1_sizes(p)
    return l1_deriv_applied_at(z, o, x, r, p, dz, law_control_at(z, o, p, x, r, n, nd, nth),
                               n, nd, nth)


@njit(inline="always")
def l1_deriv_applied_at(z, o, x, r, p, dz, u, n, nd, nth):
    """:func:`l1_deriv_at` with the control signal the plant actually receives, ``u``, in the
    predictor, the omega law and the filter input (equal to the law's own output unless an
    actuator limit clipped it: then the predictor keeps describing the real plant input),
    and the sizes (:func:`l1_sizes`) given. The "fixed" law holds the estimates; "mrac" holds
    the (unused) filter states at zero. Returns ``u``."""
    law_deriv_at(z, o, x, r, p, dz, u, n, nd, nth, False)
    return u


@njit(inline="always")
def _layer_rate2(theta, y, centre, half_width, eps, gain):
    """The square of |d theta'/d theta| for ``theta' = gain Proj(theta, y)`` where the
    projection acts (the boundary layer, pushed outward), else 0; the rate is
    gain |y| 2 (1 + eps) |d| / (eps w^2)."""
    d = theta - centre
    w2 = half_width * half_width
    if d * y <= 0.0 or (eps + 1.0) * d * d <= w2:
        return 0.0
    g = gain * y * 2.0 * (eps + 1.0) * d / (eps * w2)
    return g * g


@njit(inline="always")
def law_deriv_at(z, o, x, r, p, dz, u, n, nd, nth, monitor):
    """The derivative of :func:`l1_deriv_applied_at`; with ``monitor`` it also returns the
    square of the fastest rate [1/s] the adaptive laws add to the closed loop at this state
    (else 0): the larger of the prediction-error/estimate oscillation,
    (Gamma_theta ||x||^2 + Gamma_sigma + Gamma_omega u^2) b^T P b, and the projection's
    boundary layer where an estimate is pushed against its bound (:func:`_layer_rate2`). A
    fixed-step integrator needs ``rate * dt`` inside its stability region; 0 for the "fixed"
    and "piecewise" laws (no continuous adaptation)."""
    oa, ob, opb, oad, obd, _ = L.param_offsets(n, nd)
    i_th, i_si, i_om, i_d = L.state_offsets(n, nth)
    k_g = p[L.KG]
    eps = p[L.EPS]
    law = p[L.LAW]
    rate2 = 0.0

    # x_tilde^T P b
    e = 0.0
    for i in range(n):
        e += (z[o + i] - x[i]) * p[opb + i]
    sigma = z[o + i_si]
    omega = z[o + i_om]
    # regressor term and theta law
    reg, thr = _regressor(z, o, x, p, n, nth)
    if law == L.LAW_FIXED or law == L.LAW_PIECEWISE:     # estimates held (between samples)
        for i in range(nth + 2):
            dz[o + i_th + i] = 0.0
        if law == L.LAW_PIECEWISE:
            thr = 0.0
    else:
        lo = p[L.OM_LO]
        hi = p[L.OM_HI]
        if p[L.REG] == 0.0:
            dz[o + i_th] = p[L.G_TH] * proj_scalar(z[o + i_th], -e * reg, 0.0, p[L.TH_MAX], eps)
        else:
            proj_ball_at(z, o + i_th, nth, -e, x, p[L.TH_MAX], eps, p[L.G_TH], dz, o + i_th)
        # sigma and omega laws (9)
        dz[o + i_si] = p[L.G_SI] * proj_scalar(sigma, -e, 0.0, p[L.SI_B], eps)
        dz[o + i_om] = p[L.G_OM] * proj_scalar(omega, -e * u, 0.5 * (lo + hi), 0.5 * (hi - lo),
                                               eps)
        if monitor:
            x2 = reg * reg
            if p[L.REG] != 0.0:
                x2 = 0.0
                for i in range(n):
                    x2 += x[i] * x[i]
            rate2 = abs(p[L.BPB]) * (p[L.G_TH] * x2 + p[L.G_SI] + p[L.G_OM] * u * u)
            rate2 = max(rate2, p[L.KSP] * p[L.KSP])
            rate2 = max(rate2, _layer_rate2(sigma, -e, 0.0, p[L.SI_B], eps, p[L.G_SI]))
            rate2 = max(rate2, _layer_rate2(omega, -e * u, 0.5 * (lo + hi), 0.5 * (hi - lo),
                                            eps, p[L.G_OM]))
            if p[L.REG] == 0.0:
                rate2 = max(rate2, _layer_rate2(z[o + i_th], -e * reg, 0.0, p[L.TH_MAX], eps,
                                                p[L.G_TH]))
    eta = omega * u + thr + sigma
    # predictor (8), with the predictor gain: - K_sp (x_hat - x)
    ksp = p[L.KSP]
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += p[oa + i * n + j] * z[o + j]
        dz[o + i] = acc + p[ob + i] * eta
        if ksp != 0.0:
            dz[o + i] -= ksp * (z[o + i] - x[i])
    if law == L.LAW_PIECEWISE:          # + b_perp sigma_um (the unmatched estimate)
        obp = L.piecewise_offsets(n, nd)[0]
        for i in range(n):
            for j in range(n - 1):
                dz[o + i] += p[obp + i * (n - 1) + j] * z[o + i_th + j]
    # filter of the control law (10)
    if law == L.LAW_MRAC:
        for i in range(nd):
            dz[o + i_d + i] = 0.0
    else:
        rbar = eta - k_g * r
        for i in range(nd):
            acc = 0.0
            for j in range(nd):
                acc += p[oad + i * nd + j] * z[o + i_d + j]
            dz[o + i_d + i] = acc + p[obd + i] * rbar
    return rate2


@njit(inline="always")
def l1_filter_hold_at(dz, o, p, direction, n, nd, nth):
    """Anti-windup by conditional integration: if the filter's motion would drive the control
    signal further in ``direction`` (+1 or -1, the side of a limit the command is held at),
    stop it (``dz`` of the filter set to zero). Returns True if it held the filter. The
    "mrac" law has no filter: nothing to hold."""
    if p[L.LAW] == L.LAW_MRAC:
        return False
    i_d = L.state_offsets(n, nth)[3]
    off_c = L.param_offsets(n, nd)[5]
    du = 0.0
    for i in range(nd):
        du -= p[L.K] * p[off_c + i] * dz[o + i_d + i]
    if du * direction > 0.0:
        for i in range(nd):
            dz[o + i_d + i] = 0.0
        return True
    return False


@kernel
def l1_deriv_into(x_l1, x, r, p, out):
    """d x_l1/dt for measured plant state ``x`` and reference ``r``; writes ``out``, returns u
    (the law's own output, :func:`law_control_at`)."""
    check_sizes(x_l1, x, p)
    if out.shape[0] != x_l1.shape[0]:
        raise DesignError("out", "must have the controller state's size (x_l1's)")
    return l1_deriv_at(x_l1, 0, x, r, p, out)


@njit
def l1_deriv(x_l1, x, r, p):
    """Allocating form of :func:`l1_deriv_into`: returns (d x_l1/dt, u)."""
    out = np.empty_like(x_l1)
    u = l1_deriv_into(x_l1, x, r, p, out)
    return out, u


@njit(inline="always")
def law_sample_at(z, o, p, x, n, nd, nth):
    """The "piecewise" law's sampling update at a sample time: [sigma_m; sigma_um] =
    K (x_hat - x), written into the sigma_hat and theta_hat slots (state in place)."""
    ok = L.piecewise_offsets(n, nd)[1]
    i_th, i_si, _, _ = L.state_offsets(n, nth)
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += p[ok + i * n + j] * (z[o + j] - x[j])
        if i == 0:
            z[o + i_si] = acc
        else:
            z[o + i_th + i - 1] = acc


@njit(inline="always")
def law_post_step_at(z, o, p, x, step, dt, n, nd, nth):
    """After a step (number ``step``, length ``dt``): the projection laws put their estimates
    back into their sets (returns the count); the "piecewise" law samples every T_s."""
    if p[L.LAW] == L.LAW_PIECEWISE:
        ns = int(p[L.TS] / dt + 0.5)
        if step % ns == 0:
            law_sample_at(z, o, p, x, n, nd, nth)
        return 0
    return l1_clip_at(z, o, p, n, nth)


@njit(inline="always")
def l1_clip_at(z, o, p, n, nth):
    """:func:`l1_clip` for the controller state stored at ``z[o:]`` (sizes: :func:`l1_sizes`)."""
    if p[L.LAW] == L.LAW_PIECEWISE:     # its estimates are set by sampling, not projected
        return 0
    i_si = L.state_offsets(n, nth)[1]
    count = 0
    if nth == 1:
        v, c = clip_interval(z[o + n], -p[L.TH_MAX], p[L.TH_MAX])
        z[o + n] = v
        count += c
    else:
        count += clip_ball_at(z, o + n, nth, p[L.TH_MAX])
    v, c = clip_interval(z[o + i_si], -p[L.SI_B], p[L.SI_B])
    z[o + i_si] = v
    count += c
    v, c = clip_interval(z[o + i_si + 1], p[L.OM_LO], p[L.OM_HI])
    z[o + i_si + 1] = v
    count += c
    return count


@kernel
def l1_clip(x_l1, p):
    """Discrete-time safeguard after an integration step: put estimates back into their sets.

    Acts in place; returns the number of estimates that had stepped outside (0 normally).
    """
    check_sizes(x_l1, None, p)
    n, _, nth = l1_sizes(p)
    return l1_clip_at(x_l1, 0, p, n, nth)


@njit
def l1_step(x_l1, x, r, p, dt):
    """One RK4 step of the controller alone, measurement ``x`` and ``r`` held over the step.

    State in, state out: returns (new x_l1, u at the start of the step, clip count). This is the
    form for a controller run at a fixed sample rate against a measured plant. ``dt`` must be
    finite and > 0 (nan had given a state of nan, a negative one a step back in time).
    """
    if not (dt > 0.0 and dt < np.inf):
        raise DesignError("dt", "the step must be a finite number of seconds > 0")
    m = x_l1.shape[0]
    k1 = np.empty(m)
    k2 = np.empty(m)
    k3 = np.empty(m)
    k4 = np.empty(m)
    u = l1_deriv_into(x_l1, x, r, p, k1)
    l1_deriv_into(stage(x_l1, k1, 0.5 * dt), x, r, p, k2)
    l1_deriv_into(stage(x_l1, k2, 0.5 * dt), x, r, p, k3)
    l1_deriv_into(stage(x_l1, k3, dt), x, r, p, k4)
    new = combine(x_l1, k1, k2, k3, k4, dt)
    clipped = l1_clip(new, p)
    return new, u, clipped
