"""The compiled closed loop: plant + controller + integrator, composed and nothing else.

- **plant**: the vehicle's equations of motion (:func:`l1hsv.vehicle.kernel.vehicle_rhs_sized`),
  states ``z[:nx]``;
- **controller**: the autopilot part (:func:`l1hsv.autopilot.cascade.cascade_deriv`), states
  ``z[nx:]``; it owns its packed data, layout and laws, and returns the plant input
  ``u = [T, M_a]`` for the commands ``rc = [gamma_c, V_c, h_c]``;
- **integrator**: fixed-step RK4 that keeps its order through command steps (below), a
  divergence check after each step (non-finite state, or a state outside the envelope) and a
  step check (the fastest adaptive-law rate against the step, below).

Everything arrives in one float vector ``D`` (:func:`pack_data`: the vehicle's ``P`` and
atmosphere table, the controller's block ``C``, the command tables and their breakpoint times
behind a header of offsets; numba passes each array as seven machine words, so one vector
instead of ten cuts the call cost) and a structure ``code`` (:func:`structure_code`: the number
of modes and the controller's sizes), a numba literal: the kernels are compiled once per
structure with every size and offset a constant.

**Commands through steps.** The commands are piecewise linear in time (a jump is two
breakpoints at one time). RK4 is fourth order only where the right-hand side is smooth over the
step, so: a step with a breakpoint strictly inside is split there into two RK4 steps, and each
RK4 step evaluates the commands as the limit from inside the step (its first stage takes the
value just after its start, its last stage the value just before its end). Evaluated naively,
the last stage of the step that ends at a jump would read the later value and make the whole
run first order.

**Step check.** At the first stage of every step the controller reports the fastest rate its
adaptive laws add (:func:`l1hsv.l1.core.law_deriv_at`: the prediction-error/estimate
oscillation and the projection's boundary layer at a bound). The first step at which
``rate * dt`` exceeds :data:`STIFF_LIMIT` and the largest value reached are returned: the run
is marked, not stopped (:mod:`l1hsv.sim.simulate` turns it into the run's status).
"""

from __future__ import annotations

import functools

import numba
import numpy as np

from l1hsv._numba import kernel, named_for, njit
from l1hsv.autopilot import cascade as ctrl
from l1hsv.errors import ParameterError
from l1hsv.vehicle.kernel import DE, GAMMA, N_RIGID, P_N, THETA, XI0, H, Q, V, vehicle_rhs_sized

#: Logged signals beside the state (the controller's).
AUX_NAMES = ctrl.AUX_NAMES
N_AUX = ctrl.N_AUX

# ---- envelope vector layout (divergence detection) --------------------------------------------
E_VMIN, E_VMAX, E_HMIN, E_HMAX, E_ANG, E_Q, E_DE, E_XI = range(8)

STATUS_OK, STATUS_NONFINITE, STATUS_ENVELOPE = 0, 1, 2

#: The smallest normal double: a state smaller in magnitude after a step is set to zero.
#: Subnormal numbers cost the CPU about a hundred times as much per operation, and a decaying
#: state can get stuck among them: rounding in that range makes x (1 - c dt) round back to x
#: (measured: the baseline's speed-loop filter state sat at -6e-323 from t = 89 s of the
#: gamma step, and its 400 s run took 382 ms against 173 ms for paper-l1). No state of the
#: model means anything at 1e-308; a run without subnormals is unchanged bit for bit.
TINY = float(np.finfo(np.float64).tiny)
#: The largest finite double.
HUGE = float(np.finfo(np.float64).max)

#: |lambda| dt above which the step check marks a run (explicit RK4 is stable to 2.79 on the
#: negative real axis and 2.83 on the imaginary axis: a margin of about 10 %).
STIFF_LIMIT = 2.5

# ---- data vector layout: D[i] is the offset of block i, D[N_BLOCKS] the end ------------------
(D_P, D_ATM, D_C, D_CT, D_CV, D_CO, D_TB, D_SN) = range(8)
N_BLOCKS = 8

# ---- sensors and input delays (block D_SN) -----------------------------------------------------
#: The measured plant states, in the order of the noise samples (SI, rad).
MEASURED = ("h", "V", "gamma", "theta", "q")
N_MEASURED = len(MEASURED)
#: The control channels an input delay acts on, in the order of ``ud`` (bit k of the flags).
DELAY_CHANNELS = ("thrust", "elevator")
#: Block layout: the delays [s] of :data:`DELAY_CHANNELS`, the noise's sample period [s], the
#: number of noise samples, then the samples (N_MEASURED per sample time, SI).
SN_TAU, SN_PERIOD, SN_N = 0, 2, 3
SN_HEADER = 4


def pack_sensors(delays_s=(0.0, 0.0), noise_period_s: float = 0.0, noise=None) -> np.ndarray:
    """The block :data:`D_SN`: input delays per channel, and the noise added to each measured
    state (``noise``: one row of :data:`N_MEASURED` values per sample time, held for
    ``noise_period_s`` from sample k at k * period; none: exact sensors)."""
    noise = np.zeros((0, N_MEASURED)) if noise is None else np.asarray(noise, dtype=float)
    head = [float(delays_s[0]), float(delays_s[1]), float(noise_period_s), float(len(noise))]
    return np.concatenate([head, noise.ravel()])


def pack_data(P, atm, C, ct, cv, co, tb, sn=None) -> np.ndarray:
    """One float vector holding every block the compiled loop reads (header: offsets). ``ct``,
    ``cv``: the channels' breakpoint times and values, one after the other; ``co``: the
    channels' start offsets and the end; ``tb``: the sorted breakpoint times where a step is
    split; ``sn``: delays and sensor noise (:func:`pack_sensors`; default none)."""
    blocks = [P, atm, C, ct, cv, co, tb, pack_sensors() if sn is None else sn]
    sizes = [np.asarray(b).size for b in blocks]
    offs = np.cumsum([N_BLOCKS + 1, *sizes])
    D = np.concatenate([offs.astype(float), *(np.asarray(b, dtype=float).ravel()
                                              for b in blocks)])
    D.setflags(write=False)
    return D


@njit(inline="always")
def _block(D, i):
    return D[int(D[i]):int(D[i + 1])]


@njit(inline="always")
def scratch_size(n_modes):
    """Length of the derivative's work vector: the mass matrix's right-hand side, the
    controller's work vector (2), the plant input (2), the commands (3), the measured states
    (:data:`N_MEASURED`) and the delayed controller outputs (2)."""
    return 4 + n_modes + 2 + 2 + 3 + N_MEASURED + 2


def delays_of(D) -> tuple[float, float]:
    """The input delays [s] a data vector holds, per :data:`DELAY_CHANNELS`."""
    sn = _block(D, D_SN)
    return float(sn[SN_TAU]), float(sn[SN_TAU + 1])


@njit
def new_history(sn, dt):
    """The delay line's buffer for steps of ``dt`` and the delays of the block ``sn``
    (:data:`D_SN`): ``[dt, L, then L samples of the two controller outputs]``, long enough for
    the longest delay (``[0, 0]``: no delay, the outputs reach the plant at once). Delays must
    be 0 or at least ``dt`` (the delayed signal then comes from completed steps only;
    :func:`l1hsv.sim.simulate.simulate` checks)."""
    tau = max(sn[SN_TAU], sn[SN_TAU + 1])
    if tau <= 0.0:
        return np.zeros(2)
    n = int(tau / dt) + 4
    hist = np.zeros(2 + 2 * n)
    hist[0] = dt
    hist[1] = n
    return hist


@njit(inline="always")
def _measure(t, z, sn, y, left):
    """The measured states ``y`` (:data:`MEASURED`) at ``t``: the plant's, plus the sensor
    noise sample held at ``t`` (with ``left`` the one held just before ``t``)."""
    for k in range(N_MEASURED):
        y[k] = z[k]
    n = int(sn[SN_N])
    if n > 0:
        x = t / sn[SN_PERIOD]
        j = int(np.ceil(x - 1e-9)) - 1 if left else int(np.floor(x + 1e-9))
        j = min(max(j, 0), n - 1)
        b = SN_HEADER + N_MEASURED * j
        for k in range(N_MEASURED):
            y[k] += sn[b + k]


@njit(inline="always")
def _delay_flags(sn, hist):
    """Bit k set: channel k of :data:`DELAY_CHANNELS` is delayed (only with a delay line)."""
    if hist[0] <= 0.0:
        return 0
    return (1 if sn[SN_TAU] > 0.0 else 0) | (2 if sn[SN_TAU + 1] > 0.0 else 0)


@njit(inline="always")
def _delayed(t, sn, hist, ud):
    """The controller's outputs at ``t - tau`` of each channel, linear between the samples the
    delay line holds (one per step; before t = 0: the value at 0)."""
    dt = hist[0]
    n = int(hist[1])
    for ch in range(2):
        tq = t - sn[SN_TAU + ch]
        if tq <= 0.0:
            ud[ch] = hist[2 + ch]
            continue
        x = tq / dt
        j = int(np.floor(x))
        f = x - j
        v = hist[2 + 2 * (j % n) + ch]
        if f > 0.0:
            v += f * (hist[2 + 2 * ((j + 1) % n) + ch] - v)
        ud[ch] = v


@njit(inline="always")
def record_outputs(hist, step, thrust, de_cmd):
    """Put the controller's outputs at the start of step ``step`` >= 1 (time ``(step - 1) dt``)
    into the delay line. The single-run and the lane loop alike."""
    i = 2 + 2 * ((step - 1) % int(hist[1]))
    hist[i] = thrust
    hist[i + 1] = de_cmd


@njit(inline="always")
def fill_outputs(hist, thrust, de_cmd):
    """Put the controller's outputs at 0 into every sample of the delay line (held before 0).
    The single-run and the lane loop alike."""
    for i in range(int(hist[1])):
        hist[2 + 2 * i] = thrust
        hist[3 + 2 * i] = de_cmd


# ---- structure code ----------------------------------------------------------------------------
def structure_code(n_modes: int, controller_code: int) -> int:
    """The closed loop's sizes as one integer: the number of modes (4 bits) and the controller's
    structure code (:func:`l1hsv.autopilot.cascade.structure_code`) above it."""
    if not 1 <= int(n_modes) <= 15:
        raise ParameterError("n_modes", f"the compiled simulator takes 1..15 modes, got {n_modes}")
    return int(n_modes) | (int(controller_code) << 4)


@njit(inline="always")
def _layout(code):
    """(n_modes, nx, nz, controller code) of a structure code."""
    n_modes = code & 15
    ccode = code >> 4
    nx = N_RIGID + 2 * n_modes
    nz = ctrl.layout(ccode, nx)[0]
    return n_modes, nx, nz, ccode


def check_structure(D, code, nz) -> None:
    """Raise :class:`~l1hsv.errors.ParameterError` unless the data vector ``D``, a state of size
    ``nz`` and the structure ``code`` describe the same loop (the compiled kernels index by the
    code's constants without bounds checks)."""
    n_modes, _, nz_code, ccode = _layout(code)
    if int(nz) != nz_code:
        raise ParameterError("z", f"has {int(nz)} states; structure code {code} needs {nz_code}")
    if int(_block(D, D_P)[P_N]) != n_modes:
        raise ParameterError("D", f"holds a vehicle with {int(_block(D, D_P)[P_N])} modes; "
                                  f"structure code {code} has {n_modes}")
    ctrl.check_block(_block(D, D_C), ccode)


# ---- commands ----------------------------------------------------------------------------------
@njit(inline="always")
def interp_command(t, ct, cv, lo, hi, left):
    """Piecewise-linear table lookup on ``ct[lo:hi]``: at a jump (a time given twice) the later
    value, or with ``left`` the limit from the left (the earlier value)."""
    if left:
        if t <= ct[lo]:
            return cv[lo]
        if t > ct[hi - 1]:
            return cv[hi - 1]
        a, b = lo, hi - 1            # invariant: ct[a] < t <= ct[b]
        while b - a > 1:
            m = (a + b) // 2
            if ct[m] < t:
                a = m
            else:
                b = m
    else:
        if t < ct[lo]:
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
def _measured_slot(ws, n_modes):
    return ws[n_modes + 11:n_modes + 11 + N_MEASURED]


# ---- the closed loop -----------------------------------------------------------------------------
@kernel
def closed_loop_deriv(t, z, D, dz, aux, M, ws, hist, code, left, monitor):
    """dz/dt of the whole closed loop at time ``t`` (commands and sensor noise from the right,
    or from the left with ``left``); fills ``aux`` (:data:`AUX_NAMES`; the adaptation rate only
    with ``monitor``). ``D`` from :func:`pack_data`, ``code`` from :func:`structure_code`
    (compiled once per value); work arrays ``M`` (N x N, N = 4 + n_modes) and ``ws``
    (:func:`scratch_size` entries); ``hist`` the delay line (:func:`new_history`)."""
    numba.literally(code)
    n_modes, nx, _, ccode = _layout(code)
    P, atm, C = _block(D, D_P), _block(D, D_ATM), _block(D, D_C)
    ct, cv, co, sn = _block(D, D_CT), _block(D, D_CV), _block(D, D_CO), _block(D, D_SN)
    N = 4 + n_modes
    zb = ws[:N]
    xm = ws[N:N + 2]
    ub = ws[N + 2:N + 4]
    rc = ws[N + 4:N + 7]
    y = ws[N + 7:N + 7 + N_MEASURED]
    ud = ws[N + 7 + N_MEASURED:N + 9 + N_MEASURED]
    for k in range(3):
        rc[k] = interp_command(t, ct, cv, int(co[k]), int(co[k + 1]), left)
    _measure(t, z, sn, y, left)
    delayed = _delay_flags(sn, hist)
    if delayed:
        _delayed(t, sn, hist, ud)
    ctrl.cascade_deriv(t, z, y, C, rc, dz, aux, ub, xm, ud, delayed, ccode, nx, monitor)
    vehicle_rhs_sized(z, ub, P, atm, dz, M, zb, n_modes)   # the first nx entries only


@functools.cache
def _bound_deriv(code: int):
    """A compiled wrapper of :func:`closed_loop_deriv` with ``code`` a constant (one per code,
    cached on disk like :func:`runner`)."""
    @njit
    @named_for(code)
    def deriv(t, z, D, dz, aux, M, ws, hist):
        closed_loop_deriv(t, z, D, dz, aux, M, ws, hist, code, False, False)

    return deriv


def closed_loop_rhs(D, code, aux=None, ignore_delays: bool = False):
    """``f(t, z) -> dz/dt``: the compiled derivative as a Python function (for adaptive
    solvers such as ``scipy.integrate.solve_ivp``; ``D`` and ``code`` as for
    :func:`run_closed_loop`, checked by :func:`check_structure`; commands from the right).
    Each call also writes the logged signals (:data:`AUX_NAMES`) into ``aux`` if given. An
    input delay makes the loop a delay equation, which an ODE solver cannot take: refused,
    unless ``ignore_delays`` (the controller's outputs then reach the plant at once: the
    undelayed loop, e.g. for its Jacobian)."""
    n_modes, _, nz, _ = _layout(code)
    check_structure(D, code, nz)
    if max(delays_of(D)) > 0.0 and not ignore_delays:
        raise ParameterError("D", f"holds input delays {delays_of(D)} s: a delay equation, "
                                  f"not an ODE; simulate it with the fixed-step loop")
    hist = np.zeros(2)
    ws = np.empty(scratch_size(n_modes))
    M = np.empty((4 + n_modes, 4 + n_modes))
    aux = np.zeros(N_AUX) if aux is None else aux
    deriv = _bound_deriv(code)

    def f(t, z):
        z = np.ascontiguousarray(z, dtype=float)
        if z.shape != (nz,):
            raise ParameterError("z", f"must have shape ({nz},), got {z.shape}")
        dz = np.empty(nz)
        deriv(t, z, D, dz, aux, M, ws, hist)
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
    @named_for(code)
    def run(z0, dt, n_steps, log_every, D, env):
        return run_closed_loop(z0, dt, n_steps, log_every, D, env, code)

    return run


@njit
def run_closed_loop(z0, dt, n_steps, log_every, D, env, code):
    """Fixed-step RK4 from t = 0 (``D`` from :func:`pack_data`, ``code`` from
    :func:`structure_code`). Returns (TL, Z, AUX, n_logged, status, fail_step, fail_index,
    clip_count, stiff_step, max_rate_dt): times, states and aux outputs logged every
    ``log_every`` steps (row 0 is t = 0), at the last step (off that grid when ``log_every``
    does not divide ``n_steps``) and at the step where a run leaves its envelope; the
    first step where the adaptation rate times the step exceeded :data:`STIFF_LIMIT` (-1:
    never) and the largest rate times step met. ``Z`` and ``AUX`` are (rows, variables), each
    variable contiguous (Fortran order)."""
    numba.literally(code)
    nz = z0.size
    n_modes = code & 15
    n_log = n_steps // log_every + 1
    TL = np.empty(n_log + 1)
    # the logs variable-major: the loop writes each variable's row one sample on (its cache
    # line stays in L1 for eight samples), and the series read afterwards (metrics, dataset,
    # files) are contiguous; sample-major, every read of one series was a strided gather
    # (docs/simulation.md, "The compiled loop")
    Z = np.empty((nz, n_log + 1))
    AUX = np.empty((N_AUX, n_log + 1))
    z = z0.copy()
    work = np.empty((5, nz))
    out = np.zeros(6)
    hist = new_history(_block(D, D_SN), dt)
    n_logged = _integrate(z, dt, n_steps, log_every, D, env, TL, Z, AUX, work, np.zeros(N_AUX),
                          np.empty((4 + n_modes, 4 + n_modes)), np.empty(scratch_size(n_modes)),
                          hist, out, code)
    return (TL, Z.T, AUX.T, n_logged, int(out[0]), int(out[1]), int(out[2]), int(out[3]),
            int(out[4]), out[5])


@njit(inline="always")
def _rk4(z, a, b, h, D, k1, k2, k3, k4, zt, aux, M, ws, hist, record, code, nz, AUX, row):
    """One RK4 step of length ``h`` from time ``a`` to ``b`` (commands from inside the step:
    the last stage reads them at ``b`` from the left); with ``record`` > 0 (a step number) the
    controller's outputs at its start go into the delay line; with ``row`` >= 0 the logged
    signals at its start (its first stage's) go into ``AUX[:, row]``. Returns the index of the
    first non-finite state or -1, and the adaptation rate at its start."""
    h2 = 0.5 * h
    closed_loop_deriv(a, z, D, k1, aux, M, ws, hist, code, False, True)
    rate = aux[N_AUX - 1]
    if row >= 0:
        for i in range(N_AUX):
            AUX[i, row] = aux[i]
    if record > 0:
        record_outputs(hist, record, aux[ctrl.AUX_T], aux[ctrl.AUX_DE_CMD])
    for i in range(nz):
        zt[i] = z[i] + h2 * k1[i]
    closed_loop_deriv(a + h2, zt, D, k2, aux, M, ws, hist, code, False, False)
    for i in range(nz):
        zt[i] = z[i] + h2 * k2[i]
    closed_loop_deriv(a + h2, zt, D, k3, aux, M, ws, hist, code, False, False)
    for i in range(nz):
        zt[i] = z[i] + h * k3[i]
    closed_loop_deriv(b, zt, D, k4, aux, M, ws, hist, code, True, False)
    h6 = h / 6.0
    bad = -1
    for i in range(nz):
        v = z[i] + h6 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        if not TINY <= abs(v) <= HUGE:   # the rare cases, one test: 0, subnormal, inf, NaN
            if v == 0.0:
                pass
            elif abs(v) < TINY:          # subnormal: zero (see TINY)
                v = 0.0
            elif bad < 0:                # not finite
                bad = i
        z[i] = v
    return bad, rate


@njit(inline="always")
def split_step(tb, ib, a, t0, t1, dt):
    """The next RK4 step of the step [t0, t1] from ``a``: (its end, its length, the index of
    the next breakpoint in ``tb``), ending at the first breakpoint strictly inside the step."""
    b = t1
    h = dt
    if ib < tb.size and tb[ib] < t1:
        b = tb[ib]
        ib += 1
    if a != t0 or b != t1:
        h = b - a
    return b, h, ib


@kernel
def _integrate(z, dt, n_steps, log_every, D, env, TL, Z, AUX, work, aux, M, ws, hist, out,
               code):
    """The stepping of :func:`run_closed_loop` on preallocated arrays (a kernel: no reference
    counting in the loop). Advances ``z`` in place, fills the logs (``Z[variable, row]``,
    ``AUX[signal, row]``); returns n_logged and writes
    ``out = [status, fail_step, fail_index, clip_count, stiff_step, max_rate_dt]``."""
    numba.literally(code)
    n_modes, nx, nz, ccode = _layout(code)
    C, tb, sn = _block(D, D_C), _block(D, D_TB), _block(D, D_SN)
    y = _measured_slot(ws, n_modes)
    n_log_rows = TL.size
    k1, k2, k3, k4, zt = work[0], work[1], work[2], work[3], work[4]
    if hist[0] > 0.0:                    # the delay line holds the outputs at 0 before 0
        closed_loop_deriv(0.0, z, D, k1, aux, M, ws, hist, code, False, True)
        fill_outputs(hist, aux[ctrl.AUX_T], aux[ctrl.AUX_DE_CMD])
    closed_loop_deriv(0.0, z, D, k1, aux, M, ws, hist, code, False, True)
    TL[0] = 0.0
    for i in range(nz):
        Z[i, 0] = z[i]
    for i in range(N_AUX):
        AUX[i, 0] = aux[i]
    n_logged = 1
    clips = 0
    ib = 0
    nb = tb.size
    stiff_step = -1
    max_rate_dt = 0.0
    out[0] = STATUS_OK
    out[1] = n_steps
    out[2] = -1
    pending = -1       # a logged row whose signals the next step's first stage provides
    for step in range(1, n_steps + 1):
        t0 = (step - 1) * dt
        t1 = step * dt
        while ib < nb and tb[ib] <= t0:
            ib += 1
        a = t0
        bad = -1
        while True:                      # split the step at breakpoints strictly inside it
            b, h, ib = split_step(tb, ib, a, t0, t1, dt)
            bad, rate = _rk4(z, a, b, h, D, k1, k2, k3, k4, zt, aux, M, ws, hist,
                             step if a == t0 and hist[0] > 0.0 else 0, code, nz, AUX,
                             pending if a == t0 else -1)
            rdt = rate * h
            if rdt > max_rate_dt:
                max_rate_dt = rdt
            if rdt > STIFF_LIMIT and stiff_step < 0:
                stiff_step = step
            if bad >= 0 or b >= t1:
                break
            a = b
        if bad >= 0:
            out[0], out[1], out[2] = STATUS_NONFINITE, step, bad
            break
        if ctrl.post_step_samples(C):        # only sampling reads the measurement
            _measure(t1, z, sn, y, False)
        clips += ctrl.cascade_post_step(z, y, C, ccode, nx, step, dt,
                                        ws[4 + n_modes:6 + n_modes])
        pending = -1
        outside = _outside(z, env, n_modes)
        if (step % log_every == 0 or step == n_steps or outside >= 0) \
                and n_logged < n_log_rows:
            TL[n_logged] = t1
            for i in range(nz):
                Z[i, n_logged] = z[i]
            if outside >= 0 or step == n_steps:      # no next step: evaluate them here
                closed_loop_deriv(t1, z, D, zt, aux, M, ws, hist, code, False, True)
                for i in range(N_AUX):
                    AUX[i, n_logged] = aux[i]
            else:          # the signals at (t1, z): the next step's first stage computes them
                pending = n_logged
            n_logged += 1
        if outside >= 0:
            out[0], out[1], out[2] = STATUS_ENVELOPE, step, outside
            break
    out[3] = clips
    out[4] = stiff_step
    out[5] = max_rate_dt
    return n_logged
