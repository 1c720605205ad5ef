"""The closed-loop benchmark's pieces run and agree (a smoke test over short windows; no timing
is asserted)."""

import math

import numpy as np

from benchmarks import closed_loop as B


def test_closed_loop_benchmark_pieces(tmp_path):
    # 2 s with the command step (t = 50 s) inside and not on a step boundary at 2 or 1 ms: the
    # engine splits that step
    case = B.setup(1, t_start=49.001, t_end=51.001)
    assert len(case.breaks) == 1 and math.isclose(case.breaks[0], 0.999, abs_tol=1e-9)
    assert case.grid.size == 101
    ref = B.reference(case)
    eng = [B._with_errors(B.engine_window(case, dt, repeat=1), ref) for dt in (4e-3, 2e-3, 1e-3)]
    for r in eng:
        assert r["success"] and r["clips"] == 0 and r["Y"].shape == ref.shape
        assert math.isfinite(r["err_h_m"]) and math.isfinite(r["err_gamma_rad"])
        assert r["wall_per_sim_s"] > 0
    g = [r["err_gamma_rad"] for r in eng]
    # RK4, fourth order through the step: halving dt cuts the error ~16x (altitude is at its
    # round-off floor over 2 s, so the order shows in gamma)
    assert g[0] > 4 * g[1] > 0 and g[1] > 8 * g[2] > 0
    assert eng[0]["err_h_m"] > eng[1]["err_h_m"]

    rhs = B._rhs(case)
    ivp = [B._with_errors(B.solve_ivp_window(case, rtol, rhs=rhs), ref) for rtol in (1e-4, 1e-7)]
    assert all(r["success"] and r["nfev"] > 0 for r in ivp)
    assert ivp[1]["err_h_m"] < ivp[0]["err_h_m"]
    # solve_ivp with the compiled rhs agrees with the engine
    assert ivp[1]["err_h_m"] < 1e-6 and ivp[1]["err_gamma_rad"] < 1e-9
    nl = B._with_errors(B.nlsys_window(case, 1e-7, rhs=rhs), ref)
    assert nl["success"]
    np.testing.assert_allclose(nl["Y"], ivp[1]["Y"], rtol=1e-9, atol=1e-12)   # it wraps solve_ivp
    m = B.match(ivp, eng[1]["err_h_m"])
    assert m["matched"] is not None and math.isfinite(m["interpolated_wall_per_sim_s"])
    png = B.plot_work_precision([*eng, *ivp, nl], eng[1]["err_h_m"], 1e-10, tmp_path / "wp.png",
                                "smoke")
    assert png.stat().st_size > 0


def test_plain_python_side_figure_runs():
    case = B.setup(1, t_start=49.9, t_end=50.1)
    out = B.plain_python(case, 1e-6)
    ref = B.reference(case)
    for key in ("solve_ivp", "nlsys"):
        r = B._with_errors(out[key], ref)
        assert r["success"] and r["wall_s"] > 0
        assert r["err_h_m"] < 1e-6 and r["err_gamma_rad"] < 1e-9


def test_engine_step_cost_runs():
    r = B.engine_step_cost(1, 2e-3, t_final=2.0, repeat=1)
    assert r["success"] and r["steps"] == 1000 and r["us_per_step"] > 0
