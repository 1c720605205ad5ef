"""Friendly closed-loop simulation of an L1 controller on a user plant.

The plant is an LTI ``control.StateSpace`` (x' = A x + B u, measured state C x) or a right-hand
side ``rhs(t, x, u) -> dx``. A Numba-compiled ``rhs`` (decorated with ``numba.njit``) runs in a
fully compiled RK4 loop; a plain Python ``rhs`` runs the same loop in Python around the compiled
controller kernels. Plant and controller are integrated together by fixed-step RK4; after each
step the projection law's discrete safeguard (:func:`l1hsv.l1.core.l1_clip`) runs and is counted,
and the piecewise-constant law samples every ``round(Ts/dt)`` steps.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np
from numba.core.registry import CPUDispatcher

from l1hsv._numba import njit
from l1hsv._rk4 import combine, stage
from l1hsv.errors import DesignError
from l1hsv.l1._checks import continuous, finite_vector, input_gain, real_array
from l1hsv.l1.core import l1_clip, l1_deriv_into
from l1hsv.l1.design import L1Design
from l1hsv.l1.piecewise import PiecewiseConstantLaw, pc_deriv_into, pc_sample


@dataclass(frozen=True)
class SimResult:
    """Time series of one closed-loop run (SI as given by the user's plant)."""

    t: np.ndarray
    x: np.ndarray  # plant state (N+1, nx)
    x_meas: np.ndarray  # measured state fed to the controller (N+1, n)
    u: np.ndarray  # control signal (N+1,)
    r: np.ndarray  # reference (N+1,)
    controller: dict  # named controller states (x_hat, estimates, filter)
    clip_count: int  # how often the discrete projection safeguard acted
    status: str  # "ok" or "diverged"

    @property
    def x_tilde(self) -> np.ndarray:
        """Prediction error x_hat - x."""
        return self.controller["x_hat"] - self.x_meas

    def to_dict(self) -> dict:
        out = {"t": self.t, "x": self.x, "x_meas": self.x_meas, "u": self.u, "r": self.r,
               "clip_count": self.clip_count, "status": self.status}
        out.update(self.controller)
        return out


@njit(cache=False)
def _run(rhs, cderiv, cpost, post_arg, xp0, xc0, p, cm, rs, dt, nsteps):
    nx = xp0.shape[0]
    nc = xc0.shape[0]
    xp_hist = np.empty((nsteps + 1, nx))
    xc_hist = np.empty((nsteps + 1, nc))
    u_hist = np.empty(nsteps + 1)
    xp = xp0.copy()
    xc = xc0.copy()
    k1c = np.empty(nc)
    k2c = np.empty(nc)
    k3c = np.empty(nc)
    k4c = np.empty(nc)
    clips = 0
    ok = True
    last = nsteps
    for k in range(nsteps):
        t = k * dt
        xp_hist[k] = xp
        xc_hist[k] = xc
        u = cderiv(xc, cm @ xp, rs[2 * k], p, k1c)
        u_hist[k] = u
        k1p = rhs(t, xp, u)
        xp2 = stage(xp, k1p, 0.5 * dt)
        xc2 = stage(xc, k1c, 0.5 * dt)
        u2 = cderiv(xc2, cm @ xp2, rs[2 * k + 1], p, k2c)
        k2p = rhs(t + 0.5 * dt, xp2, u2)
        xp3 = stage(xp, k2p, 0.5 * dt)
        xc3 = stage(xc, k2c, 0.5 * dt)
        u3 = cderiv(xc3, cm @ xp3, rs[2 * k + 1], p, k3c)
        k3p = rhs(t + 0.5 * dt, xp3, u3)
        xp4 = stage(xp, k3p, dt)
        xc4 = stage(xc, k3c, dt)
        u4 = cderiv(xc4, cm @ xp4, rs[2 * k + 2], p, k4c)
        k4p = rhs(t + dt, xp4, u4)
        xp = combine(xp, k1p, k2p, k3p, k4p, dt)
        xc = combine(xc, k1c, k2c, k3c, k4c, dt)
        clips += cpost(xc, cm @ xp, p, k + 1, post_arg)
        if not (np.all(np.isfinite(xp)) and np.all(np.isfinite(xc))):
            ok = False
            last = k + 1
            break
    xp_hist[last] = xp
    xc_hist[last] = xc
    u_hist[last] = cderiv(xc, cm @ xp, rs[2 * last], p, k1c)
    return xp_hist[:last + 1], xc_hist[:last + 1], u_hist[:last + 1], clips, ok


@njit
def _post_projection(xc, xm, p, k, arg):
    return l1_clip(xc, p)


@njit
def _post_piecewise(xc, xm, p, k, arg):
    if k % arg == 0:
        xc[:] = pc_sample(xc, xm, p)
    return 0


def _lti_rhs(a, b):
    a = np.ascontiguousarray(a, dtype=float)
    b = np.ascontiguousarray(np.ravel(b), dtype=float)

    @njit(cache=False)
    def rhs(t, x, u):
        return a @ x + b * u

    return rhs


#: Most bytes a run's stored series may take (chosen: 2 GiB, a laptop's spare memory; a horizon
#: of 1e6 s at dt = 1e-6 s asked numpy for 14.6 TiB and raised MemoryError)
MAX_RESULT_BYTES = 2 * 1024**3


def _horizon(t_final, dt, width: int) -> tuple[float, float, int]:
    """``(t_final, dt, n_steps)`` checked: finite and > 0, ``t_final`` a whole number of steps
    (1 s at dt = 0.3 s ran to 0.9 s without a word), the stored series (``width`` floats a
    step) within :data:`MAX_RESULT_BYTES`."""
    given = (dt, t_final)
    try:
        dt, t_final = (math.nan if isinstance(v, bool | str) else float(v) for v in given)
    except (TypeError, ValueError, OverflowError):
        dt = t_final = math.nan
    if not (math.isfinite(dt) and math.isfinite(t_final) and dt > 0 and t_final > 0):
        raise DesignError("dt", f"dt and t_final must be finite numbers > 0, got dt = "
                                f"{given[0]!r}, t_final = {given[1]!r}")
    n_steps = round(t_final / dt)
    if n_steps < 1 or abs(n_steps * dt - t_final) > 1e-9 * t_final:
        lo, hi = max(math.floor(t_final / dt), 1) * dt, math.ceil(t_final / dt) * dt
        hint = f"{lo:.6g} s" if f"{lo:.6g}" == f"{hi:.6g}" else f"{lo:.6g} s or {hi:.6g} s"
        raise DesignError("t_final", f"{t_final:g} s is not a whole number of steps dt = "
                                     f"{dt:g} s ({t_final / dt:.6g} steps): give e.g. {hint}")
    need = 8.0 * (n_steps + 1) * width
    if need > MAX_RESULT_BYTES:
        raise DesignError("t_final", f"{n_steps + 1:.3g} samples of {width} numbers would take "
                                     f"{need / 1024**3:.3g} GiB, more than "
                                     f"{MAX_RESULT_BYTES / 1024**3:g} GiB: a longer dt or a "
                                     f"shorter t_final")
    return t_final, dt, n_steps


def _state_vector(value, name: str, n: int | None = None) -> np.ndarray:
    return finite_vector(value, name, n)


def _measure(value) -> np.ndarray:
    m = np.atleast_2d(real_array(value, "measure", "a matrix of finite real numbers"))
    if not np.all(np.isfinite(m)):
        raise DesignError("measure", f"must be a matrix of finite real numbers, got "
                                     f"{value!r:.60}")
    return m


def _called(func, args: tuple, name: str, call: str, when: str = ""):
    """``func(*args)``, its own exception named (a user's function: the first call, made here,
    shows that it runs before the compiled loop does; with ``when``, the run itself, where a
    plain-Python function's error, or a compiled one's own ``raise``, had escaped untyped)."""
    try:
        return func(*args)
    except DesignError:
        raise
    except Exception as exc:       # the user's code or numba's typing of it
        raise DesignError(name, f"{call} raised {type(exc).__name__}{when}: "
                                f"{' '.join(str(exc).split())[:300]}") from exc


def _check_rhs(rhs, x0: np.ndarray) -> None:
    """The plant's ``rhs(0, x0, 0)`` is ``x0.size`` finite real numbers (a scalar had been
    broadcast over the state, freezing the plant with status "ok"; a longer array raised a
    broadcasting error from inside the compiled loop)."""
    out = _called(rhs, (0.0, x0.copy(), 0.0), "plant", "rhs(0, x0, 0)")
    what = f"a numpy array of {x0.size} finite real numbers (dx/dt, one per state of x0)"
    if not isinstance(out, np.ndarray):         # a list failed inside the compiled RK4 stages
        raise DesignError("plant", f"rhs(0, x0, 0) must return {what}, got "
                                   f"{type(out).__name__} {out!r:.60}")
    arr = real_array(out, "plant", f"a function rhs(t, x, u) returning {what}")
    if arr.shape != (x0.size,) or not np.all(np.isfinite(arr)):
        raise DesignError("plant", f"rhs(0, x0, 0) must return {what}, got {out!r:.80}")


def _sample_reference(r, t_half):
    if callable(r):       # the user's own error named with the time it happened (it had escaped)
        raw = [_called(r, (t,), "r", f"r({t:.9g})") for t in t_half]
    else:
        raw = None
    try:
        if raw is not None:
            vals = np.array([float(v) for v in raw])
        elif isinstance(r, bool | str):
            raise TypeError
        else:
            vals = np.full(t_half.shape, float(r))
    except (TypeError, ValueError):
        raise DesignError("r", f"must be a number or a function r(t) giving one, got "
                               f"{r!r:.60}") from None
    if not np.all(np.isfinite(vals)):
        raise DesignError("r", "reference must be finite")
    return vals


def simulate(controller, plant, t_final: float, dt: float, x0, r=0.0, measure=None) -> SimResult:
    """Simulate an L1 controller on a plant.

    Parameters
    ----------
    controller : an :class:`L1Design` (projection laws (9)) or a :class:`PiecewiseConstantLaw`.
    plant : ``control.StateSpace`` with one input and no feedthrough (its C picks the n
        measured states), or ``rhs(t, x, u) -> dx`` (Numba-compiled for speed, or plain
        Python).
    t_final, dt : horizon and fixed RK4 step [s], t_final a whole number of steps; for the
        piecewise law Ts must be a multiple of dt.
    x0 : plant initial state; the predictor starts at the measured initial state.
    r : reference: a constant or a callable r(t).
    measure : (n x nx) matrix selecting the measured state of an ``rhs`` plant (default: the
        first n states).
    """
    t_final, dt, nsteps = _horizon(t_final, dt, 1)
    if isinstance(controller, PiecewiseConstantLaw):
        design = controller.design
        p = controller.pack()
        cderiv, cpost = pc_deriv_into, _post_piecewise
        ratio = controller.Ts / dt
        post_arg = round(ratio)
        if post_arg < 1 or abs(ratio - post_arg) > 1e-9 * ratio:
            raise DesignError("dt", f"Ts = {controller.Ts} must be a multiple of dt = {dt}")
    elif isinstance(controller, L1Design):
        design = controller
        p = design.pack()
        cderiv, cpost, post_arg = l1_deriv_into, _post_projection, 1
    else:
        raise DesignError("controller", "expected an L1Design or a PiecewiseConstantLaw")
    n = design.n
    x0 = _state_vector(x0, "x0")
    if hasattr(plant, "A") and hasattr(plant, "B"):
        continuous(plant, "plant")
        if measure is not None:          # it had been ignored: the LTI plant measures C x
            raise DesignError("measure", "selects the measured state of an rhs(t, x, u) "
                                         "plant; an LTI plant measures C x (set its C)")
        a, b, c, d = (np.asarray(m, dtype=float) for m in (plant.A, plant.B, plant.C, plant.D))
        if b.shape[1] != 1 or c.shape[0] != n:
            raise DesignError("plant", f"LTI plant needs 1 input and {n} outputs (measured x)")
        if np.any(d):          # the measurement is C x: a feedthrough would be dropped unseen
            raise DesignError("plant", f"the LTI plant's D must be zero (the controller "
                                       f"measures C x), got {d.tolist()}")
        if x0.size != a.shape[0]:
            raise DesignError("x0", f"must have {a.shape[0]} entries (the plant's states), got "
                                    f"{x0.size}")
        rhs = _lti_rhs(a, b)
        cm = c
    elif hasattr(plant, "ninputs"):              # a transfer function: a callable, no state
        raise DesignError("plant", f"an LTI plant must be a control.StateSpace (its state is "
                                   f"what the controller measures), got "
                                   f"{type(plant).__name__}: control.ss(plant) gives one")
    elif callable(plant):
        rhs = plant
        if measure is None and x0.size < n:      # eye(n, nx) had measured made-up zeros
            raise DesignError("x0", f"the plant has {x0.size} state(s), fewer than the "
                                    f"design's {n}: give measure, the {n} x {x0.size} matrix "
                                    f"of what the controller measures, or a longer x0")
        cm = np.eye(n, x0.size) if measure is None else _measure(measure)
    else:
        raise DesignError("plant", "expected a control.StateSpace or rhs(t, x, u)")
    if cm.shape != (n, x0.size):
        raise DesignError("measure", f"must be {n} x {x0.size}, got {cm.shape}")
    cm = np.ascontiguousarray(cm)
    if rhs is plant:
        _check_rhs(rhs, x0)
    _horizon(t_final, dt, x0.size + design.state_size() + 2)        # the stored series' size
    t_half = 0.5 * dt * np.arange(2 * nsteps + 1)
    rs = _sample_reference(r, t_half)
    xm0 = cm @ x0
    if isinstance(controller, PiecewiseConstantLaw):
        xc0 = controller.initial_state(xm0)
    else:
        xc0 = design.initial_state(xm0)
    run = _run if isinstance(rhs, CPUDispatcher) else _run.py_func
    xp, xc, u, clips, ok = _called(run, (rhs, cderiv, cpost, post_arg, x0, xc0, p, cm, rs, dt,
                                         nsteps), "plant", "rhs(t, x, u)", " during the run")
    m = xp.shape[0]
    t = dt * np.arange(m)
    xm = xp @ cm.T
    # each law names its own state (the piecewise law's: x_hat, sigma_um_hat, sigma_hat,
    # omega_hat, x_filter; slicing it as the projection law's mislabelled sigma_um as sigma)
    names = (controller if isinstance(controller, PiecewiseConstantLaw) else design).split_state(xc)
    return SimResult(t, xp, xm, u, rs[: 2 * m - 1: 2], names, int(clips),
                     "ok" if ok else "diverged")


@njit(cache=False)
def _run_reference(f, a_m, b, omega, k_g, a_d, b_d, c_d, k, x0, rs, dt, nsteps):
    n = x0.shape[0]
    nd = b_d.shape[0]
    z = np.zeros(n + nd)
    z[:n] = x0
    hist = np.empty((nsteps + 1, n))
    u_hist = np.empty(nsteps + 1)

    def deriv(t, z, r):
        x = z[:n]
        xd = z[n:]
        u = -k * (c_d @ xd)
        eta = omega * u + f(t, x)
        dz = np.empty(n + nd)
        dz[:n] = a_m @ x + b * eta
        dz[n:] = a_d @ xd + b_d * (eta - k_g * r)
        return dz, u

    for i in range(nsteps):
        t = i * dt
        hist[i] = z[:n]
        k1, u = deriv(t, z, rs[2 * i])
        u_hist[i] = u
        k2, _ = deriv(t + 0.5 * dt, stage(z, k1, 0.5 * dt), rs[2 * i + 1])
        k3, _ = deriv(t + 0.5 * dt, stage(z, k2, 0.5 * dt), rs[2 * i + 1])
        k4, _ = deriv(t + dt, stage(z, k3, dt), rs[2 * i + 2])
        z = combine(z, k1, k2, k3, k4, dt)
    hist[nsteps] = z[:n]
    u_hist[nsteps] = -k * (c_d @ z[n:])
    return hist, u_hist


def simulate_reference_system(design: L1Design, f, omega: float, t_final: float, dt: float,
                              x0, r=0.0):
    """The L1 reference system for a plant of form (3) with F(s) = omega:

        x' = A_m x + b (omega u + f(t, x)),  u = -k D(s) (omega u + f(t, x) - k_g r)

    (the non-adaptive controller that knows the uncertainty). Returns (t, x, u).
    ``f(t, x)`` may be Numba-compiled (fast) or plain Python; ``t_final`` a whole number of
    steps ``dt``.
    """
    if not isinstance(design, L1Design):
        raise DesignError("design", f"must be an L1Design, got {type(design).__name__}")
    if not callable(f):
        raise DesignError("f", f"must be a function f(t, x), got {f!r:.60}")
    x0 = _state_vector(x0, "x0", design.n)
    omega = input_gain(omega)          # True, "1" and 0 had been taken
    f0 = _called(f, (0.0, x0.copy()), "f", "f(0, x0)")
    real = (isinstance(f0, numbers.Real) and not isinstance(f0, bool | np.bool_)) or (
        isinstance(f0, np.ndarray) and f0.ndim == 0 and f0.dtype.kind in "iuf")
    if not real or not np.isfinite(f0):           # complex had lost its imaginary part
        raise DesignError("f", f"f(t, x) must return one finite real number (the matched "
                               f"uncertainty), got {f0!r:.60} at t = 0")
    t_final, dt, nsteps = _horizon(t_final, dt, design.n + 2)
    rs = _sample_reference(r, 0.5 * dt * np.arange(2 * nsteps + 1))
    a_d, b_d, c_d = design.D.state_space()
    args = (f, np.array(design.Am), np.array(design.b), float(omega), design.k_g, a_d, b_d,
            c_d, design.k, x0, rs, dt, nsteps)
    run = _run_reference if isinstance(f, CPUDispatcher) else _run_reference.py_func
    x, u = _called(run, args, "f", "f(t, x)", " during the run")
    return dt * np.arange(nsteps + 1), x, u
