"""The ensemble path: ``simulate_many`` gives, for every case, what ``simulate`` gives, bit for
bit, whatever the batch it shares, the workers and the order; failing runs are results."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

import l1hsv
from l1hsv import Case, ParameterError, Vehicle, simulate, simulate_iter, simulate_many

SC = l1hsv.load_scenario("gamma-step")


def _single(c: Case):
    return simulate(c.vehicle, c.autopilot, c.scenario, c.dt, **c.overrides)


def _same(a, b) -> bool:
    if set(a.dataset.data_vars) != set(b.dataset.data_vars):
        return False
    return all(np.array_equal(a.dataset[v].values, b.dataset[v].values, equal_nan=True)
               for v in b.dataset.data_vars)


def test_every_controller_and_mode_count_equals_its_single_run():
    """Three controllers with 1 mode, the baseline with 2 and paper-l1 with 3, mixed in one
    call of two batches' lanes on two threads: each result equals its single run in every
    logged variable (bit for bit), its status and attributes of the run."""
    cases = [Case(SC, Vehicle.paper(m), ap, overrides={"t_final": 20.0,
                                                         "initial_offset": {"theta": k * 2e-3}})
             for k in range(2)
             for m, ap in ((1, "paper-l1"), (1, "mrac"), (1, "baseline"), (2, "baseline"),
                           (3, "paper-l1"))]
    many = simulate_many(cases, workers=2, lanes=2)
    assert len(many) == len(cases)
    for c, r in zip(cases, many, strict=True):
        s = _single(c)
        assert _same(r, s), (c.autopilot, c.vehicle.n_modes)
        assert (r.status, r.t_fail_s, r.failed_state) == (s.status, s.t_fail_s, s.failed_state)
        assert r.dataset.attrs["n_modes"] == c.vehicle.n_modes
        assert r.dataset.attrs["controller"] == s.dataset.attrs["controller"]
    # MRAC diverges within the 20 s (the classical comparison), the others do not
    assert {str(r.status) for r, c in zip(many, cases, strict=True) if c.autopilot == "mrac"} \
        == {"diverged"}
    assert all(r.ok for r, c in zip(many, cases, strict=True) if c.autopilot != "mrac")


def test_a_batch_with_diverging_lanes_keeps_the_others_unchanged():
    """Four lanes of one structure in one batch, two of them pushed off (q + 0.5 rad/s at the
    start): those report their divergence and failure time, the other two equal the runs
    flown alone, and a batch without the failing lanes gives the same numbers."""
    offsets = [{"theta": 1e-3}, {"q": 0.5}, {"theta": -1e-3}, {"q": 0.5, "theta": 1e-3}]
    cases = [Case(SC, overrides={"t_final": 10.0, "initial_offset": o}) for o in offsets]
    many = simulate_many(cases, workers=1, lanes=4)
    for i in (1, 3):
        assert str(many[i].status) == "diverged" and str(many[i].cause) == "non-finite"
        assert 0.0 < many[i].t_fail_s < 1.0
        assert many[i].t_fail_s == _single(cases[i]).t_fail_s
    healthy = simulate_many([cases[0], cases[2]], workers=1, lanes=2)
    for i, h in zip((0, 2), healthy, strict=True):
        assert many[i].ok and _same(many[i], _single(cases[i])) and _same(many[i], h)


def test_cases_made_of_one_design_share_it_and_equal_their_single_runs(monkeypatch):
    """Runs that design on the same vehicle object with the same autopilot object (a
    campaign's dispersed draws on its nominal vehicle) are designed once per call; each equals
    its single run, which designs alone; another autopilot object is designed again, and a
    vehicle flown as its own design shares the design made on it."""
    import l1hsv.sim.simulate as S

    calls = []
    real = S.synthesize
    monkeypatch.setattr(S, "synthesize", lambda *a, **k: calls.append(1) or real(*a, **k))
    nominal = Vehicle.paper()
    ap, other = l1hsv.load_autopilot("paper-l1"), l1hsv.load_autopilot("paper-l1")
    flown = [Vehicle(nominal.params.replace(EI=nominal.params.EI * f)) for f in (0.95, 1.05, 1.1)]
    cases = [Case(SC, v, ap, overrides={"t_final": 10.0, "design_vehicle": nominal})
             for v in flown]
    cases += [Case(SC, flown[0], other, overrides={"t_final": 10.0, "design_vehicle": nominal}),
              Case(SC, nominal, ap, overrides={"t_final": 10.0}),
              Case(SC, nominal, ap, overrides={"t_final": 10.0, "initial_offset": {"q": 1e-4}})]
    # the same objects in other air, from another start: designs of their own
    higher = dataclasses.replace(SC, start=dataclasses.replace(SC.start, altitude_m=26500.0))
    cases += [Case(SC, flown[1], ap, overrides={"t_final": 10.0, "design_vehicle": nominal,
                                                "atmosphere": "frozen"}),
              Case(higher, flown[1], ap, overrides={"t_final": 10.0, "design_vehicle": nominal})]
    many = simulate_many(cases, workers=1, lanes=8)
    # the design on the nominal vehicle with ap (its own or not), with the other autopilot, in
    # the frozen air and from the higher start
    assert len(calls) == 4
    for c, r in zip(cases, many, strict=True):
        s = _single(c)
        assert r.ok and _same(r, s)
        attrs = s.log.attrs | {"wall_time_s": r.log.attrs["wall_time_s"]}     # NaN as NaN:
        assert json.dumps(r.log.attrs, sort_keys=True) == json.dumps(attrs, sort_keys=True)
        assert r.provenance() == s.provenance()
    assert len(calls) == 4 + len(cases)
    assert "design_vehicle_params_json" in many[0].provenance()
    assert "design_vehicle_params_json" not in many[4].provenance()


def test_cases_as_mappings_results_in_order_and_errors_in_place():
    """A case may be a mapping of simulate's keywords; results come back in the cases' order
    (simulate_iter yields each index once, as runs finish); a case that cannot run raises, or
    with return_exceptions takes its place as the exception."""
    cases = [{"scenario": "gamma-step", "t_final": 4.0},
             {"scenario": SC, "t_final": 4.0, "initial_offset": {"q": 2.0}},   # dt too long
             {"scenario": "gamma-step", "t_final": 6.0, "dt": 1e-3}]
    with pytest.raises(ParameterError, match="dt"):
        simulate_many(cases)
    out = simulate_many(cases, workers=2, return_exceptions=True)
    assert isinstance(out[1], ParameterError) and "use dt <=" in str(out[1])
    assert out[0].dataset.attrs["t_final_s"] == 4.0 and out[2].dataset.attrs["dt_s"] == 1e-3
    seen = sorted(i for i, _ in simulate_iter(cases, workers=2, return_exceptions=True))
    assert seen == [0, 1, 2]
    seen = []
    simulate_many(cases[:1] + cases[2:], progress=lambda d, n: seen.append((d, n)))
    assert seen == [(1, 2), (2, 2)]


@pytest.mark.parametrize("bad, key", [
    ({"scenario": "gamma-step", "t_finale": 4.0}, "cases[0].t_finale"),
    ({"t_final": 4.0}, "cases[0]"),
    (42, "cases[0]"),
])
def test_bad_cases_are_refused_with_the_key(bad, key):
    with pytest.raises(ParameterError) as e:
        simulate_many([bad])
    assert e.value.field == key


def test_bad_arguments_are_refused():
    with pytest.raises(ParameterError, match=r"overrides\.dtt"):
        Case(SC, overrides={"dtt": 1.0})
    with pytest.raises(ParameterError, match=r"overrides\.dt: is a field of the Case itself"):
        Case(SC, overrides={"dt": 1e-3})
    with pytest.raises(ParameterError, match="workers"):
        simulate_many([Case(SC)], workers=0)
    with pytest.raises(ParameterError, match="lanes"):
        simulate_many([Case(SC)], lanes=0)


def _blas_threads_from_the_environment_unset(monkeypatch):
    """As a Python user's process: no variable asked BLAS for one thread when it loaded (the
    command line sets them, and then there is nothing to limit)."""
    from l1hsv._blas import THREAD_VARIABLES

    for var in THREAD_VARIABLES:
        monkeypatch.delenv(var, raising=False)


def test_blas_runs_one_thread_while_the_runs_go_and_is_restored_after(monkeypatch):
    """The ensemble limits BLAS to one thread per call while it iterates (its pool threads
    would spin on the workers' cores) and gives the setting back when the iteration ends."""
    from threadpoolctl import threadpool_info, threadpool_limits

    _blas_threads_from_the_environment_unset(monkeypatch)

    def blas_threads():
        return [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]

    case = Case(SC, overrides={"t_final": 1.0})
    with threadpool_limits(limits=2, user_api="blas"):
        assert blas_threads() and set(blas_threads()) == {2}
        it = simulate_iter([case, case], workers=1)
        next(it)
        assert set(blas_threads()) == {1}
        assert len(list(it)) == 1
        assert set(blas_threads()) == {2}


def test_blas_limits_that_overlap_without_nesting_leave_no_limit_behind(monkeypatch):
    """Two iterations, the first finished while the second runs: BLAS stays at one thread
    until the last one ends, then the setting found before either is back."""
    from threadpoolctl import threadpool_info, threadpool_limits

    _blas_threads_from_the_environment_unset(monkeypatch)

    def blas_threads():
        return {i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"}

    case = Case(SC, overrides={"t_final": 1.0})
    with threadpool_limits(limits=2, user_api="blas"):
        a = simulate_iter([case, case], workers=1)
        b = simulate_iter([case, case], workers=1)
        next(a)
        next(b)
        assert len(list(a)) == 1
        assert blas_threads() == {1}          # b still runs
        assert len(list(b)) == 1
        assert blas_threads() == {2}


def test_blas_started_with_one_thread_by_the_environment_is_left_alone(monkeypatch):
    """The command line starts BLAS with one thread (the environment, before numpy loads):
    holding one_blas_thread then changes no setting (threadpoolctl's search for the libraries
    cost 10-45 ms of a command)."""
    from threadpoolctl import threadpool_info, threadpool_limits

    from l1hsv import _blas

    for var in _blas.THREAD_VARIABLES:
        monkeypatch.setenv(var, "1")
    with threadpool_limits(limits=2, user_api="blas"):
        with _blas.one_blas_thread():
            assert {i["num_threads"] for i in threadpool_info()
                    if i["user_api"] == "blas"} == {2}
            assert _blas._holders == 0


def test_a_progress_that_is_not_a_function_is_refused_at_the_call_and_numpy_counts_are_counts():
    """progress=5 ran every case and then raised TypeError, the results lost; workers given
    as np.int64(2) were refused."""
    import numpy as np

    with pytest.raises(ParameterError, match="progress") as exc:
        simulate_many([Case(SC)], progress=5)
    assert exc.value.field == "progress"
    case = Case(SC, overrides={"t_final": 1.0})
    a = simulate_many([case, case], workers=np.int64(2), lanes=np.int32(2))
    assert [r.status for r in a] == [r.status for r in simulate_many([case, case])]
