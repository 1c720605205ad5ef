"""Benchmark: the compiled closed loop against scipy ``solve_ivp`` and python-control ``nlsys``.

The paper's flight-path manoeuvre (``gamma-step``) on the same model in the same run:

* **engine**: :func:`l1hsv.sim.engine.run_closed_loop`, one Numba-compiled fixed-step RK4 loop
  over plant + servo + the four L1 loops (dt = 1 ms and the default 2 ms, 400 s);
* **solve_ivp**: ``scipy.integrate.solve_ivp(RK45)`` over 60 s from t = 40 s (the step at 50 s
  included), twice: with a Python right-hand side that calls the same compiled derivative (the
  fastest a Python right-hand side of this model can be), and with the pure-Python right-hand
  side (the same source run with ``NUMBA_DISABLE_JIT=1``, in a subprocess, over 4 s around the
  step, scaled per simulated second);
* **nlsys**: ``control.nlsys`` + ``control.input_output_response`` on that right-hand side, same
  window.

It prints microseconds per step (per RK4 step for the engine; per accepted step for the
adaptive solvers, with their function evaluations), the real-time factor, the ratios of wall
time per simulated second, the first-compile cost (a fresh cache in a subprocess) and the whole
``l1hsv simulate`` process with a warm cache. Run: ``python benchmarks/closed_loop.py``.
Targets (issue 4): <= 1.0 us per RK4 step (>= 1000x real time at dt = 1 ms), >= 30x faster than
solve_ivp, >= 40x faster than python-control, ``l1hsv simulate`` <= 1.5 s warm.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time

import numpy as np


def _setup():
    from l1hsv.autopilot.config import paper_autopilot
    from l1hsv.autopilot.synthesis import synthesize
    from l1hsv.scenarios import BUILTIN
    from l1hsv.sim.simulate import pack_autopilot
    from l1hsv.vehicle.linearize import linearize
    from l1hsv.vehicle.model import Vehicle
    from l1hsv.vehicle.trim import trim

    sc = BUILTIN["gamma-step"]
    v = Vehicle.paper()
    ap = paper_autopilot()
    op = trim(v, speed_m_s=sc.start.speed_m_s, altitude_m=sc.start.altitude_m)
    gains = synthesize(ap, op, linearize(op))
    return pack_autopilot(v, ap, gains, op, sc, outer_altitude=False)


def bench_engine(pk, dt, t_final=400.0, repeat=3):
    from l1hsv.sim import engine as E

    n = round(t_final / dt)
    log_every = max(1, round(0.02 / dt))
    D = pk.data
    E.run_closed_loop(pk.z0, dt, 10, 1, D, pk.env, pk.code)
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = E.run_closed_loop(pk.z0, dt, n, log_every, D, pk.env, pk.code)
        best = min(best, time.perf_counter() - t0)
    assert out[4] == E.STATUS_OK
    return {"dt_s": dt, "steps": n, "wall_s": best, "us_per_step": best / n * 1e6,
            "real_time_factor": t_final / best, "wall_per_sim_s": best / t_final,
            "gamma_at_100s_rad": float(out[1][min(round(100.0 / (dt * log_every)),
                                                 out[3] - 1), 2])}


def _python_rhs(pk):
    from l1hsv.sim import engine as E

    return E.closed_loop_rhs(pk.data, pk.code)


def _state_at(pk, t_start):
    """The closed-loop state at ``t_start`` from the engine (trim: the state is constant)."""
    from l1hsv.sim import engine as E

    dt = 1e-3
    out = E.run_closed_loop(pk.z0, dt, round(t_start / dt), round(t_start / dt), pk.data,
                            pk.env, pk.code)
    return out[1][out[3] - 1].copy()


def bench_solve_ivp(pk, t0=40.0, t1=100.0):
    from scipy.integrate import solve_ivp

    rhs = _python_rhs(pk)
    z0 = _state_at(pk, t0)
    rhs(t0, z0)
    start = time.perf_counter()
    sol = solve_ivp(rhs, (t0, t1), z0, method="RK45", rtol=1e-6, atol=1e-9, max_step=0.01)
    wall = time.perf_counter() - start
    steps = sol.t.size - 1
    return {"method": "RK45 rtol 1e-6", "steps": steps, "nfev": int(sol.nfev), "wall_s": wall,
            "us_per_step": wall / steps * 1e6, "real_time_factor": (t1 - t0) / wall,
            "wall_per_sim_s": wall / (t1 - t0), "final_gamma_rad": float(sol.y[2, -1]),
            "success": bool(sol.success)}


def bench_nlsys(pk, t0=40.0, t1=100.0):
    import control

    rhs = _python_rhs(pk)
    z0 = _state_at(pk, t0)
    nz = z0.size
    sys_ = control.nlsys(lambda t, x, u, params: rhs(t, x), None, inputs=1, states=nz,
                         outputs=nz, name="l1hsv_closed_loop")
    T = np.linspace(t0, t1, 601)
    start = time.perf_counter()
    resp = control.input_output_response(sys_, T, np.zeros((1, T.size)), z0,
                                         solve_ivp_method="RK45",
                                         solve_ivp_kwargs={"rtol": 1e-6, "atol": 1e-9,
                                                           "max_step": 0.01})
    wall = time.perf_counter() - start
    return {"method": "input_output_response RK45 rtol 1e-6", "wall_s": wall,
            "real_time_factor": (t1 - t0) / wall, "wall_per_sim_s": wall / (t1 - t0),
            "final_gamma_rad": float(resp.states[2, -1])}


_PURE = """
import json, time
import numpy as np
from scipy.integrate import solve_ivp
import benchmarks.closed_loop as B
pk = B._setup()
rhs = B._python_rhs(pk)
z0 = B._state_at(pk, 48.0)
t0 = time.perf_counter()
sol = solve_ivp(rhs, (48.0, 52.0), z0, method="RK45", rtol=1e-6, atol=1e-9, max_step=0.01)
wall = time.perf_counter() - t0
print(json.dumps({"steps": int(sol.t.size - 1), "nfev": int(sol.nfev), "wall_s": wall,
                  "window_s": 4.0}))
"""


def bench_pure_python():
    """solve_ivp with the right-hand side run as plain Python (NUMBA_DISABLE_JIT=1)."""
    import json
    from pathlib import Path

    root = str(Path(__file__).resolve().parents[1])
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1", "PYTHONPATH": root}
    out = subprocess.run([sys.executable, "-c", _PURE], env=env, capture_output=True, text=True,
                         check=True, cwd=root).stdout
    d = json.loads(out.strip().splitlines()[-1])
    d["us_per_step"] = d["wall_s"] / d["steps"] * 1e6
    d["wall_per_sim_s"] = d["wall_s"] / d["window_s"]
    d["real_time_factor"] = d["window_s"] / d["wall_s"]
    return d


def compile_cost():
    """Cold first call (fresh cache dir) and warm call, in subprocesses."""
    code = ("import time; t=time.perf_counter(); from l1hsv.scenarios import BUILTIN; "
            "from l1hsv.sim.simulate import simulate; t1=time.perf_counter(); "
            "simulate(scenario=BUILTIN['gamma-step'], t_final=1.0); "
            "print(t1-t, time.perf_counter()-t1)")
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "L1HSV_CACHE_DIR": cache}
        cold = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                              text=True, check=True).stdout.split()
        warm = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                              text=True, check=True).stdout.split()
    return {"import_s": float(cold[0]), "cold_first_call_s": float(cold[1]),
            "warm_first_call_s": float(warm[1])}


def cli_process(out_dir):
    exe = [sys.executable, "-m", "l1hsv.cli", "simulate", "gamma-step", "--out", out_dir]
    res = {}
    for label, extra in (("with figures", []), ("no figures", ["--no-figures"])):
        subprocess.run(exe + extra, capture_output=True, check=True)      # warm the cache
        best = np.inf
        for _ in range(3):
            t0 = time.perf_counter()
            subprocess.run(exe + extra, capture_output=True, check=True)
            best = min(best, time.perf_counter() - t0)
        res[label] = best
    return res


def main():
    pk = _setup()
    print("l1hsv closed-loop benchmark: paper's gamma-step, 1 mode, on this machine")
    print(f"python {sys.version.split()[0]}, numpy {np.__version__}, cores {os.cpu_count()}")
    e1 = bench_engine(pk, 1e-3)
    e2 = bench_engine(pk, 2e-3)
    for e in (e1, e2):
        print(f"engine  dt = {e['dt_s'] * 1e3:.0f} ms: {e['us_per_step']:.3f} us per RK4 step, "
              f"{e['real_time_factor']:.0f}x real time ({e['wall_s']:.3f} s for 400 s)")
    s = bench_solve_ivp(pk)
    print(f"solve_ivp {s['method']}: {s['steps']} steps, {s['nfev']} evaluations, "
          f"{s['us_per_step']:.1f} us per step, {s['real_time_factor']:.1f}x real time "
          f"({s['wall_s']:.2f} s for 60 s)")
    pp = bench_pure_python()
    print(f"solve_ivp, pure-Python right-hand side: {pp['steps']} steps, {pp['nfev']} evaluations "
          f"in {pp['window_s']:g} s around the step, {pp['us_per_step']:.0f} us per step, "
          f"{pp['real_time_factor']:.3f}x real time")
    n = bench_nlsys(pk)
    print(f"nlsys     {n['method']}: {n['real_time_factor']:.1f}x real time "
          f"({n['wall_s']:.2f} s for 60 s)")
    print(f"ratio solve_ivp / engine (dt 1 ms), wall per simulated second: "
          f"{s['wall_per_sim_s'] / e1['wall_per_sim_s']:.0f}x")
    print(f"ratio solve_ivp (pure Python) / engine (dt 1 ms), wall per simulated second: "
          f"{pp['wall_per_sim_s'] / e1['wall_per_sim_s']:.0f}x (the window holds the step, "
          f"where the adaptive solver steps most densely)")
    print(f"ratio nlsys / engine (dt 1 ms), wall per simulated second: "
          f"{n['wall_per_sim_s'] / e1['wall_per_sim_s']:.0f}x")
    r1 = s["us_per_step"] / e1["us_per_step"]
    r2 = pp["us_per_step"] / e1["us_per_step"]
    print(f"ratio of microseconds per step: solve_ivp / engine {r1:.0f}x, "
          f"pure-Python solve_ivp / engine {r2:.0f}x")
    print(f"gamma at t = 100 s: engine {e1['gamma_at_100s_rad']:.6g}, "
          f"solve_ivp {s['final_gamma_rad']:.6g}, nlsys {n['final_gamma_rad']:.6g} rad")
    c = compile_cost()
    print(f"first compile (fresh cache): {c['cold_first_call_s']:.1f} s; warm first call "
          f"{c['warm_first_call_s']:.2f} s; imports {c['import_s']:.2f} s")
    with tempfile.TemporaryDirectory() as out:
        p = cli_process(out)
    for label, t in p.items():
        print(f"`l1hsv simulate gamma-step` whole process, warm cache, {label}: {t:.2f} s")


if __name__ == "__main__":
    main()
