"""Many runs at once: ``simulate_many(cases, workers=...)``, one :class:`SimResult` per case.

A :class:`Case` is what one call of :func:`~l1hsv.sim.simulate.simulate` takes: a vehicle, a
controller, a scenario, a step and any other keyword of ``simulate`` (``overrides``). The
cases are prepared (checked, trimmed, designed, packed) in the calling thread, in order;
prepared cases that share a structure (modes, controller sizes) and a step grid are grouped
into batches of lanes, and the batches run on ``workers`` threads (the compiled loop releases
the GIL) through :func:`run_lanes`, the seam of the ensemble path.

Each result equals the one ``simulate`` gives for the same case, bit for bit: the lanes run the
same compiled code on the same packed inputs (``tests/test_ensemble.py`` checks every shipped
controller, 1 and 3 modes, and a batch in which some runs diverge). Runs that can share a batch
advance together in vector lanes (:mod:`l1hsv.sim.lanes`), the others one after the other
through the single-run loop.

While the runs go, BLAS runs one thread per call, process-wide
(:func:`l1hsv._blas.one_blas_thread`; restored when the last iteration or campaign running in
the process ends). The preparation's linear algebra is small (trim, a 30 x 30 eigenproblem,
4 x 4 Lyapunov equations), and after each call OpenBLAS's pool threads spin, waiting for more
work, on the cores the workers run on: in a one-worker ensemble on this 2-core machine they
took 15 % of the samples while the loop ran (``perf``). With two workers and 100 runs (four
paired rounds on a loaded host) the time per run beyond the compiled loop went from 14-23 ms
to 14-18 ms and the wall time by a median 0.96x.
"""

from __future__ import annotations

import inspect
import math
import numbers
import os
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from l1hsv._blas import one_blas_thread
from l1hsv.errors import L1HSVError, ParameterError
from l1hsv.sim import engine as E
from l1hsv.sim.simulate import (
    DEFAULT_DT,
    Prepared,
    check_types,
    finish,
    notice_compile,
    prepare,
    simulate,
    structure_label,
)

#: Largest number of lanes in one batch (chosen: the compiled lane loop's width,
#: :data:`l1hsv.sim.lanes.B`; smaller batches share the work among the threads more evenly).
LANES = 8   # = l1hsv.sim.lanes.B

#: The keywords of :func:`simulate` a case names, and those it may override (all the others).
NAMED = ("scenario", "vehicle", "autopilot", "dt")
OVERRIDES = tuple(k for k in inspect.signature(simulate).parameters if k not in NAMED)


def _not_a_keyword(field: str, allowed) -> ParameterError:
    return ParameterError(field, "is not a keyword of simulate; allowed: " + ", ".join(allowed))


@dataclass(frozen=True)
class Case:
    """One run: ``vehicle`` (default the paper's), ``autopilot`` (a config, a shipped name or a
    TOML path; default "paper-l1"), ``scenario`` (a scenario or a name of
    :func:`~l1hsv.scenarios.load_scenario`), ``dt`` [s] and ``overrides``: any other keyword of
    :func:`~l1hsv.sim.simulate.simulate` (``t_final``, ``initial_offset``,
    ``design_vehicle``, ``input_delay_s``, ``sensor_noise``, ``noise_seed``, ...)."""

    scenario: Any
    vehicle: Any = None
    autopilot: Any = None
    dt: float = DEFAULT_DT
    overrides: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        if not isinstance(self.overrides, Mapping):
            raise ParameterError("overrides", f"must be a mapping of simulate's keywords, got "
                                              f"{type(self.overrides).__name__}")
        for key in self.overrides:
            if key not in OVERRIDES:
                if key in NAMED:
                    raise ParameterError(f"overrides.{key}", f"is a field of the Case itself: "
                                                             f"Case({key}=...), not an override")
                raise _not_a_keyword(f"overrides.{key}", OVERRIDES)
        check_types(self.scenario, self.vehicle, self.autopilot,
                    self.overrides.get("design_vehicle"))

    def prepare(self, designs: dict | None = None) -> Prepared:
        """The case checked, trimmed, designed and packed (:func:`~l1hsv.sim.simulate.prepare`,
        which also loads a scenario given by name or path; ``designs``: its memo of designs
        shared by cases made from the same objects)."""
        return prepare(self.vehicle, self.autopilot, self.scenario, self.dt, **self.overrides,
                       designs=designs)


def _as_case(c, i: int) -> Case:
    if isinstance(c, Case):
        return c
    if isinstance(c, Mapping):
        unknown = [k for k in c if k not in NAMED + OVERRIDES]
        if unknown:
            raise _not_a_keyword(f"cases[{i}].{unknown[0]}", NAMED + OVERRIDES)
        if "scenario" not in c:
            raise ParameterError(f"cases[{i}]", "needs a scenario")
        named = {k: c[k] for k in NAMED if k in c}
        return Case(**named, overrides={k: v for k, v in c.items() if k in OVERRIDES})
    raise ParameterError(f"cases[{i}]", f"must be a Case or a mapping of simulate's keywords, "
                                        f"got {type(c).__name__}")


def run_lanes(code: int, lanes: Sequence[tuple], dt: float, n_steps: int,
              log_every: int, vector: bool = True,
              label: str | None = None) -> tuple[list[tuple], list[float]]:
    """Run a batch of lanes sharing the structure ``code`` and the step grid (``dt``,
    ``n_steps``, ``log_every``); each lane ``(z0, D, env)`` (:func:`l1hsv.sim.engine.pack_data`),
    each result the tuple of :func:`l1hsv.sim.engine.run_closed_loop`, in order, and each
    lane's loop time [s] (compiling or loading the loop excluded; lanes that advance together
    share their batch's time equally). Lanes are independent: one that diverges stops alone
    and changes no other.

    ``label`` says what the structure is in the notice of a compile of the vector-lane loop
    (:data:`l1hsv.sim.simulate.compile_notice`; the single loop's is given when a case is
    prepared).

    With ``vector`` (the default), lanes of equal :func:`l1hsv.sim.lanes.lane_key` advance
    together, :data:`l1hsv.sim.lanes.B` at a time, through the vector-lane loop
    (:mod:`l1hsv.sim.lanes`); a lane alone of its kind, and every lane with ``vector=False``,
    runs through the single-run loop (:func:`l1hsv.sim.engine.runner`). Either way each lane
    equals its single run bit for bit."""
    from l1hsv.sim import lanes as VL

    raws: list = [None] * len(lanes)
    walls: list = [0.0] * len(lanes)
    groups: dict = {}
    for i, (_, D, _) in enumerate(lanes):
        key = VL.lane_key(code, D) if vector else None
        groups.setdefault(key if key is not None else ("single", i), []).append(i)
    for key, idx in groups.items():
        if key[0] == "single" or len(idx) == 1:
            r, w = _run_single(code, [lanes[i] for i in idx], float(dt), int(n_steps),
                               int(log_every))
        else:
            r, w = _run_vector(code, [lanes[i] for i in idx], float(dt), int(n_steps),
                               int(log_every), label)
        for i, ri, wi in zip(idx, r, w, strict=True):
            raws[i], walls[i] = ri, wi
    return raws, walls


def _run_single(code, lanes, dt, n_steps, log_every):
    run = E.runner(code)
    if not run.signatures and lanes:         # compile or load once, outside the timings
        z0, D, env = lanes[0]
        run(z0, dt, 1, 1, D, env)
    raws, walls = [], []
    for z0, D, env in lanes:
        t0 = time.perf_counter()
        raws.append(run(z0, dt, n_steps, log_every, D, env))
        walls.append(time.perf_counter() - t0)
    return raws, walls


def _run_vector(code, lanes, dt, n_steps, log_every, label=None):
    import numpy as np

    from l1hsv.sim import lanes as VL

    run = VL.runner(code)
    raws, walls = [], []
    for start in range(0, len(lanes), VL.B):
        part = list(lanes[start:start + VL.B])
        k = len(part)
        if k == 1:                               # a lane left over: alone, the single loop
            r, w = _run_single(code, part, dt, n_steps, log_every)
            raws += r
            walls += w
            continue
        part += [part[0]] * (VL.B - k)           # unused lanes: copies of the first, unlogged
        Z0 = np.array([z0 for z0, _, _ in part], dtype=float)
        Dl = np.array([D for _, D, _ in part], dtype=float)
        ENV = np.array([env for _, _, env in part], dtype=float)
        live = np.array([1] * k + [0] * (VL.B - k), dtype=np.int64)
        if not run.signatures:               # compile or load once, outside the timings
            notice_compile(("lanes", code), (run,),
                           f"{label or f'structure {code}'}, in vector lanes")
            run(Z0, Dl, ENV, live, dt, 1, 1)
        t0 = time.perf_counter()
        TL, ZL, AL, NL, OUT = run(Z0, Dl, ENV, live, dt, n_steps, log_every)
        wall = (time.perf_counter() - t0) / k
        for j in range(k):
            o = OUT[j]
            raws.append((TL[j], ZL[j].T, AL[j].T, int(NL[j]), int(o[0]), int(o[1]), int(o[2]),
                         int(o[3]), int(o[4]), float(o[5])))
            walls.append(wall)
    return raws, walls


def _run_batch(batch: list[tuple[int, Prepared]], return_exceptions: bool) -> list[tuple]:
    p0 = batch[0][1]
    raws, walls = run_lanes(p0.pk.code, [(p.pk.z0, p.pk.data, p.pk.env) for _, p in batch],
                            p0.dt, p0.n_steps, p0.log_every,
                            label=structure_label(p0.vehicle.n_modes, p0.autopilot))
    out = []
    for (i, p), raw, wall in zip(batch, raws, walls, strict=True):
        try:
            out.append((i, finish(p, raw, wall)))
        except L1HSVError as exc:        # e.g. the reference response of a broken design
            if not return_exceptions:
                raise
            out.append((i, exc))
    return out


def _case_list(cases) -> list:
    """The cases as a list; a single case or a number named (``simulate_many(1)`` raised
    "'int' object is not iterable")."""
    if isinstance(cases, Case | Mapping | str | bytes) or not isinstance(cases, Iterable):
        raise ParameterError("cases", f"must be a list (or another iterable) of cases, got "
                                      f"{type(cases).__name__}")
    return list(cases)


def _check_workers(workers) -> int:
    if workers is None:
        import os

        return os.cpu_count() or 1
    return _count(workers, "workers")


def _count(value, name: str) -> int:
    """A whole number >= 1 (numpy's integers too) as an int, or :class:`ParameterError`."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
        raise ParameterError(name, f"must be a whole number >= 1, got {value!r}")
    return int(value)


def simulate_iter(cases: Iterable, workers: int | None = 1, *, lanes: int = LANES,
                  return_exceptions: bool = False) -> Iterator[tuple[int, Any]]:
    """Run ``cases`` (each a :class:`Case` or a mapping of :func:`simulate`'s keywords) and
    yield ``(index, result)`` as results arrive (completion order). ``workers``: threads
    running the compiled loop (default 1; None: the machine's cores); ``lanes``: the largest
    batch. The arguments and the cases' form are checked at the call. A case that cannot be
    run (no trim, a step too long at the start: an :class:`~l1hsv.errors.L1HSVError`) raises
    when reached, or with ``return_exceptions`` is yielded as that exception in its result's
    place. A run that diverges is a result (its :class:`~l1hsv.sim.simulate.Status`, cause
    and failure time), never an exception. Stopping early (an exception, an interrupt, the
    caller leaving the loop) cancels the batches not yet started and waits for the running
    ones."""
    workers = _check_workers(workers)
    lanes = _count(lanes, "lanes")
    cases = [_as_case(c, i) for i, c in enumerate(_case_list(cases))]
    return _iterate(cases, workers, lanes, return_exceptions)


def _iterate(cases: list[Case], workers: int, lanes: int, return_exceptions: bool):
    from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait

    # batches no larger than a fair share, so that every thread gets work
    size = max(1, min(lanes, math.ceil(len(cases) / workers)))
    groups: dict[tuple, list] = {}
    running: set = set()
    pool = ThreadPoolExecutor(max_workers=workers)

    def drain(block: bool):
        nonlocal running
        done, running = wait(running, timeout=None if block else 0,
                             return_when=FIRST_COMPLETED)
        for f in done:
            yield from f.result()

    loaded: dict[tuple, Any] = {}      # the files a name stands for, read once per call
    designs: dict = {}                 # the designs cases made of the same objects share

    def resolved(case: Case) -> Case:
        """``case`` with a named autopilot and scenario loaded, and the default vehicle built
        (the same objects for every case that names them: reading them was 70 % of preparing a
        case, 4.9 of 7.1 ms; and the cases share their design)."""
        from l1hsv.autopilot.config import load_autopilot
        from l1hsv.scenarios import load_scenario

        change = {}
        if case.vehicle is None:           # the paper's, one object: its cases share a design
            if ("vehicle", None) not in loaded:
                from l1hsv.vehicle.model import Vehicle

                loaded[("vehicle", None)] = Vehicle.paper()
            change["vehicle"] = loaded[("vehicle", None)]
        if case.autopilot is None or isinstance(case.autopilot, str | os.PathLike):
            key = ("autopilot", case.autopilot)
            if key not in loaded:
                loaded[key] = load_autopilot(case.autopilot)
            change["autopilot"] = loaded[key]
        if isinstance(case.scenario, str | os.PathLike):
            key = ("scenario", case.scenario)
            if key not in loaded:
                loaded[key] = load_scenario(case.scenario)
            change["scenario"] = loaded[key]
        return replace(case, **change) if change else case

    with one_blas_thread():           # see the module's doc
        try:
            for i, case in enumerate(cases):
                try:
                    p = resolved(case).prepare(designs)
                except L1HSVError as exc:
                    # which case it was (a bare "dt: 0.02 s is too long" among many had left
                    # the caller to find it): the note shows under the message, the index is
                    # the error's ``case_index``
                    exc.case_index = i
                    exc.add_note(f"in cases[{i}]")
                    if not return_exceptions:
                        raise
                    yield i, exc
                    continue
                key = (p.pk.code, p.dt, p.n_steps, p.log_every)
                batch = groups.setdefault(key, [])
                batch.append((i, p))
                if len(batch) == size:
                    running.add(pool.submit(_run_batch, groups.pop(key), return_exceptions))
                if running:
                    yield from drain(block=len(running) > workers)
            for batch in groups.values():
                running.add(pool.submit(_run_batch, batch, return_exceptions))
            while running:
                yield from drain(block=True)
        finally:
            pool.shutdown(wait=True, cancel_futures=True)


def simulate_many(cases: Iterable, workers: int | None = 1, *, lanes: int = LANES,
                  return_exceptions: bool = False,
                  progress: Callable[[int, int], None] | None = None) -> list:
    """One result per case, in the cases' order (see :func:`simulate_iter` for the arguments);
    ``progress(done, total)`` is called as results arrive."""
    if progress is not None and not callable(progress):       # checked at the call, as the rest
        raise ParameterError("progress", f"must be a function progress(done, total) or None, "
                                         f"got {progress!r:.60}")
    cases = _case_list(cases)
    out: list = [None] * len(cases)
    results = simulate_iter(cases, workers, lanes=lanes, return_exceptions=return_exceptions)
    for n, (i, r) in enumerate(results, 1):
        out[i] = r
        if progress is not None:
            progress(n, len(cases))
    return out
