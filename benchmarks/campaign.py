"""Benchmark: campaign throughput with 1 and 2 worker processes, and the per-run overhead
beyond the compiled loop.

The paper's flight-path manoeuvre (``gamma-step``, 400 s at dt = 2 ms, 1 mode) with
``paper-printed`` and EI dispersed by 5 % (seeded), N runs through
:func:`l1hsv.studies.run_campaign` with 1 worker (in this process, after a warm-up campaign of
2 runs that loads the compiled code), then 2 worker processes: that figure includes starting the
pool and loading the compiled code from the on-disk cache in each process, as a user's campaign
does; and the steady state: each worker count also flies a campaign of a fifth of the runs, and
the runs beyond it over the time they added give the throughput once the pool is running. Per
run: ``wall_s`` (the whole run in its worker: trim,
linearisation, gains, the loop, the dataset, the metrics) and ``loop_s`` (the compiled loop
alone); their difference is the overhead the ensemble engine and a lean run path would remove.

    python benchmarks/campaign.py [--runs N] [--json]
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np


def _campaign(runs: int):
    from l1hsv.studies import campaign_from_dict

    return campaign_from_dict({
        "campaign": {"name": "bench", "controllers": ["paper-printed"],
                     "scenarios": ["gamma-step"], "runs": runs, "seed": 1},
        "dispersions": {"EI": {"distribution": "normal", "sigma": 0.05}}})


def measure(runs: int) -> dict:
    from l1hsv.studies import run_campaign

    out = {"runs": runs, "scenario": "gamma-step", "t_final_s": 400.0, "dt_s": 2e-3}
    root = Path(tempfile.mkdtemp(prefix="l1hsv-bench-"))
    small = max(4, runs // 5)
    try:
        run_campaign(_campaign(2), root / "warm", workers=1)          # compile / load once
        for w in (1, 2):
            walls = {}
            for n in (small, runs):
                t = time.perf_counter()
                df = run_campaign(_campaign(n), root / f"w{w}-{n}", workers=w).read()
                walls[n] = time.perf_counter() - t
            out[f"workers_{w}_wall_s"] = walls[runs]
            out[f"workers_{w}_runs_per_s"] = runs / walls[runs]
            # steady state: the runs beyond the small campaign over the time they added (the
            # pool's start and each process's loading of the compiled code cancel)
            out[f"workers_{w}_steady_runs_per_s"] = (runs - small) / (walls[runs] - walls[small])
            if w == 1:
                over = (df["wall_s"] - df["loop_s"]).to_numpy()
                out["loop_s_median"] = float(np.median(df["loop_s"]))
                out["overhead_s_median"] = float(np.median(over))
                out["overhead_s_min"] = float(np.min(over))
        out["speedup_2_vs_1"] = out["workers_2_runs_per_s"] / out["workers_1_runs_per_s"]
        out["steady_speedup_2_vs_1"] = (out["workers_2_steady_runs_per_s"]
                                        / out["workers_1_steady_runs_per_s"])
    finally:
        shutil.rmtree(root, ignore_errors=True)
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=40)
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    r = measure(args.runs)
    if args.json:
        print(json.dumps(r))
        return 0
    print(f"{r['runs']} gamma-step runs (400 s, dt 2 ms, 1 mode)")
    for w in (1, 2):
        print(f"  {w} worker(s): {r[f'workers_{w}_wall_s']:.2f} s, "
              f"{r[f'workers_{w}_runs_per_s']:.2f} runs/s")
    print(f"  2 workers against 1: {r['speedup_2_vs_1']:.2f}x with the pool's start")
    for w in (1, 2):
        print(f"  {w} worker(s), steady state: {r[f'workers_{w}_steady_runs_per_s']:.2f} runs/s")
    print(f"  2 workers against 1, steady state: {r['steady_speedup_2_vs_1']:.2f}x")
    print(f"  per run: compiled loop {r['loop_s_median'] * 1e3:.1f} ms (median), overhead "
          f"beyond it {r['overhead_s_median'] * 1e3:.1f} ms (median), "
          f"{r['overhead_s_min'] * 1e3:.1f} ms (min)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
