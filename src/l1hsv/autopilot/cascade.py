"""The paper's cascaded autopilot as a compiled part: its packed data, its state layout and its
kernel, written and read in this module only.

Per evaluation, outer to inner (each loop's control signal depends on its own state and on
signals computed before it, so there is no algebraic loop):

1. altitude loop (when the run's outer loop is altitude): x = s_x (h - h*),
   r = s_x (h_c - h*) -> gamma_cmd = gamma* + k x + s u; otherwise gamma_cmd = gamma_c(t) and
   the loop's state is frozen;
2. flight-path loop: x = s_x (gamma - gamma*), r = s_x (gamma_cmd - gamma*) -> theta_cmd;
3. speed loop: x = s_x (V - V*), r = s_x (V_c - V*) -> thrust T;
4. pitch loop: x = [theta - theta*, q], r = theta_cmd - theta* -> delta_e_cmd;
5. servo: M_a = M_a* + J (omega^2 (delta_e_cmd - delta_e) - 2 zeta omega delta_e').

Each loop runs one law of :data:`l1hsv.l1.layout.LAWS` through the library's small interface
(:mod:`l1hsv.l1.core`): "l1" (the paper's), "mrac" (the same predictor and adaptive laws,
C(s) = 1) or "fixed" (adaptation off: the non-adaptive baseline). Commands are clipped to the
limits; a clipped loop drives its predictor and adaptive laws with the clipped signal (what the
plant receives) and holds its filter while it would push further into the limit (anti-windup).

The engine (:mod:`l1hsv.sim.engine`) composes this part with the plant and the integrator: it
passes the commands ``rc = [gamma_c, V_c, h_c]`` and receives ``u = [T, M_a]``, the derivative
of the controller's states and the logged signals :data:`AUX_NAMES`.

Packed data ``C`` (one float vector): a header of block offsets, then the autopilot vector
``ap`` (layout ``A_*`` below) and the four loops' packed designs. Sizes come from the structure
code (:func:`structure_code`), a compile-time constant of the engine.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from l1hsv._numba import njit
from l1hsv.autopilot.structural import SECTION_WIDTH, StructuralFilter, sensor_filter_at
from l1hsv.errors import ParameterError
from l1hsv.l1 import layout as L
from l1hsv.l1.core import l1_filter_hold_at, law_control_at, law_deriv_at, law_post_step_at

#: The loops, in the order of their states and packed designs.
LOOPS = ("pitch", "gamma", "velocity", "altitude")

# ---- autopilot vector layout ------------------------------------------------------------------
(A_H0, A_V0, A_G0, A_TH0, A_DE0, A_T0, A_MA0,
 A_KP_TH, A_KP_Q, A_SP, A_KG, A_SG, A_KV, A_SV, A_KH, A_SH,
 A_WS, A_ZS, A_JS, A_DEMAX, A_TMIN, A_TMAX, A_THMAX, A_GMAX, A_OUTER_ALT,
 A_SXG, A_SXV, A_SXH, A_W_ALT, A_W_GAM, A_W_VEL, A_W_PIT) = range(32)
N_AP = 32
#: The loops' break points (``l1hsv analyze``: loop-at-a-time margins): a value added to each
#: loop's physical command after its limit, zero in every run; loop -> index in ``ap``.
BREAKS = {"altitude": A_W_ALT, "gamma": A_W_GAM, "velocity": A_W_VEL, "pitch": A_W_PIT}

#: Signals logged beside the state, with their units.
AUX_NAMES = ("gamma_cmd", "theta_cmd", "delta_e_cmd", "V_cmd", "h_cmd", "T", "M_a",
             "u_altitude", "u_gamma", "u_velocity", "u_pitch", "adaptation_rate")
AUX_UNITS = ("rad", "rad", "rad", "m/s", "m", "N", "N m", "1", "1", "1", "1", "1/s")
N_AUX = len(AUX_NAMES)
AUX_RATE = N_AUX - 1
#: The controller's outputs among them (what an input delay holds back).
AUX_DE_CMD, AUX_T = AUX_NAMES.index("delta_e_cmd"), AUX_NAMES.index("T")

# ---- packed data: C[i] is the offset of block i (ap, the four designs, the sensor filter),
# C[6] the end
C_AP, C_PP, C_PG, C_PV, C_PA, C_PF = range(6)
N_CBLOCKS = 6


def pack_block(ap, designs, sensor_filter) -> np.ndarray:
    """One float vector: offsets, ``ap``, the packed designs of :data:`LOOPS` in order, the
    packed sensor filter (:meth:`~l1hsv.autopilot.structural.StructuralFilter.pack`)."""
    blocks = [np.asarray(ap, dtype=float), *(np.asarray(p, dtype=float) for p in designs),
              np.asarray(sensor_filter, dtype=float)]
    if len(blocks) != N_CBLOCKS:
        raise ParameterError("designs", f"needs {N_CBLOCKS - 1} packed loop designs")
    offs = np.cumsum([N_CBLOCKS + 1, *(b.size for b in blocks)])
    return np.concatenate([offs.astype(float), *blocks])


@njit(inline="always")
def _block(C, i):
    return C[int(C[i]):int(C[i + 1])]


# ---- structure code: the loops' sizes as one compile-time constant -----------------------------
#: The fields of :func:`structure_code`, 4 bits each (values 1..15; the sensor filter's
#: number of states 0..15).
STRUCTURE_FIELDS = (*(f"{loop}_{k}" for loop in LOOPS for k in ("n", "nd", "n_theta")),
                    "filter_states")
#: Bits the code takes.
CODE_BITS = 4 * len(STRUCTURE_FIELDS)


def structure_code(loop_sizes, filter_states: int = 0) -> int:
    """The loops' sizes (state size, filter order, size of theta of the pitch, flight-path,
    speed and altitude loops) and the sensor filter's number of states, 4 bits each, as one
    integer: the engine compiles once per value with every length and offset a constant."""
    fields = [int(v) for sz in loop_sizes for v in sz] + [int(filter_states)]
    if len(fields) != len(STRUCTURE_FIELDS):
        raise ParameterError("structure", f"needs {len(STRUCTURE_FIELDS)} sizes, got "
                             f"{len(fields)}")
    code = 0
    for k, (name, v) in enumerate(zip(STRUCTURE_FIELDS, fields, strict=True)):
        if not (0 if name == "filter_states" else 1) <= v <= 15:
            raise ParameterError(name, f"the compiled simulator takes sizes 1..15, got {v}")
        code |= v << (4 * k)
    return code


@njit(inline="always")
def _field(code, k):
    return (code >> (4 * k)) & 15


@njit(inline="always")
def layout(code, o0):
    """Offsets and sizes from a structure code, the controller's states starting at ``o0``:
    (end, (op, og, ov, oa, of): the four loops' and the sensor filter's first states, and
    (n, nd, n_theta) of the pitch, flight-path, speed and altitude loops)."""
    sp = (_field(code, 0), _field(code, 1), _field(code, 2))
    sg = (_field(code, 3), _field(code, 4), _field(code, 5))
    sv = (_field(code, 6), _field(code, 7), _field(code, 8))
    sa = (_field(code, 9), _field(code, 10), _field(code, 11))
    op = o0
    og = op + L.state_size(sp[0], sp[1], sp[2])
    ov = og + L.state_size(sg[0], sg[1], sg[2])
    oa = ov + L.state_size(sv[0], sv[1], sv[2])
    of = oa + L.state_size(sa[0], sa[1], sa[2])
    end = of + _field(code, 12)
    return end, (op, og, ov, oa, of), sp, sg, sv, sa


def check_block(C, code) -> None:
    """Raise :class:`~l1hsv.errors.ParameterError` unless the packed designs in ``C`` have the
    sizes of ``code`` (the compiled kernel indexes by the code's constants, unchecked)."""
    end, offs, *sizes = layout(code, 0)
    if int(C[0]) != N_CBLOCKS + 1 or _block(C, C_AP).size != N_AP:
        raise ParameterError("C", "is not a packed cascade (header or autopilot vector size)")
    F = _block(C, C_PF)
    n_sec = int(F[0]) if F.size else -1
    if n_sec < 0 or F.size != 1 + SECTION_WIDTH * n_sec or \
            int(sum(F[2 + SECTION_WIDTH * i] for i in range(n_sec))) != end - offs[4]:
        raise ParameterError("C.structural_filters", f"does not have the {end - offs[4]} "
                                                     f"states of structure code {code}")
    for name, blk, sz in zip(LOOPS, (C_PP, C_PG, C_PV, C_PA), sizes, strict=True):
        p = _block(C, blk)
        got = (int(p[L.N]), int(p[L.ND]), int(p[L.NTH]))
        if got != tuple(sz):
            raise ParameterError(f"C.{name}", f"design sizes (n, nd, n_theta) {got}; structure "
                                              f"code {code} has {tuple(sz)}")


# ---- the compiled part -------------------------------------------------------------------------
@njit
def _clamp(v, lo, hi):
    if v < lo:
        return lo
    if v > hi:
        return hi
    return v


@njit(inline="always")
def _limited_loop(z, o, p, sz, xm, r, nominal, s, lo, hi, dz, monitor):
    """One loop (sizes ``sz``): its law's signal u, the physical command ``nominal + s u``
    clipped to [lo, hi], and the loop's derivative driven by the signal the plant really gets
    (the clipped one), with the filter held while it would push further into the limit
    (anti-windup). Returns (command, u, the square of the adaptive laws' rate with
    ``monitor``, else 0)."""
    n, nd, nth = sz
    u = law_control_at(z, o, p, xm, r, n, nd, nth)
    raw = nominal + s * u
    cmd = _clamp(raw, lo, hi)
    ua = u if cmd == raw else (cmd - nominal) / s
    rate2 = law_deriv_at(z, o, xm, r, p, dz, ua, n, nd, nth, monitor)
    if cmd != raw:
        l1_filter_hold_at(dz, o, p, (1.0 if raw > cmd else -1.0) * (1.0 if s > 0 else -1.0),
                          n, nd, nth)
    return cmd, u, rate2


@njit(inline="always")
def cascade_deriv(t, z, y, C, rc, dz, aux, ub, xm, ud, delayed, code, o0, monitor):
    """The autopilot at plant state ``z[:o0]`` and controller states ``z[o0:]``, measuring
    ``y = [h, V, gamma, theta, q]`` (the plant's states as its sensors give them): writes the
    plant input ``ub = [T, M_a]``, the controller's derivative ``dz[o0:]`` and ``aux``
    (:data:`AUX_NAMES`; ``T`` and ``delta_e_cmd`` are the controller's outputs);
    ``rc = [gamma_c, V_c, h_c]`` are the commands, ``xm`` a work vector of 2 entries. The
    channels flagged in ``delayed`` (bit 0: thrust, bit 1: elevator command) take the
    delayed outputs ``ud = [T, delta_e_cmd]`` instead of this instant's (an input time delay,
    :mod:`l1hsv.sim.engine`). With ``monitor`` it also logs the fastest adaptive-law rate
    (:func:`~l1hsv.l1.core.law_deriv_at`, over the loops) in ``aux[AUX_RATE]``; else that
    entry is left as it was."""
    end, (op, og, ov, oa, of), sp, sg, sv, sa = layout(code, o0)
    ap = _block(C, C_AP)
    pp, pg, pv, pa = _block(C, C_PP), _block(C, C_PG), _block(C, C_PV), _block(C, C_PA)
    h, Vt, gam, th, q = y[0], y[1], y[2], y[3], y[4]
    de, dde = z[5], z[6]
    g_c, v_c, h_c = rc[0], rc[1], rc[2]
    rate2 = 0.0

    # altitude loop -> gamma command
    g0, gmax = ap[A_G0], ap[A_GMAX]
    xm[0] = ap[A_SXH] * (h - ap[A_H0])
    if ap[A_OUTER_ALT] != 0.0:
        gam_cmd, u_a, rate2 = _limited_loop(z, oa, pa, sa, xm, ap[A_SXH] * (h_c - ap[A_H0]),
                                            g0 + ap[A_KH] * xm[0], ap[A_SH], g0 - gmax,
                                            g0 + gmax, dz, monitor)
        gam_cmd += ap[A_W_ALT]
    else:
        u_a = 0.0
        for i in range(oa, end):
            dz[i] = 0.0
        gam_cmd = _clamp(g_c, g0 - gmax, g0 + gmax)

    # flight-path loop -> pitch command
    th0, thmax = ap[A_TH0], ap[A_THMAX]
    xm[0] = ap[A_SXG] * (gam - g0)
    th_cmd, u_g, r2 = _limited_loop(z, og, pg, sg, xm, ap[A_SXG] * (gam_cmd - g0),
                                    th0 + ap[A_KG] * xm[0], ap[A_SG], th0 - thmax, th0 + thmax,
                                    dz, monitor)
    th_cmd += ap[A_W_GAM]
    rate2 = max(rate2, r2)

    # speed loop -> thrust
    xm[0] = ap[A_SXV] * (Vt - ap[A_V0])
    T, u_v, r2 = _limited_loop(z, ov, pv, sv, xm, ap[A_SXV] * (v_c - ap[A_V0]),
                               ap[A_T0] + ap[A_KV] * xm[0], ap[A_SV], ap[A_TMIN], ap[A_TMAX], dz,
                               monitor)
    T += ap[A_W_VEL]
    rate2 = max(rate2, r2)

    # pitch loop -> elevator command, on the measurement through the sensor filter
    sensor_filter_at(z, of, _block(C, C_PF), th - th0, q, dz, xm, True)
    de_cmd, u_p, r2 = _limited_loop(z, op, pp, sp, xm, th_cmd - th0,
                                    ap[A_DE0] + ap[A_KP_TH] * xm[0] + ap[A_KP_Q] * xm[1],
                                    ap[A_SP], -ap[A_DEMAX], ap[A_DEMAX], dz, monitor)
    de_cmd += ap[A_W_PIT]
    rate2 = max(rate2, r2)

    # servo -> actuator moment; the plant input channels, delayed or not
    de_in = ud[1] if delayed & 2 else de_cmd
    w_s = ap[A_WS]
    Ma = ap[A_MA0] + ap[A_JS] * (w_s * w_s * (de_in - de) - 2.0 * ap[A_ZS] * w_s * dde)

    ub[0] = ud[0] if delayed & 1 else T
    ub[1] = Ma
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
    if monitor:
        aux[AUX_RATE] = np.sqrt(rate2)


@njit(inline="always")
def post_step_samples(C):
    """Whether :func:`cascade_post_step` reads the measurement: the piecewise-constant law
    samples it; the projection laws only put their estimates back into their sets (every loop
    runs the same law)."""
    return _block(C, C_PP)[L.LAW] == L.LAW_PIECEWISE


@njit(inline="always")
def cascade_post_step(z, y, C, code, o0, step, dt, xm):
    """After step number ``step`` (length ``dt``), measuring ``y`` (as for
    :func:`cascade_deriv`; read only when :func:`post_step_samples`): each loop's law acts on
    its state (the projection laws put their estimates back into their sets, the
    piecewise-constant law samples the measured state); returns the number of estimates
    clipped. ``xm``: a work vector of 2."""
    _, (op, og, ov, oa, of), sp, sg, sv, sa = layout(code, o0)
    ap = _block(C, C_AP)
    pp = _block(C, C_PP)
    if post_step_samples(C):                # only sampling reads the (filtered) measurement
        sensor_filter_at(z, of, _block(C, C_PF), y[3] - ap[A_TH0], y[4], z, xm, False)
    clips = law_post_step_at(z, op, pp, xm, step, dt, sp[0], sp[1], sp[2])
    xm[0] = ap[A_SXG] * (y[2] - ap[A_G0])
    clips += law_post_step_at(z, og, _block(C, C_PG), xm, step, dt, sg[0], sg[1], sg[2])
    xm[0] = ap[A_SXV] * (y[1] - ap[A_V0])
    clips += law_post_step_at(z, ov, _block(C, C_PV), xm, step, dt, sv[0], sv[1], sv[2])
    if ap[A_OUTER_ALT] != 0.0:
        xm[0] = ap[A_SXH] * (y[0] - ap[A_H0])
        clips += law_post_step_at(z, oa, _block(C, C_PA), xm, step, dt, sa[0], sa[1], sa[2])
    else:
        clips += law_post_step_at(z, oa, _block(C, C_PA), xm, -1, dt, sa[0], sa[1], sa[2])
    return clips


# ---- packing: the one boundary from validated objects to the compiled part ---------------------
@dataclass(frozen=True)
class PackedCascade:
    """The cascade for the compiled loop: its data block ``C``, initial controller state
    ``x0`` (after the plant's states), structure ``code``, the loops' state slices relative to
    the controller's first state, and the designs (to name the states of a result)."""

    C: np.ndarray
    x0: np.ndarray
    code: int
    slices: dict[str, tuple[int, int]]
    laws: dict
    sensor_filter: StructuralFilter = field(default_factory=StructuralFilter)
    filter_slice: tuple[int, int] = (0, 0)

    def split(self, X: np.ndarray) -> dict[str, dict[str, np.ndarray]]:
        """Name the controller's part of a time series of states (``X``: rows of the
        controller states): loop -> {x_hat, theta_hat (or sigma_um_hat), sigma_hat, omega_hat,
        x_filter}."""
        return {loop: self.laws[loop].split_state(X[:, a:b])
                for loop, (a, b) in self.slices.items()}

    def state_names(self) -> list[str]:
        """Every controller state's name, ``<loop>.<part>`` (the loops' laws) and
        ``filter.<channel>_<section>_s<k>`` (the sensor filter), in order."""
        names = []
        for loop, (a, b) in self.slices.items():
            for key, arr in self.laws[loop].split_state(np.zeros((1, b - a))).items():
                width = 1 if np.asarray(arr).ndim == 1 else np.asarray(arr).shape[1]
                names += [f"{loop}.{key}" if width == 1 else f"{loop}.{key}{i + 1}"
                          for i in range(width)]
        return names + [f"filter.{n}" for n in self.sensor_filter.state_names()]



def _measured(x, op_x, state_units) -> dict[str, np.ndarray]:
    """Each loop's measured state at plant state ``x`` (the predictors start there)."""
    return {"pitch": np.array([x[3] - op_x[3], x[4]]),
            "gamma": np.array([state_units["gamma"] * (x[2] - op_x[2])]),
            "velocity": np.array([state_units["velocity"] * (x[1] - op_x[1])]),
            "altitude": np.array([state_units["altitude"] * (x[0] - op_x[0])])}


def pack_cascade(config, gains, op, outer_altitude: bool, x_start=None) -> PackedCascade:
    """Pack an :class:`~l1hsv.autopilot.config.AutopilotConfig` with its synthesised gains
    about the operating point ``op``; the predictors start at the measured loop states of
    ``x_start`` (default: the trim state, where every loop state is zero)."""
    laws = config.laws()
    packed = [np.ascontiguousarray(laws[k].pack(config.law)) for k in LOOPS]
    g = gains.loops
    x, u = op.x, op.u
    ap = np.zeros(N_AP)
    ap[A_H0], ap[A_V0], ap[A_G0] = x[0], x[1], x[2]
    ap[A_TH0], ap[A_DE0], ap[A_T0], ap[A_MA0] = x[3], x[5], u[0], u[1]
    ap[A_KP_TH], ap[A_KP_Q] = g["pitch"].k_x
    ap[A_SP] = g["pitch"].scale
    ap[A_KG], ap[A_SG] = g["gamma"].k_x[0], g["gamma"].scale
    ap[A_KV], ap[A_SV] = g["velocity"].k_x[0], g["velocity"].scale
    ap[A_KH], ap[A_SH] = g["altitude"].k_x[0], g["altitude"].scale
    ap[A_WS], ap[A_ZS], ap[A_JS] = config.servo_omega_rad_s, config.servo_zeta, gains.servo_J
    ap[A_DEMAX], ap[A_TMIN], ap[A_TMAX] = (config.delta_e_max_rad, config.thrust_min_N,
                                           config.thrust_max_N)
    ap[A_THMAX], ap[A_GMAX] = config.theta_cmd_max_rad, config.gamma_cmd_max_rad
    ap[A_OUTER_ALT] = 1.0 if outer_altitude else 0.0
    ap[A_SXG] = g["gamma"].state_unit
    ap[A_SXV] = g["velocity"].state_unit
    ap[A_SXH] = g["altitude"].state_unit
    sf = config.structural_filter
    code = structure_code([(int(p[L.N]), int(p[L.ND]), int(p[L.NTH])) for p in packed],
                          sf.n_states)
    C = pack_block(ap, packed, sf.pack())
    check_block(C, code)
    units = {k: g[k].state_unit for k in ("gamma", "velocity", "altitude")}
    meas = _measured(op.x if x_start is None else x_start, op.x, units)
    x0 = np.concatenate([*(laws[k].initial_state(meas[k]) for k in LOOPS),
                         sf.initial_state(meas["pitch"])])
    end, offs, *_ = layout(code, 0)
    if end != x0.size:
        raise ParameterError("designs", f"structure code {code} gives {end} controller states; "
                                        f"the designs and the filter have {x0.size}")
    bounds = [*offs, end]
    slices = {LOOPS[i]: (int(bounds[i]), int(bounds[i + 1])) for i in range(4)}
    C.setflags(write=False)
    return PackedCascade(C, x0, code, slices, laws, sf, (int(bounds[4]), int(end)))

# ---- the lane form (sim/lanes.py): the cascade's inputs and outputs for B runs at once ---------
#: The rows of a lane buffer (``W[row * B + lane]``) that :func:`lane_inputs`,
#: :func:`lane_outputs` and :func:`lane_pitch_measured` take, in this order: the states being
#: evaluated, the commands [gamma_c, V_c, h_c], the measurement (5), the delayed outputs (2),
#: the delay flags, the plant input (2), aux (:data:`AUX_NAMES`), the filtered pitch
#: measurement (2), the signals between the loops (:data:`N_SIG`), the autopilot vector.
LANE_ROWS = ("z", "commands", "measured", "delayed", "delay_flags", "plant_input", "aux",
             "pitch_measured", "signals", "ap")
#: Signal rows (after ``signals``): the altitude, flight-path and speed loops' measured
#: states, the gamma and pitch commands, the thrust, the largest adaptation rate (squared).
S_XA, S_XG, S_XV, S_GC, S_TC, S_TT, S_RA = range(7)
N_SIG = 7


@njit(inline="always")
def lane_pitch_measured(W, R, B):
    """The pitch loop's measured [theta - theta*, q] of every lane, before the sensor filter."""
    oz, orc, oy, oud, ofl, oub, oaux, oxm, osig, A = R
    for l in range(B):
        W[oxm * B + l] = W[(oy + 3) * B + l] - W[(A + A_TH0) * B + l]
        W[(oxm + 1) * B + l] = W[(oy + 4) * B + l]


@njit(inline="always")
def lane_inputs(W, R, k, l, B):
    """The lane form of :func:`cascade_deriv`'s loop ``k`` of :data:`LOOPS` (for
    :mod:`l1hsv.sim.lanes`): lane ``l``'s measured loop state written to its signal row, and
    (r, nominal, lo, hi, scale) of :func:`_limited_loop`. ``R``: the rows of the lane buffer
    (:data:`LANE_ROWS`), ``B`` its number of lanes."""
    oz, orc, oy, oud, ofl, oub, oaux, oxm, osig, A = R
    if k == 3:                          # altitude -> gamma command
        g0, gmax = W[(A + A_G0) * B + l], W[(A + A_GMAX) * B + l]
        sxh, h0 = W[(A + A_SXH) * B + l], W[(A + A_H0) * B + l]
        x = sxh * (W[oy * B + l] - h0)
        W[(osig + S_XA) * B + l] = x
        return (sxh * (W[(orc + 2) * B + l] - h0), g0 + W[(A + A_KH) * B + l] * x,
                g0 - gmax, g0 + gmax, W[(A + A_SH) * B + l])
    if k == 1:                          # flight path -> pitch command
        g0 = W[(A + A_G0) * B + l]
        th0, thmax = W[(A + A_TH0) * B + l], W[(A + A_THMAX) * B + l]
        sxg = W[(A + A_SXG) * B + l]
        x = sxg * (W[(oy + 2) * B + l] - g0)
        W[(osig + S_XG) * B + l] = x
        return (sxg * (W[(osig + S_GC) * B + l] - g0), th0 + W[(A + A_KG) * B + l] * x,
                th0 - thmax, th0 + thmax, W[(A + A_SG) * B + l])
    if k == 2:                          # speed -> thrust
        sxv, v0 = W[(A + A_SXV) * B + l], W[(A + A_V0) * B + l]
        x = sxv * (W[(oy + 1) * B + l] - v0)
        W[(osig + S_XV) * B + l] = x
        return (sxv * (W[(orc + 1) * B + l] - v0),
                W[(A + A_T0) * B + l] + W[(A + A_KV) * B + l] * x,
                W[(A + A_TMIN) * B + l], W[(A + A_TMAX) * B + l],
                W[(A + A_SV) * B + l])
    th0 = W[(A + A_TH0) * B + l]   # pitch -> elevator command (measured: the filter's)
    demax = W[(A + A_DEMAX) * B + l]
    return (W[(osig + S_TC) * B + l] - th0,
            W[(A + A_DE0) * B + l] + W[(A + A_KP_TH) * B + l] * W[oxm * B + l]
            + W[(A + A_KP_Q) * B + l] * W[(oxm + 1) * B + l], -demax, demax,
            W[(A + A_SP) * B + l])


@njit(inline="always")
def lane_outputs(W, R, k, l, cmd, u, rate2, monitor, dzo, size, B):
    """Lane ``l``'s results of loop ``k`` (:func:`lane_inputs`): the next loop's command, the
    logged signal, the largest rate so far; after the pitch loop the servo, the plant input
    ``[T, M_a]`` and the aux row (:data:`AUX_NAMES`)."""
    oz, orc, oy, oud, ofl, oub, oaux, oxm, osig, A = R
    if k == 3:
        outer = W[(A + A_OUTER_ALT) * B + l] != 0.0
        g0, gmax = W[(A + A_G0) * B + l], W[(A + A_GMAX) * B + l]
        g_c = W[orc * B + l]
        hold = g0 - gmax if g_c < g0 - gmax else (g0 + gmax if g_c > g0 + gmax else g_c)
        W[(osig + S_GC) * B + l] = cmd + W[(A + A_W_ALT) * B + l] if outer else hold
        W[(oaux + 7) * B + l] = u if outer else 0.0
        W[(osig + S_RA) * B + l] = rate2 if outer else 0.0
        for i in range(size):           # a held outer loop's states stay put
            W[(dzo + i) * B + l] = W[(dzo + i) * B + l] if outer else 0.0
    elif k == 1:
        W[(osig + S_TC) * B + l] = cmd + W[(A + A_W_GAM) * B + l]
        W[(oaux + 8) * B + l] = u
        W[(osig + S_RA) * B + l] = max(W[(osig + S_RA) * B + l], rate2)
    elif k == 2:
        W[(osig + S_TT) * B + l] = cmd + W[(A + A_W_VEL) * B + l]
        W[(oaux + 9) * B + l] = u
        W[(osig + S_RA) * B + l] = max(W[(osig + S_RA) * B + l], rate2)
    else:
        de_cmd = cmd + W[(A + A_W_PIT) * B + l]
        fl = W[ofl * B + l]
        d_el = (fl == 2.0) | (fl == 3.0)
        d_th = (fl == 1.0) | (fl == 3.0)
        de_in = W[(oud + 1) * B + l] if d_el else de_cmd
        w_s = W[(A + A_WS) * B + l]
        de = W[(oz + 5) * B + l]
        dde = W[(oz + 6) * B + l]
        Ma = W[(A + A_MA0) * B + l] + W[(A + A_JS) * B + l] * (
            w_s * w_s * (de_in - de) - 2.0 * W[(A + A_ZS) * B + l] * w_s * dde)
        T = W[(osig + S_TT) * B + l]
        W[oub * B + l] = W[oud * B + l] if d_th else T
        W[(oub + 1) * B + l] = Ma
        W[oaux * B + l] = W[(osig + S_GC) * B + l]
        W[(oaux + 1) * B + l] = W[(osig + S_TC) * B + l]
        W[(oaux + 2) * B + l] = de_cmd
        W[(oaux + 3) * B + l] = W[(orc + 1) * B + l]
        W[(oaux + 4) * B + l] = W[(orc + 2) * B + l]
        W[(oaux + 5) * B + l] = T
        W[(oaux + 6) * B + l] = Ma
        W[(oaux + 10) * B + l] = u
        if monitor:
            W[(oaux + AUX_RATE) * B + l] = np.sqrt(max(W[(osig + S_RA) * B + l], rate2))
