"""Benchmark: the ensemble path (``simulate_many``) against the single path (``simulate``, one
run at a time), with the same workers, on the same runs.

The paper's flight-path manoeuvre (``gamma-step``, 400 s at dt = 2 ms) with the vehicle's
aerodynamic coefficients, mass, inertia and EI dispersed by a few percent (uniform, +-3 %,
seeded), the autopilot designed on the nominal vehicle. All ``--runs`` runs go through
the ensemble path (:func:`l1hsv.simulate_iter`, which :func:`l1hsv.simulate_many` wraps) on
``--workers`` threads, keeping the logs of the sample only (a 400 s log takes 6 MB); the
first ``--sample`` of them also go through :func:`l1hsv.simulate`, one call per run on a pool
of the same number of threads. The two paths' results are compared variable by variable over
the whole logged trajectory:
``max_rel_diff_vs_single`` is the largest max|a - b| / max|b| over every variable and sampled
run (0.0: bit for bit). Before timing, short runs of the structure load (or compile) the compiled
loops of both paths, so neither pays for it.

Prints a table; with ``--json`` one object: ``runs``, ``workers``, ``wall_s``, ``runs_per_s``,
``single_path_runs_per_s``, ``max_rel_diff_vs_single`` and the details (the statuses, the
compiled loop's time per run, the time per run beyond it).

    python benchmarks/ensemble.py [--runs N] [--workers W] [--sample K] [--modes M]
                                  [--controller NAME] [--json]
"""

from __future__ import annotations

import argparse
import json
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor

import numpy as np

#: The dispersed parameters (factors uniform in 1 +- SPREAD).
DISPERSED = ("CL_alpha", "CD0", "CM_alpha", "CM_delta", "m0", "I0", "EI")
SPREAD = 0.03


def cases(runs: int, modes: int, controller: str, seed: int = 1) -> list:
    from l1hsv import Case, Vehicle, load_scenario
    from l1hsv.vehicle.params import paper_params

    nominal = paper_params(modes)
    design = Vehicle(nominal)
    sc = load_scenario("gamma-step")
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(runs):
        f = rng.uniform(1 - SPREAD, 1 + SPREAD, len(DISPERSED))
        params = nominal.replace(**{q: getattr(nominal, q) * fi
                                    for q, fi in zip(DISPERSED, f, strict=True)})
        out.append(Case(sc, Vehicle(params), controller,
                        overrides={"design_vehicle": design}))
    return out


def _rel_diff(a, b) -> float:
    worst = 0.0
    for name in b.dataset.data_vars:
        x, y = a.dataset[name].values, b.dataset[name].values
        if x.shape != y.shape:
            return float("inf")
        both = np.isfinite(x) & np.isfinite(y)
        if not np.array_equal(np.isfinite(x), np.isfinite(y)):
            return float("inf")
        scale = float(np.max(np.abs(y[both]))) if both.any() else 0.0
        d = float(np.max(np.abs(x[both] - y[both]))) if both.any() else 0.0
        worst = max(worst, d / scale if scale > 0 else d)
    return worst


def measure(runs: int, workers: int, sample: int, modes: int, controller: str) -> dict:
    from l1hsv import Case, simulate, simulate_iter
    from l1hsv.sim import lanes as VL

    cs = cases(runs, modes, controller)
    warm = cs[0]
    short = Case(warm.scenario, warm.vehicle, controller,
                 overrides={**warm.overrides, "t_final": 1.0})
    list(simulate_iter([short, short]))      # load the loops: a batch of two, and one run
    simulate(short.vehicle, short.autopilot, short.scenario, short.dt, **short.overrides)
    k = min(sample, runs)
    kept, statuses, loop = {}, Counter(), []
    t = time.perf_counter()
    for i, r in simulate_iter(cs, workers=workers):     # keep only the sample's logs
        statuses[str(r.status)] += 1
        loop.append(r.wall_time_s)
        if i < k:
            kept[i] = r
    wall = time.perf_counter() - t
    many = [kept[i] for i in range(k)]

    def one(c):
        return simulate(c.vehicle, c.autopilot, c.scenario, c.dt, **c.overrides)

    from threadpoolctl import threadpool_limits

    t = time.perf_counter()
    # like with like: one BLAS thread per call, as the ensemble path runs (l1hsv.sim.ensemble)
    with threadpool_limits(limits=1, user_api="blas"), \
            ThreadPoolExecutor(max_workers=workers) as pool:
        single = list(pool.map(one, cs[:k]))
    wall_single = time.perf_counter() - t
    loop = np.array(loop)
    return {"runs": runs, "workers": workers, "modes": modes, "controller": controller,
            "scenario": "gamma-step", "t_final_s": 400.0, "dt_s": 2e-3,
            "wall_s": wall, "runs_per_s": runs / wall,
            "single_path_runs": k, "single_path_wall_s": wall_single,
            "single_path_runs_per_s": k / wall_single,
            "ratio_vs_single": (runs / wall) / (k / wall_single),
            "max_rel_diff_vs_single": max(_rel_diff(a, b)
                                          for a, b in zip(many, single, strict=False)),
            "statuses": dict(statuses),
            "loop_s_per_run_median": float(np.median(loop)),
            "beyond_loop_s_per_run": wall * workers / runs - float(np.mean(loop)),
            "lanes": f"{VL.B} per batch, advanced together (l1hsv.sim.lanes)"}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--sample", type=int, default=50,
                    help="runs also flown through the single path (default 50)")
    ap.add_argument("--modes", type=int, default=1)
    ap.add_argument("--controller", default="paper-l1")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    if a.runs < 1 or a.workers < 1 or a.sample < 1:
        ap.error("--runs, --workers and --sample must be >= 1")
    r = measure(a.runs, a.workers, a.sample, a.modes, a.controller)
    if a.json:
        print(json.dumps(r))
        return 0
    print(f"ensemble benchmark: {r['runs']} runs of gamma-step (400 s, dt 2 ms, {r['modes']} "
          f"mode(s), {r['controller']}), {r['workers']} worker thread(s); lanes "
          f"{r['lanes']}")
    print(f"  ensemble path: {r['wall_s']:8.2f} s  {r['runs_per_s']:7.2f} runs/s   statuses "
          f"{r['statuses']}")
    print(f"  single path:   {r['single_path_wall_s']:8.2f} s  "
          f"{r['single_path_runs_per_s']:7.2f} runs/s   ({r['single_path_runs']} runs)")
    print(f"  ratio {r['ratio_vs_single']:.3f}x; max relative difference "
          f"{r['max_rel_diff_vs_single']:.3g}; compiled loop {r['loop_s_per_run_median']*1e3:.1f}"
          f" ms per run (median), beyond it {r['beyond_loop_s_per_run']*1e3:.1f} ms per run")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
