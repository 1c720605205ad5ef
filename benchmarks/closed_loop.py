"""Benchmark: the compiled closed loop against scipy ``solve_ivp`` and python-control ``nlsys``.

The paper's flight-path manoeuvre (``gamma-step``) on the same model in the same run:

* **engine**: :func:`l1hsv.sim.engine.run_closed_loop`, one Numba-compiled fixed-step RK4 loop
  over plant + servo + the four L1 loops (dt = 1 ms and the default 2 ms, 400 s);
* **solve_ivp**: ``scipy.integrate.solve_ivp(RK45)`` over 60 s from t = 40 s (the step at 50 s
  included), with a Python right-hand side: the model as plain Python (the same sources run
  with ``NUMBA_DISABLE_JIT=1``, in a subprocess, started from the engine's state at t = 40 s),
  and, for reference, a Python function that calls the compiled derivative
  (:func:`l1hsv.sim.engine.closed_loop_rhs`; the fastest a Python right-hand side of this
  model can be);
* **nlsys**: ``control.nlsys`` + ``control.input_output_response`` on the same two right-hand
  sides, same window.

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


def bench_solve_ivp(pk, t0=40.0, t1=100.0, rhs=None, z0=None):
    from scipy.integrate import solve_ivp

    rhs = rhs or _python_rhs(pk)
    z0 = _state_at(pk, t0) if z0 is None else z0
    rhs(t0, z0)
    start = time.perf_counter()
    sol = solve_ivp(rhs, (t0, t1), z0, method="RK45", rtol=1e-6, atol=1e-9, max_step=0.01)
    wall = time.perf_counter() - start
    steps = sol.t.size - 1
    return {"method": "RK45 rtol 1e-6", "steps": steps, "nfev": int(sol.nfev), "wall_s": wall,
            "us_per_step": wall / steps * 1e6, "real_time_factor": (t1 - t0) / wall,
            "wall_per_sim_s": wall / (t1 - t0), "final_gamma_rad": float(sol.y[2, -1]),
            "success": bool(sol.success)}


def bench_nlsys(pk, t0=40.0, t1=100.0, rhs=None, z0=None):
    import control

    rhs = rhs or _python_rhs(pk)
    z0 = _state_at(pk, t0) if z0 is None else z0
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


# run with NUMBA_DISABLE_JIT=1: the same sources as plain Python; the start state (t = 40 s)
# comes from the compiled engine in the parent process
_PURE = """
import json, sys
import numpy as np
import benchmarks.closed_loop as B
pk = B._setup()
z0 = np.load(sys.argv[1])
rhs = B._python_rhs(pk)
s = B.bench_solve_ivp(pk, rhs=rhs, z0=z0)
n = B.bench_nlsys(pk, rhs=rhs, z0=z0)
print(json.dumps({"solve_ivp": s, "nlsys": n}))
"""


def bench_pure_python(pk, t0=40.0):
    """solve_ivp and nlsys over the same window with the right-hand side run as plain Python
    (``NUMBA_DISABLE_JIT=1``, in a subprocess)."""
    import json
    from pathlib import Path

    root = str(Path(__file__).resolve().parents[1])
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1", "PYTHONPATH": root}
    with tempfile.TemporaryDirectory() as tmp:
        start = Path(tmp) / "z0.npy"
        np.save(start, _state_at(pk, t0))
        out = subprocess.run([sys.executable, "-c", _PURE, str(start)], env=env,
                             capture_output=True, text=True, check=True, cwd=root).stdout
    return json.loads(out.strip().splitlines()[-1])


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
    n = bench_nlsys(pk)
    pure = bench_pure_python(pk)
    ps, pn = pure["solve_ivp"], pure["nlsys"]
    print("adaptive solvers over t = 40..100 s (the step at 50 s inside), RK45 rtol 1e-6, "
          "atol 1e-9, max_step 10 ms:")
    for label, r in (("solve_ivp, Python right-hand side (the model as plain Python)", ps),
                     ("nlsys,     Python right-hand side (the model as plain Python)", pn),
                     ("solve_ivp, compiled derivative called from Python", s),
                     ("nlsys,     compiled derivative called from Python", n)):
        steps = f"{r['steps']} steps, {r['us_per_step']:.1f} us per step, " if "steps" in r else ""
        print(f"  {label}: {steps}{r['real_time_factor']:.1f}x real time "
              f"({r['wall_s']:.2f} s for 60 s)")
    base = e1["wall_per_sim_s"]
    print("ratio of wall time per simulated second against the engine at dt = 1 ms:")
    for label, r in (("solve_ivp, Python right-hand side", ps), ("nlsys, Python right-hand side",
                                                                   pn),
                     ("solve_ivp, compiled derivative", s), ("nlsys, compiled derivative", n)):
        print(f"  {label}: {r['wall_per_sim_s'] / base:.0f}x")
    print(f"gamma at t = 100 s: engine {e1['gamma_at_100s_rad']:.6g}, "
          f"solve_ivp {s['final_gamma_rad']:.6g}, nlsys {n['final_gamma_rad']:.6g}, plain Python "
          f"solve_ivp {ps['final_gamma_rad']:.6g} rad")
    c = compile_cost()
    print(f"first compile (fresh cache): {c['cold_first_call_s']:.1f} s; warm first call "
          f"{c['warm_first_call_s']:.2f} s; imports {c['import_s']:.2f} s")
    with tempfile.TemporaryDirectory() as out:
        p = cli_process(out)
    for label, t in p.items():
        print(f"`l1hsv simulate gamma-step` whole process, warm cache, {label}: {t:.2f} s")


if __name__ == "__main__":
    main()
