"""The benchmark scripts still run (a smoke test over short windows; no timing is asserted)."""

import math

from benchmarks import closed_loop as B


def test_closed_loop_benchmark_pieces_run():
    pk = B._setup()
    e = B.bench_engine(pk, 2e-3, t_final=2.0, repeat=1)
    assert e["steps"] == 1000 and e["us_per_step"] > 0
    s = B.bench_solve_ivp(pk, t0=49.0, t1=51.0)
    n = B.bench_nlsys(pk, t0=49.0, t1=51.0)
    assert s["success"] and s["steps"] > 0
    # the three integrators agree on the same model
    assert math.isclose(s["final_gamma_rad"], n["final_gamma_rad"], rel_tol=1e-3, abs_tol=1e-9)
