"""Benchmark: the compiled closed loop against scipy ``solve_ivp`` and python-control ``nlsys``,
with the same compiled right-hand side, at matched accuracy.

The paper's flight-path manoeuvre (``gamma-step``: 0 -> 3 deg at t = 50 s), 1 mode, the
``paper-l1`` autopilot. Every method integrates the same interval, t = 40..100 s (the command
step at 50 s inside), from the same state: the engine's at t = 40 s (run from t = 0 at
dt = 2 ms / 16). The commands are shifted so that the window starts at t = 0 of a packed
scenario; the closed loop is autonomous apart from its commands, so the shift changes nothing.

* **engine**: :func:`l1hsv.sim.engine.runner`, the compiled fixed-step RK4 loop (steps split at
  command breakpoints, fourth order through the step), at dt in {5, 4, 2.5, 2, 1, 0.5} ms;
  the default is 2 ms.
* **solve_ivp**: ``scipy.integrate.solve_ivp`` (RK45 over a grid of rtol; DOP853 and LSODA on a
  few) with the **same compiled derivative** as a Python callable
  (:func:`l1hsv.sim.engine.closed_loop_rhs`); ``atol = 1e-3 rtol`` (scalar), no ``max_step``.
* **nlsys**: ``control.nlsys`` + ``control.input_output_response`` (RK45, the same callable,
  the same tolerances).

The adaptive solvers integrate in two segments, [40, 50-] and [50, 100], restarted at the
command step (a discontinuity of the right-hand side), every solver alike. ``50-`` is the float
just below 50: the right-hand side reads the commands from the right, so a first segment
ending exactly at 50 would have its last stages (Dormand-Prince evaluates two at the step's end)
read the post-step command; the script measures that variant too and prints the difference.

**Accuracy.** The reference is the engine at dt = 2 ms / 16 over the same interval; every
method's error is the maximum over the interval of |h - h_ref| (altitude [m], the slow,
accumulating state; also |gamma - gamma_ref| [rad]) on a common grid every 0.02 s (the engine's
log, ``t_eval`` for solve_ivp, ``T`` for ``input_output_response``). The reference's own floor
(round-off accumulating in h over ~500,000 steps) is estimated as its difference from the engine
at dt = 2 ms / 32 and printed.

**Matched accuracy.** The headline is the cost of solve_ivp RK45 at exactly the engine's
altitude error at its default dt: interpolated (log-log) on RK45's work-precision curve between
the loosest rtol of the grid whose error is at most the engine's and the next looser one; the
run at that grid rtol itself (somewhat more accurate than the engine) is printed beside it.
nlsys the same way (it wraps solve_ivp: at one rtol, the same error). The ratio is wall time per
simulated second over the same interval, adaptive solver / engine at 2 ms (the integration calls
only: no setup; the engine's logging included); the runs behind the headline are timed again,
interleaved, and the best of all timings kept (the machine is shared).

Beside it, labelled, the ratio with the model as **plain Python** (the same sources with
``NUMBA_DISABLE_JIT=1``, in a subprocess) over a short window, t = 48..54 s, from the engine's
state at 48 s (the old script's headline; slow, so short), against the engine over the same
window.

Also: the engine's cost per RK4 step over the whole 400 s manoeuvre (1 and 5 modes, dt = 2 and
1 ms, best of 6 timings, 3 of them interleaved, the runner call only; a run that diverges is
timed over the tens of seconds before its step check flags it) and the real-time factor; a
work-precision diagram (error against wall time per simulated second, log-log) saved as
``closed_loop_work_precision.png`` beside this file (``--out``), with the printed table as
``.txt`` beside it; the targets with the measured values. Options: ``--json`` (one JSON object
on stdout), ``--quick`` (a short smoke run), ``--compile`` (first-compile cost with a fresh
cache, in a subprocess: slow).

    python benchmarks/closed_loop.py [--quick] [--json] [--out PATH] [--compile]
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

SCENARIO = "gamma-step"
#: The interval every method integrates [s] (the command step at 50 s inside).
WINDOW_S = (40.0, 100.0)
#: The short interval of the plain-Python side figure [s].
PLAIN_WINDOW_S = (48.0, 54.0)
#: The common grid the errors are sampled on [s].
SAMPLE_DT = 0.02
#: The engine's default step [s] (l1hsv.sim.simulate.DEFAULT_DT).
DEFAULT_DT = 2e-3
#: Reference step = DEFAULT_DT / REF_DIVISOR; the floor check uses twice that divisor.
REF_DIVISOR = 16
ENGINE_DTS = (5e-3, 4e-3, 2.5e-3, 2e-3, 1e-3, 5e-4)
#: solve_ivp RK45 rtol grid (half decades, 1e-3 .. 1e-9); atol = ATOL_PER_RTOL * rtol.
RK45_RTOLS = tuple(10.0 ** (-k / 2) for k in range(6, 19))
DOP853_RTOLS = (1e-5, 1e-6, 1e-7, 1e-8, 1e-9)
LSODA_RTOLS = (1e-6, 1e-7, 1e-8)
NLSYS_RTOLS = (1e-5, 1e-6, 1e-7, 1e-8)
ATOL_PER_RTOL = 1e-3
STEP_T_FINAL = 400.0

TARGETS = {  # name: (description, bound, kind)
    "ratio_solve_ivp_matched": (">= 30x against matched-accuracy solve_ivp (compiled rhs)",
                                30.0, ">="),
    "ratio_nlsys_matched": (">= 40x against nlsys (compiled rhs, same accuracy)", 40.0, ">="),
    "us_per_step_1mode": ("<= 0.70 us per RK4 step, 1 mode (dt = 2 ms)", 0.70, "<="),
    "us_per_step_5modes": ("<= 1.2 us per RK4 step, 5 modes (dt = 2 ms)", 1.2, "<="),
}

QUICK = {"window": (48.0, 52.0), "plain_window": (49.5, 50.5), "engine_dts": (4e-3, 2e-3, 1e-3),
         "rk45_rtols": (1e-5, 1e-6, 1e-7, 1e-8), "dop853_rtols": (), "lsoda_rtols": (),
         "nlsys_rtols": (), "step_t_final": 20.0, "modes": (1,), "repeat": 1,
         "retime_rounds": 0}
FULL = {"window": WINDOW_S, "plain_window": PLAIN_WINDOW_S, "engine_dts": ENGINE_DTS,
        "rk45_rtols": RK45_RTOLS, "dop853_rtols": DOP853_RTOLS, "lsoda_rtols": LSODA_RTOLS,
        "nlsys_rtols": NLSYS_RTOLS, "step_t_final": STEP_T_FINAL, "modes": (1, 5), "repeat": 3,
        "retime_rounds": 3}


def _log(*args):
    print(*args, file=sys.stderr, flush=True)


# ---- the case: one interval, one start state, one packed closed loop ---------------------------
@dataclasses.dataclass(frozen=True)
class Case:
    """The closed loop packed for the interval [t_start, t_end] of ``scenario``: local time 0 is
    ``t_start`` (commands shifted), ``pk.z0`` the state there; ``breaks``: command breakpoints
    strictly inside, in local time."""

    scenario: str
    n_modes: int
    pk: object
    t_start: float
    t_end: float
    breaks: tuple
    sample_dt: float = SAMPLE_DT

    @property
    def z_start(self) -> np.ndarray:
        return self.pk.z0

    @property
    def duration(self) -> float:
        return self.t_end - self.t_start

    @property
    def n_samples(self) -> int:
        return round(self.duration / self.sample_dt)

    @property
    def grid(self) -> np.ndarray:
        """The common sample times (local)."""
        return np.arange(self.n_samples + 1) / round(1.0 / self.sample_dt)


def _shifted(sc, t0: float, t1: float):
    """``sc`` over [t0, t1] as a scenario starting at 0 (each moving channel as a Series)."""
    from l1hsv.scenarios import CHANNELS, Hold, Scenario, Series

    cmds = {}
    for ch in CHANNELS:
        sig = sc.commands[ch]
        if isinstance(sig, Hold):
            cmds[ch] = sig
            continue
        tb, vb = sc.breakpoints(ch)
        keep = tb > t0
        v0 = float(sc.command(ch, t0)[0])
        cmds[ch] = Series(tuple([0.0, *(tb[keep] - t0)]), tuple([v0, *vb[keep]]))
    return Scenario(f"{sc.name} from {t0:g} s", sc.start, cmds, outer=sc.outer,
                    primary=sc.primary, t_final_s=t1 - t0)


def pack_scenario(n_modes: int, scenario):
    """The paper vehicle (``n_modes``) with the ``paper-l1`` autopilot, trimmed at the
    scenario's start, packed for the compiled loop."""
    from l1hsv.autopilot.config import load_autopilot
    from l1hsv.autopilot.synthesis import synthesize
    from l1hsv.sim.simulate import pack
    from l1hsv.vehicle.linearize import linearize
    from l1hsv.vehicle.model import Vehicle
    from l1hsv.vehicle.trim import trim

    v = Vehicle.paper(n_modes)
    ap = load_autopilot("paper-l1")
    s = scenario.start
    op = trim(v, speed_m_s=s.speed_m_s, altitude_m=s.altitude_m, gamma_rad=s.gamma_rad)
    gains = synthesize(ap, op, linearize(op))
    return pack(v, ap, gains, op, scenario)


def state_at(n_modes: int, t: float, scenario: str = SCENARIO,
             dt: float = DEFAULT_DT / REF_DIVISOR) -> np.ndarray:
    """The closed-loop state at ``t`` from the engine run from t = 0 at step ``dt``."""
    from l1hsv.scenarios import BUILTIN
    from l1hsv.sim import engine as E

    full = pack_scenario(n_modes, BUILTIN[scenario])
    n = round(t / dt)
    if n == 0:
        return full.z0.copy()
    out = E.runner(full.code)(full.z0, dt, n, n, full.data, full.env)
    if out[4] != E.STATUS_OK:
        raise RuntimeError(f"the lead-in run to t = {t} s failed (status {out[4]})")
    return out[1][out[3] - 1].copy()


def setup(n_modes: int = 1, t_start: float = WINDOW_S[0], t_end: float = WINDOW_S[1],
          scenario: str = SCENARIO, z_start=None) -> Case:
    """The :class:`Case` for [t_start, t_end]; the start state from :func:`state_at` unless
    given."""
    from l1hsv.scenarios import BUILTIN, CHANNELS

    sc = BUILTIN[scenario]
    if z_start is None:
        z_start = state_at(n_modes, t_start, scenario)
    shifted = _shifted(sc, t_start, t_end)
    pk = pack_scenario(n_modes, shifted)
    z_start = np.array(z_start, dtype=float)
    if z_start.shape != pk.z0.shape:
        raise ValueError(f"z_start has shape {z_start.shape}, the loop {pk.z0.shape}")
    pk = dataclasses.replace(pk, z0=z_start)
    tb = set()
    for ch in CHANNELS:
        t, _ = shifted.breakpoints(ch)
        tb.update(float(x) for x in t if 0.0 < x < t_end - t_start)
    return Case(scenario, n_modes, pk, float(t_start), float(t_end), tuple(sorted(tb)))


# ---- the methods -------------------------------------------------------------------------------
def _timed_runs(run, pk, dt, n, every, repeat):
    """The best wall time of ``repeat`` calls of the compiled runner (loaded before timing) and
    the last call's output."""
    run(pk.z0, dt, 2, 1, pk.data, pk.env)               # compiled / loaded before timing
    best = math.inf
    for _ in range(max(1, repeat)):
        t0 = time.perf_counter()
        out = run(pk.z0, dt, n, every, pk.data, pk.env)
        best = min(best, time.perf_counter() - t0)
    return best, out


def engine_window(case: Case, dt: float, repeat: int = 3) -> dict:
    """The engine over the case's interval at step ``dt`` (logged on the common grid); wall time
    of the runner call, best of ``repeat``."""
    from l1hsv.sim import engine as E

    every = round(case.sample_dt / dt)
    n = round(case.duration / dt)
    if abs(every * dt - case.sample_dt) > 1e-12 or abs(n * dt - case.duration) > 1e-9:
        raise ValueError(f"dt = {dt} must divide the sample step and the interval")
    run = E.runner(case.pk.code)
    pk = case.pk
    best, out = _timed_runs(run, pk, dt, n, every, repeat)
    ok = out[4] == E.STATUS_OK
    return {"method": "engine", "setting": f"dt {dt * 1e3:g} ms", "dt_s": dt, "steps": n,
            "wall_s": best, "wall_per_sim_s": best / case.duration, "success": bool(ok),
            "t_fail_s": None if ok else case.t_start + out[5] * dt, "clips": int(out[7]),
            "t_stiff_s": None if out[8] < 0 else case.t_start + out[8] * dt,
            "max_rate_dt": float(out[9]), "nfev": 4 * n, "Y": out[1][:out[3]]}


def reference(case: Case, divisor: int = REF_DIVISOR) -> np.ndarray:
    """The engine at DEFAULT_DT / ``divisor`` on the common grid."""
    r = engine_window(case, DEFAULT_DT / divisor, repeat=1)
    if not r["success"]:
        raise RuntimeError("the reference run failed")
    return r["Y"]


def _segments(case: Case):
    """(start, end, t_eval, grid rows) per smooth segment: split at the command breakpoints; a
    segment before a breakpoint ends at the float just below it, and its t_eval ends there."""
    edges = [0.0, *case.breaks, case.duration]
    g = case.grid
    segs = []
    for i in range(len(edges) - 1):
        a, b = edges[i], edges[i + 1]
        if i == len(edges) - 2:
            rows = (g >= a) & (g <= b)
            segs.append((a, b, g[rows], rows))
        else:
            end = float(np.nextafter(b, -np.inf))
            rows = (g >= a) & (g < b)
            segs.append((a, end, np.append(g[rows], end), rows))
    return segs


def _rhs(case: Case):
    from l1hsv.sim import engine as E

    f = E.closed_loop_rhs(case.pk.data, case.pk.code)
    f(0.0, case.z_start)                                 # compiled before timing
    return f


def solve_ivp_window(case: Case, rtol: float, method: str = "RK45", rhs=None,
                     atol: float | None = None, repeat: int = 1,
                     exact_end: bool = False) -> dict:
    """``solve_ivp`` over the case's interval, restarted at each command breakpoint, with the
    compiled derivative (or ``rhs``); best wall time of ``repeat``. ``exact_end``: end the
    segments at the breakpoints themselves (where the rhs reads the later command)."""
    from scipy.integrate import solve_ivp

    rhs = rhs or _rhs(case)
    atol = ATOL_PER_RTOL * rtol if atol is None else atol
    segs = _segments(case)
    if exact_end:
        segs = [(a, e if k == len(segs) - 1 else float(np.nextafter(e, np.inf)),
                 te if k == len(segs) - 1 else np.append(te[:-1], np.nextafter(e, np.inf)), rows)
                for k, (a, e, te, rows) in enumerate(segs)]
    best = math.inf
    for _ in range(max(1, repeat)):
        Y = np.empty((case.grid.size, case.z_start.size))
        z = case.z_start.copy()
        nfev, ok, msg = 0, True, ""
        t0 = time.perf_counter()
        for a, end, te, rows in segs:
            sol = solve_ivp(rhs, (a, end), z, method=method, rtol=rtol, atol=atol, t_eval=te)
            if not sol.success:
                ok, msg = False, sol.message
                break
            nfev += sol.nfev
            Y[rows] = sol.y[:, :int(rows.sum())].T
            z = sol.y[:, -1].copy()
        best = min(best, time.perf_counter() - t0)
        if not ok:
            break
    return {"method": f"solve_ivp {method}", "setting": f"rtol {rtol:.3g}", "rtol": rtol,
            "atol": atol, "wall_s": best, "wall_per_sim_s": best / case.duration,
            "nfev": int(nfev), "success": ok, "message": msg, "Y": Y if ok else None}


def nlsys_window(case: Case, rtol: float, method: str = "RK45", rhs=None,
                 atol: float | None = None, repeat: int = 1) -> dict:
    """``control.nlsys`` + ``control.input_output_response`` over the case's interval, restarted
    at each command breakpoint (no inputs; the commands are inside the rhs)."""
    import control

    rhs = rhs or _rhs(case)
    atol = ATOL_PER_RTOL * rtol if atol is None else atol
    nz = case.z_start.size
    sysn = control.nlsys(lambda t, x, u, params: rhs(t, x), None, inputs=0, states=nz,
                         outputs=nz, name="l1hsv_closed_loop")
    kw = {"rtol": rtol, "atol": atol}
    best = math.inf
    ok, msg = True, ""
    for _ in range(max(1, repeat)):
        Y = np.empty((case.grid.size, nz))
        z = case.z_start.copy()
        t0 = time.perf_counter()
        try:
            for a, _end, te, rows in _segments(case):
                # T spans the segment: it starts at the segment's start even off the grid
                lead = int(te[0] != a)
                T = np.concatenate([[a], te]) if lead else te
                r = control.input_output_response(sysn, T, 0.0, z, solve_ivp_method=method,
                                                  solve_ivp_kwargs=kw)
                Y[rows] = r.states[:, lead:lead + int(rows.sum())].T
                z = r.states[:, -1].copy()
        except RuntimeError as exc:      # input_output_response raises on a solver failure
            ok, msg = False, str(exc)
        best = min(best, time.perf_counter() - t0)
        if not ok:
            break
    return {"method": f"nlsys {method}", "setting": f"rtol {rtol:.3g}", "rtol": rtol,
            "atol": atol, "wall_s": best, "wall_per_sim_s": best / case.duration,
            "nfev": None, "success": ok, "message": msg, "Y": Y if ok else None}


def errors(Y, Yref) -> tuple[float, float]:
    """(max |h - h_ref| [m], max |gamma - gamma_ref| [rad]) over the common grid."""
    from l1hsv.vehicle.kernel import GAMMA, H

    if Y is None or Y.shape != Yref.shape:
        return math.nan, math.nan
    return (float(np.max(np.abs(Y[:, H] - Yref[:, H]))),
            float(np.max(np.abs(Y[:, GAMMA] - Yref[:, GAMMA]))))


def _with_errors(row: dict, Yref) -> dict:
    row["err_h_m"], row["err_gamma_rad"] = errors(row.get("Y"), Yref)
    return row


def match(rows: list[dict], target: float) -> dict:
    """The loosest-rtol row whose altitude error is <= ``target`` (``rows``: one method, any
    order), and the cost interpolated (log-log) at exactly ``target`` between it and the next
    looser row (``looser``). When no row reaches the target, the most accurate row with
    ``reached`` False (its cost is then a lower bound of the matched cost); ``matched`` is None
    without rows."""
    rows = sorted((r for r in rows if r["success"] and math.isfinite(r["err_h_m"])),
                  key=lambda r: -r["rtol"])
    for i, r in enumerate(rows):
        if r["err_h_m"] <= target:
            interp = r["wall_per_sim_s"]
            looser = rows[i - 1] if i > 0 else None
            if i > 0:
                p = rows[i - 1]
                x0, x1 = math.log(p["err_h_m"]), math.log(r["err_h_m"])
                y0, y1 = math.log(p["wall_per_sim_s"]), math.log(r["wall_per_sim_s"])
                if x0 != x1:
                    f = (math.log(target) - x0) / (x1 - x0)
                    interp = math.exp(y0 + f * (y1 - y0))
            return {"matched": r, "reached": True, "looser": looser,
                    "interpolated_wall_per_sim_s": interp}
    if not rows:
        return {"matched": None, "reached": False, "looser": None,
                "interpolated_wall_per_sim_s": math.nan}
    best = min(rows, key=lambda r: r["err_h_m"])
    return {"matched": best, "reached": False, "looser": None,
            "interpolated_wall_per_sim_s": best["wall_per_sim_s"]}


# ---- engine cost per step over the whole manoeuvre ---------------------------------------------
@functools.cache
def _packed_builtin(n_modes: int, scenario: str):
    from l1hsv.scenarios import BUILTIN

    return pack_scenario(n_modes, BUILTIN[scenario])


def engine_step_cost(n_modes: int, dt: float, t_final: float = STEP_T_FINAL, repeat: int = 3,
                     scenario: str = SCENARIO) -> dict:
    """The engine over [0, t_final] of ``scenario`` (logging every 0.02 s, as ``simulate``):
    wall time of the runner call, best of ``repeat``, per RK4 step."""
    from l1hsv.sim import engine as E

    pk = _packed_builtin(n_modes, scenario)
    run = E.runner(pk.code)
    n = round(t_final / dt)
    every = max(1, round(SAMPLE_DT / dt))
    best, out = _timed_runs(run, pk, dt, n, every, repeat)
    ok = out[4] == E.STATUS_OK
    return {"n_modes": n_modes, "dt_s": dt, "steps": n, "t_final_s": t_final, "wall_s": best,
            "us_per_step": best / n * 1e6, "real_time_factor": t_final / best,
            "success": bool(ok), "t_fail_s": None if ok else out[5] * dt,
            "t_stiff_s": None if out[8] < 0 else out[8] * dt}


def engine_step_cost_completed(n_modes: int, dt: float, t_final: float = STEP_T_FINAL,
                               repeat: int = 3) -> dict:
    """:func:`engine_step_cost` over [0, t_final], or, when that run diverges, over the whole
    tens of seconds before its step check first flags it (the cost of steps actually taken, on
    the part of the trajectory that is still sound)."""
    r = engine_step_cost(n_modes, dt, t_final, repeat)
    if r["success"]:
        return r
    t_fail = r["t_fail_s"]
    t_bad = t_fail if r["t_stiff_s"] is None else min(t_fail, r["t_stiff_s"])
    t_ok = max(10.0, 10.0 * math.floor(t_bad / 10.0))
    _log(f"  the run diverges at t = {t_fail:.4g} s: timed over t = 0..{t_ok:g} s instead")
    r = engine_step_cost(n_modes, dt, t_ok, repeat)
    r["diverges_at_s"] = t_fail
    r["flagged_at_s"] = t_bad
    return r


# ---- plain Python (NUMBA_DISABLE_JIT=1) in a subprocess ----------------------------------------
_PLAIN = """
import json, sys
import numpy as np
import benchmarks.closed_loop as B
z0, t0, t1, rtol, repeat, out = (np.load(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3]),
                                 float(sys.argv[4]), int(sys.argv[5]), sys.argv[6])
case = B.setup(1, t0, t1, z_start=z0)
rhs = B._rhs(case)
s = B.solve_ivp_window(case, rtol, rhs=rhs, repeat=repeat)
n = B.nlsys_window(case, rtol, rhs=rhs, repeat=repeat)
np.savez(out, solve_ivp=s.pop("Y"), nlsys=n.pop("Y"))
print(json.dumps({"solve_ivp": s, "nlsys": n}))
"""


def plain_python(case: Case, rtol: float, repeat: int = 1) -> dict:
    """solve_ivp and nlsys over ``case``'s interval with the model run as plain Python (the same
    sources under ``NUMBA_DISABLE_JIT=1``, in a subprocess, from ``case``'s start state)."""
    root = str(Path(__file__).resolve().parents[1])
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1",
           "PYTHONPATH": os.pathsep.join([root, os.environ.get("PYTHONPATH", "")])}
    with tempfile.TemporaryDirectory() as tmp:
        z0 = Path(tmp) / "z0.npy"
        ys = Path(tmp) / "y.npz"
        np.save(z0, case.z_start)
        res = subprocess.run([sys.executable, "-c", _PLAIN, str(z0), repr(case.t_start),
                              repr(case.t_end), repr(rtol), str(repeat), str(ys)], env=env,
                             capture_output=True, text=True, cwd=root)
        if res.returncode != 0:
            raise RuntimeError(f"plain-Python run failed:\n{res.stderr[-3000:]}")
        out = json.loads(res.stdout.strip().splitlines()[-1])
        with np.load(ys) as y:
            out["solve_ivp"]["Y"] = y["solve_ivp"]
            out["nlsys"]["Y"] = y["nlsys"]
    return out


# ---- first compile (optional) ------------------------------------------------------------------
_COMPILE = """
import time
t = time.perf_counter()
import benchmarks.closed_loop as B
from l1hsv.scenarios import BUILTIN
from l1hsv.sim import engine as E
t1 = time.perf_counter()
pk = B.pack_scenario(1, BUILTIN[B.SCENARIO])
t2 = time.perf_counter()
E.runner(pk.code)(pk.z0, 2e-3, 10, 1, pk.data, pk.env)
t3 = time.perf_counter()
E.closed_loop_rhs(pk.data, pk.code)(0.0, pk.z0)
t4 = time.perf_counter()
from l1hsv._numba import SOURCE_KEY
print(t1 - t, t2 - t1, t3 - t2, t4 - t3, SOURCE_KEY)
"""


def compile_cost() -> dict:
    """First process with an empty cache (L1HSV_CACHE_DIR), then a second one on that cache:
    imports, trim + synthesis + pack, the engine's first call, closed_loop_rhs's first call."""
    root = str(Path(__file__).resolve().parents[1])
    res = {}
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "L1HSV_CACHE_DIR": cache,
               "PYTHONPATH": os.pathsep.join([root, os.environ.get("PYTHONPATH", "")])}
        for label in ("cold", "warm"):
            out = subprocess.run([sys.executable, "-c", _COMPILE], env=env, capture_output=True,
                                 text=True, check=True, cwd=root).stdout.split()
            res[label] = dict(zip(("import_s", "pack_s", "engine_first_call_s",
                                   "rhs_first_call_s"), map(float, out[:4]), strict=True))
            res[label]["source_key"] = out[4]
    # an edit of the compiled sources between the two processes makes the second one compile too
    res["same_sources"] = res["cold"]["source_key"] == res["warm"]["source_key"]
    return res


# ---- the work-precision diagram ----------------------------------------------------------------
_STYLE = {"engine": ("C3", "o", "-"), "solve_ivp RK45": ("C0", "s", "-"),
          "solve_ivp DOP853": ("C2", "^", "--"), "solve_ivp LSODA": ("C4", "v", ":"),
          "nlsys RK45": ("C1", "D", "-")}


def _decade(rtol) -> bool:
    return rtol is not None and abs(math.log10(rtol) - round(math.log10(rtol))) < 1e-6


def plot_work_precision(rows: list[dict], engine_err: float, floor: float, path, title: str,
                        headline=()):
    """Error against cost, log-log: one line per method (rows of :func:`run`), the matched
    grid settings ringed, the ``headline`` points ((error, cost, method) interpolated at the
    engine's error) starred, the engine's error at 2 ms and the reference's floor marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 5.2))
    ax.set_xscale("log")
    ax.set_yscale("log")
    for method in dict.fromkeys(r["method"] for r in rows):
        pts = [r for r in rows if r["method"] == method and r["success"]
               and math.isfinite(r["err_h_m"])]
        if not pts:
            continue
        color, marker, ls = _STYLE.get(method, ("k", "x", "-"))
        label = method if method == "engine" else f"{method} (compiled rhs)"
        ax.plot([r["err_h_m"] for r in pts], [r["wall_per_sim_s"] for r in pts], ls=ls,
                marker=marker, color=color, label=label, ms=5)
        placed = []     # labelled points (log10 error, log10 cost): a label near one is left
        for r in pts:   # out (RK45's loose tolerances reach almost the same error)
            if str(r.get("note", "")).startswith("matched"):
                ax.plot(r["err_h_m"], r["wall_per_sim_s"], "o", ms=11, mfc="none", mec="k",
                        mew=0.9)
            if method == "engine":
                text = r["setting"].replace("dt ", "")
            elif method in ("solve_ivp RK45", "nlsys RK45") and _decade(r.get("rtol")):
                text = f"{r['rtol']:.0e}".replace("e-0", "e-")
            else:
                continue
            xy = (math.log10(r["err_h_m"]), math.log10(r["wall_per_sim_s"]))
            if any(abs(xy[0] - a) < 0.25 and abs(xy[1] - b) < 0.08 for a, b in placed):
                continue
            placed.append(xy)
            ax.annotate(text, (r["err_h_m"], r["wall_per_sim_s"]), fontsize=7, color=color,
                        textcoords="offset points",
                        xytext=(4, 4) if method != "solve_ivp RK45" else (2, -11))
    ax.plot([], [], "o", ms=11, mfc="none", mec="k", mew=0.9,
            label="loosest grid rtol at the engine's accuracy")
    for x, y, method in headline:
        if math.isfinite(x) and math.isfinite(y):
            ax.plot(x, y, "*", ms=12, color=_STYLE.get(method, ("k",))[0], mec="k", mew=0.6)
    if headline:
        ax.plot([], [], "*", ms=12, color="w", mec="k", mew=0.6,
                label="interpolated at the engine's error (headline)")
    ax.autoscale_view()
    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    ax.axvline(engine_err, color="0.4", ls="--", lw=0.8)
    ax.text(engine_err, y1, " engine's error at 2 ms", fontsize=7, va="top", color="0.3")
    if math.isfinite(floor) and 0 < floor:
        x0 = min(x0, floor / 3)
        ax.axvspan(x0, floor, color="0.88", zorder=0)
        ax.text(floor, y0, "reference\nfloor ", fontsize=7, ha="right", va="bottom",
                color="0.35")
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_xlabel("max |h - h_ref| over the interval [m]")
    ax.set_ylabel("wall time per simulated second [s]")
    ax.set_title(title, fontsize=9)
    ax.grid(True, which="both", lw=0.3, alpha=0.6)
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


# ---- the run -----------------------------------------------------------------------------------
def _fmt_err(x):
    return "   n/a   " if not math.isfinite(x) else f"{x:9.2e}"


def _table(rows, base):
    lines = [f"{'method':<18} {'setting':<14} {'ms/sim s':>9} {'x engine':>9} {'nfev':>8} "
             f"{'max|dh| m':>9} {'max|dgam|':>9}  note"]
    for r in rows:
        note = r.get("note", "")
        if not r["success"]:
            note = (f"diverged at t = {r['t_fail_s']:.4g} s" if r.get("t_fail_s") is not None
                    else f"failed: {r.get('message', '')}")
        nfev = "" if r.get("nfev") is None else str(r["nfev"])
        lines.append(f"{r['method']:<18} {r['setting']:<14} {r['wall_per_sim_s'] * 1e3:9.3f} "
                     f"{r['wall_per_sim_s'] / base:9.1f} {nfev:>8} {_fmt_err(r['err_h_m'])} "
                     f"{_fmt_err(r['err_gamma_rad'])}  {note}")
    return lines


def run(cfg: dict, out_path, do_compile: bool = False) -> tuple[dict, list[str]]:
    """Every measurement of the benchmark for ``cfg`` (:data:`FULL` or :data:`QUICK`); returns
    (the key figures, the printed report's lines)."""
    import platform

    import control
    import scipy

    from l1hsv._numba import SOURCE_KEY
    from l1hsv.sim.simulate import DEFAULT_DT as SIM_DT

    if SIM_DT != DEFAULT_DT:
        _log(f"note: l1hsv's default step is now {SIM_DT} s; this script measures {DEFAULT_DT} s")
    rep = cfg["repeat"]
    t0, t1 = cfg["window"]
    L = []
    L.append(f"l1hsv closed-loop benchmark ({SCENARIO}, paper-l1 autopilot), this machine: "
             f"python {platform.python_version()}, numpy {np.__version__}, scipy "
             f"{scipy.__version__}, control {control.__version__}, {os.cpu_count()} cores; "
             f"compiled-source key {SOURCE_KEY}, {_git_describe()}")

    # the engine's cost per step over the whole manoeuvre
    steps = {}
    for modes in cfg["modes"]:
        for dt in (DEFAULT_DT, DEFAULT_DT / 2):
            _log(f"engine cost per step: {modes} mode(s), dt {dt * 1e3:g} ms "
                 "(the first call of a structure compiles it: ~1-2 min once, then cached)")
            steps[(modes, dt)] = engine_step_cost_completed(modes, dt, cfg["step_t_final"], rep)
    for k in range(cfg["retime_rounds"]):      # again, interleaved (a shared machine)
        _log(f"engine cost per step again, interleaved, round {k + 1} of {cfg['retime_rounds']}")
        for (modes, dt), s in steps.items():
            again = engine_step_cost(modes, dt, s["t_final_s"], repeat=1)
            if again["wall_s"] < s["wall_s"]:
                s.update({key: again[key] for key in ("wall_s", "us_per_step",
                                                      "real_time_factor")})

    # the window
    _log(f"setup: engine from t = 0 to {t0:g} s at dt {DEFAULT_DT / REF_DIVISOR * 1e3:g} ms")
    case = setup(1, t0, t1)
    ref = reference(case)
    floor = errors(reference(case, 2 * REF_DIVISOR), ref)
    rows = []
    for dt in cfg["engine_dts"]:
        _log(f"engine dt {dt * 1e3:g} ms")
        r = _with_errors(engine_window(case, dt, repeat=max(rep, 5)), ref)
        notes = []
        if r["clips"]:
            notes.append(f"{r['clips']} projection clips")
        if r["t_stiff_s"] is not None:
            notes.append(f"step check: rate x dt up to {r['max_rate_dt']:.3g} "
                         f"(from t = {r['t_stiff_s']:.4g} s)")
        r["note"] = "; ".join(notes)
        rows.append(r)
    eng = next(r for r in rows if r["dt_s"] == DEFAULT_DT)
    target = eng["err_h_m"]
    rhs = _rhs(case)
    for method, key in (("RK45", "rk45_rtols"), ("DOP853", "dop853_rtols"),
                        ("LSODA", "lsoda_rtols")):
        for rtol in cfg[key]:
            _log(f"solve_ivp {method} rtol {rtol:.3g}")
            rows.append(_with_errors(solve_ivp_window(case, rtol, method, rhs, repeat=rep), ref))
    rk45 = [r for r in rows if r["method"] == "solve_ivp RK45"]
    m = match(rk45, target)
    ivp = m["matched"]
    if ivp is None:
        raise RuntimeError("every solve_ivp RK45 run failed")
    ivp["note"] = "matched" if m["reached"] else "most accurate (engine's error not reached)"
    rtol_m = ivp["rtol"]
    nl_rows = []
    bracket = {rtol_m} | ({m["looser"]["rtol"]} if m["looser"] is not None else set())
    for rtol in sorted({*cfg["nlsys_rtols"], *bracket}, reverse=True):
        _log(f"nlsys RK45 rtol {rtol:.3g}")
        r = _with_errors(nlsys_window(case, rtol, "RK45", rhs, repeat=max(1, rep - 1)), ref)
        nl_rows.append(r)
    rows.extend(nl_rows)
    nl = next(r for r in nl_rows if r["rtol"] == rtol_m)
    nl["note"] = "matched (same rtol)" if m["reached"] else "the same rtol"
    _log("solve_ivp RK45 ending the first segment exactly at the step")
    exact = _with_errors(solve_ivp_window(case, rtol_m, "RK45", rhs, repeat=rep,
                                          exact_end=True), ref)
    # the headline's runs again, interleaved (a shared machine: the best of all the timings)
    head = [eng, ivp, nl, exact]
    if m["looser"] is not None:
        head += [m["looser"], next(r for r in nl_rows if r["rtol"] == m["looser"]["rtol"])]
    for k in range(cfg["retime_rounds"]):
        _log(f"the headline's runs again, interleaved, round {k + 1} of {cfg['retime_rounds']}")
        for r in head:
            if r["method"] == "engine":
                again = engine_window(case, r["dt_s"], repeat=3)
            elif r["method"] == "nlsys RK45":
                again = nlsys_window(case, r["rtol"], "RK45", rhs)
            else:
                again = solve_ivp_window(case, r["rtol"], "RK45", rhs, exact_end=r is exact)
            if again["wall_s"] < r["wall_s"]:
                r["wall_s"], r["wall_per_sim_s"] = again["wall_s"], again["wall_per_sim_s"]
    base = eng["wall_per_sim_s"]
    m = match(rk45, target)
    mn = match(nl_rows, target)
    others = {}
    for method in ("DOP853", "LSODA"):
        mm = match([r for r in rows if r["method"] == f"solve_ivp {method}"], target)
        if mm["matched"] is not None and mm["reached"]:
            mm["matched"]["note"] = "matched"
            others[method] = mm["matched"]

    # plain Python, short window, against the engine and the compiled rhs on the same window
    p0, p1 = cfg["plain_window"]
    _log(f"plain Python (NUMBA_DISABLE_JIT=1, subprocess), t = {p0:g}..{p1:g} s")
    pcase = setup(1, p0, p1)
    pref = reference(pcase)
    peng = _with_errors(engine_window(pcase, DEFAULT_DT, repeat=max(rep, 5)), pref)
    pivp_c = _with_errors(solve_ivp_window(pcase, rtol_m, "RK45", repeat=rep), pref)
    pnl_c = _with_errors(nlsys_window(pcase, rtol_m, "RK45", repeat=rep), pref)
    pure = plain_python(pcase, rtol_m, repeat=rep)
    pivp = _with_errors(pure["solve_ivp"], pref)
    pnl = _with_errors(pure["nlsys"], pref)

    compile_res = compile_cost() if do_compile else None

    # ---- report
    e1 = steps[(1, DEFAULT_DT)]
    L.append("")
    L.append("Engine cost per RK4 step, whole manoeuvre (t = 0..{:g} s, logging every 0.02 s, "
             "runner call only, best of {}):".format(cfg["step_t_final"],
                                                    rep + cfg["retime_rounds"]))
    for (mo, dt), s in steps.items():
        note = ("" if "diverges_at_s" not in s else
                f"; with {mo} modes this run diverges at t = {s['diverges_at_s']:.4g} s, "
                f"flagged by the step check from {s['flagged_at_s']:.4g} s: timed over "
                f"t = 0..{s['t_final_s']:g} s")
        L.append(f"  {mo} mode{'s' if mo > 1 else ' '}  dt {dt * 1e3:g} ms: "
                 f"{s['us_per_step']:6.3f} us per step, {s['real_time_factor']:7.0f}x real time "
                 f"({s['wall_s'] * 1e3:.1f} ms for {s['t_final_s']:g} s{note})")
    L.append("")
    L.append(f"Interval t = {t0:g}..{t1:g} s for every method, from the engine's state at "
             f"t = {t0:g} s; the command step at t = {t0 + case.breaks[0]:g} s inside."
             if case.breaks else f"Interval t = {t0:g}..{t1:g} s for every method.")
    L.append(f"Reference: the engine at dt = {DEFAULT_DT / REF_DIVISOR * 1e3:g} ms; its floor "
             f"(difference from dt = {DEFAULT_DT / (2 * REF_DIVISOR) * 1e3:g} ms, round-off): "
             f"{floor[0]:.2e} m in h, {floor[1]:.2e} rad in gamma. Errors: max over the "
             f"interval on a grid every {SAMPLE_DT:g} s.")
    L.append("Adaptive solvers: restarted at the command step (segments [t0, step-] and "
             "[step, t1], step- = the float below it), atol = 1e-3 rtol, no max_step; "
             "the right-hand side is the engine's compiled derivative (closed_loop_rhs).")
    L.append("")
    L += _table(rows, base)
    L.append("")
    clips = eng["clips"]
    L.append(f"Engine projection clips at dt = 2 ms: {clips} (the adaptive solvers' rhs has no "
             "post-step projection; without clips the two integrate the same dynamics; the "
             "clips at longer steps are the step's error, above).")
    if eng["t_stiff_s"] is not None:
        L.append(f"Engine at dt = 2 ms: its step check flags the run from t = "
                 f"{eng['t_stiff_s']:.4g} s (fastest adaptive-law rate x dt up to "
                 f"{eng['max_rate_dt']:.3g} > 2.5); the run stays stable, its error is the one "
                 "above; at 5 ms the step clips and loses accuracy.")
    L.append(f"First segment ending exactly at the step instead of just below it (RK45 rtol "
             f"{rtol_m:.3g}): max|dh| {exact['err_h_m']:.2e} m instead of {ivp['err_h_m']:.2e} m, "
             f"{exact['wall_per_sim_s'] * 1e3:.3f} ms per simulated s instead of "
             f"{ivp['wall_per_sim_s'] * 1e3:.3f} (its last stages read the post-step command).")
    ratio_ivp_grid = ivp["wall_per_sim_s"] / base
    ratio_ivp = m["interpolated_wall_per_sim_s"] / base
    ratio_nl_grid = nl["wall_per_sim_s"] / base
    ratio_nl = mn["interpolated_wall_per_sim_s"] / base
    ratio_pivp = pivp["wall_per_sim_s"] / peng["wall_per_sim_s"]
    ratio_pnl = pnl["wall_per_sim_s"] / peng["wall_per_sim_s"]
    lo = m["looser"]
    how = (f"interpolated log-log on the work-precision curve between rtol {lo['rtol']:.3g} "
           f"(max|dh| {lo['err_h_m']:.2e} m) and {rtol_m:.3g} ({ivp['err_h_m']:.2e} m)"
           if lo is not None else f"rtol {rtol_m:.3g}, the loosest of the grid"
           if m["reached"] else f"rtol {rtol_m:.3g}, the most accurate of the grid")
    L.append("")
    L.append(f"HEADLINE: same compiled right-hand side, matched accuracy (max|dh| = the engine's "
             f"{target:.2e} m at dt = 2 ms), wall time per simulated second over "
             f"t = {t0:g}..{t1:g} s:")
    if not m["reached"]:
        L.append("  (no rtol of the grid reaches the engine's error: the most accurate one is "
                 "used, so the ratios below are lower bounds)")
    L.append(f"  engine RK4 dt 2 ms               {base * 1e3:8.3f} ms/s")
    L.append(f"  solve_ivp RK45, matched          {m['interpolated_wall_per_sim_s'] * 1e3:8.3f} "
             f"ms/s  -> {ratio_ivp:5.1f}x")
    L.append(f"  nlsys RK45, matched              {mn['interpolated_wall_per_sim_s'] * 1e3:8.3f} "
             f"ms/s  -> {ratio_nl:5.1f}x")
    L.append(f"  matched = {how}; atol = 1e-3 rtol.")
    if lo is not None:
        L.append(f"  The run at rtol {rtol_m:.3g} itself (the loosest of the grid with max|dh| <= "
                 f"the engine's; {ivp['err_h_m'] / target:.2g}x its error): solve_ivp "
                 f"{ratio_ivp_grid:.1f}x, nlsys {ratio_nl_grid:.1f}x.")
    for method, r in others.items():
        L.append(f"  solve_ivp {method}, loosest grid rtol at matched accuracy ({r['rtol']:.3g}): "
                 f"{r['wall_per_sim_s'] / base:.1f}x.")
    L.append(f"  gamma errors at rtol {rtol_m:.3g}: engine {eng['err_gamma_rad']:.2e}, solve_ivp "
             f"{ivp['err_gamma_rad']:.2e}, nlsys {nl['err_gamma_rad']:.2e} rad")
    L.append("")
    L.append(f"SIDE FIGURE (not the headline): the model as PLAIN PYTHON (NUMBA_DISABLE_JIT=1), "
             f"RK45 rtol {rtol_m:.3g}, over the short interval t = {p0:g}..{p1:g} s "
             f"(per simulated second, against the engine at 2 ms over the same interval, "
             f"{peng['wall_per_sim_s'] * 1e3:.3f} ms/s):")
    for label, pr, cr in (("solve_ivp", pivp, pivp_c), ("nlsys    ", pnl, pnl_c)):
        L.append(f"  {label} plain-Python rhs {pr['wall_per_sim_s'] * 1e3:9.2f} ms/s -> "
                 f"{pr['wall_per_sim_s'] / peng['wall_per_sim_s']:6.0f}x   (compiled rhs, same "
                 f"interval: {cr['wall_per_sim_s'] / peng['wall_per_sim_s']:.1f}x; errors "
                 f"{pr['err_h_m']:.2e} / {cr['err_h_m']:.2e} m)")
    figures = {
        "us_per_step_1mode": e1["us_per_step"],
        "us_per_step_1mode_dt_1ms": steps[(1, DEFAULT_DT / 2)]["us_per_step"],
        "real_time_factor_1mode": e1["real_time_factor"],
        "real_time_factor_1mode_dt_1ms": steps[(1, DEFAULT_DT / 2)]["real_time_factor"],
    }
    if (5, DEFAULT_DT) in steps:
        figures.update({
            "us_per_step_5modes": steps[(5, DEFAULT_DT)]["us_per_step"],
            "us_per_step_5modes_dt_1ms": steps[(5, DEFAULT_DT / 2)]["us_per_step"],
            "real_time_factor_5modes": steps[(5, DEFAULT_DT)]["real_time_factor"]})
    figures["engine_step_cost"] = list(steps.values())
    figures["source_key"] = SOURCE_KEY
    figures["git"] = _git_describe()
    figures.update({
        "window_s": [t0, t1], "plain_python_window_s": [p0, p1],
        "engine_wall_per_sim_s": base,
        "ratio_solve_ivp_matched": ratio_ivp,
        "ratio_nlsys_matched": ratio_nl,
        "ratio_solve_ivp_matched_grid_rtol": ratio_ivp_grid,
        "ratio_nlsys_matched_grid_rtol": ratio_nl_grid,
        "ratio_solve_ivp_plain_python": ratio_pivp,
        "ratio_nlsys_plain_python": ratio_pnl,
        "ratio_solve_ivp_compiled_plain_window": pivp_c["wall_per_sim_s"] / peng["wall_per_sim_s"],
        "ratio_nlsys_compiled_plain_window": pnl_c["wall_per_sim_s"] / peng["wall_per_sim_s"],
        "matched_rtol": rtol_m, "matched_atol": ivp["atol"], "matched_reached": m["reached"],
        "error_h_m": {"engine_2ms": target, "solve_ivp_matched": ivp["err_h_m"],
                      "nlsys_matched": nl["err_h_m"], "reference_floor": floor[0],
                      "solve_ivp_exact_end": exact["err_h_m"]},
        "error_gamma_rad": {"engine_2ms": eng["err_gamma_rad"],
                            "solve_ivp_matched": ivp["err_gamma_rad"],
                            "nlsys_matched": nl["err_gamma_rad"], "reference_floor": floor[1]},
        "ratio_other_methods_matched": {k: r["wall_per_sim_s"] / base for k, r in others.items()},
        "engine_2ms_clips": clips, "engine_2ms_max_rate_dt": eng["max_rate_dt"],
        "work_precision": [{k: v for k, v in r.items() if k not in ("Y",)} for r in rows],
    })
    L.append("")
    L.append("Targets:")
    met = {}
    for key, (desc, bound, kind) in TARGETS.items():
        if key not in figures:
            continue
        v = figures[key]
        ok = v >= bound if kind == ">=" else v <= bound
        met[key] = ok
        unit = "x" if key.startswith("ratio") else " us"
        L.append(f"  {desc:<60} measured {v:7.3g}{unit}  {'met' if ok else 'NOT MET'}")
    figures["targets_met"] = met
    if compile_res:
        c, w = compile_res["cold"], compile_res["warm"]
        L.append("")
        L.append(f"First compile, fresh cache (1 mode): pack (trim, synthesis) "
                 f"{c['pack_s']:.1f} s, engine first call {c['engine_first_call_s']:.1f} s, "
                 f"closed_loop_rhs first call {c['rhs_first_call_s']:.2f} s; imports "
                 f"{c['import_s']:.2f} s. Warm cache: {w['pack_s']:.2f} s, "
                 f"{w['engine_first_call_s']:.2f} s, {w['rhs_first_call_s']:.2f} s."
                 + ("" if compile_res["same_sources"] else " (The sources changed between the "
                    "two processes: the warm figures include a compile.)"))
        figures["compile"] = compile_res
    title = (f"{SCENARIO}, t = {t0:g}..{t1:g} s, 1 mode: work-precision (same compiled rhs; "
             f"reference engine at {DEFAULT_DT / REF_DIVISOR * 1e3:g} ms)")
    fig = plot_work_precision(rows, target, floor[0], out_path, title,
                              headline=[(target, m["interpolated_wall_per_sim_s"],
                                         "solve_ivp RK45"),
                                        (target, mn["interpolated_wall_per_sim_s"],
                                         "nlsys RK45")] if m["reached"] else [])
    txt = Path(fig).with_suffix(".txt")
    txt.write_text("\n".join(L) + "\n")
    L.append("")
    L.append(f"Work-precision diagram: {fig}; this table: {txt}")
    figures["figure"] = str(fig)
    figures["table"] = str(txt)
    return figures, L


def _git_describe() -> str:
    """The commit and whether the work tree differs from it (for the record of a run)."""
    root = Path(__file__).resolve().parents[1]
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, text=True,
                              capture_output=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=root, text=True, capture_output=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return "git: unknown"
    return f"git {head}{' + uncommitted changes' if dirty.strip() else ''}"


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return None if not math.isfinite(float(x)) else float(x)
    if isinstance(x, (np.integer, np.bool_)):
        return x.item()
    return x


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="a short smoke run (t = 48..52 s, few "
                    "settings, 1 mode, no repeats)")
    ap.add_argument("--json", action="store_true", help="print one JSON object (the key "
                    "figures) instead of the table")
    ap.add_argument("--out", default=None, help="work-precision PNG (default: "
                    "benchmarks/closed_loop_work_precision.png; --quick: in the temp dir)")
    ap.add_argument("--compile", action="store_true", help="also time the first compile with a "
                    "fresh cache, in subprocesses (slow: minutes)")
    args = ap.parse_args(argv)
    cfg = QUICK if args.quick else FULL
    if args.out:
        out = Path(args.out)
    elif args.quick:
        out = Path(tempfile.gettempdir()) / "closed_loop_work_precision_quick.png"
    else:
        out = Path(__file__).with_name("closed_loop_work_precision.png")
    figures, lines = run(cfg, out, do_compile=args.compile)
    if args.json:
        print(json.dumps(_jsonable(figures)))
    else:
        print("\n".join(lines))


if __name__ == "__main__":
    main()
