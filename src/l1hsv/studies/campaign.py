"""Monte Carlo campaigns: many runs of the closed loop with dispersed parameters, one row per
run in a Parquet table on disk, resumable after a kill.

A campaign file (TOML)::

    [campaign]
    name = "stiffness"
    controllers = ["paper-corrected", "baseline"]    # shipped autopilots or autopilot files
    scenarios = ["speed-step"]                       # built-in scenarios or scenario files
    runs = 100                                       # parameter draws
    seed = 2026
    modes = 1                  # optional (default 1)
    dt_s = 0.002               # optional (default 0.002)
    t_final_s = 400.0          # optional (default: each scenario's)
    atmosphere = "us76"        # optional: us76 (default) or frozen, or per scenario:
                               # { default = "us76", gamma-step = "frozen" }

    [dispersions.EI]           # a factor on the nominal value of the quantity
    distribution = "normal"    # normal (mean 1, sigma) or uniform (low, high)
    sigma = 0.1
    truncate = [0.7, 1.3]      # optional; normal factors are always truncated to > 0

A dispersion is a positive factor on the quantity's nominal value: a vehicle parameter
(:func:`l1hsv.vehicle.params.parameter_names`: the aerodynamic and mass properties, ``EI``,
``damping``, ...; not one whose nominal value is 0, such as the elevator's offset ``d``), the
servo's ``servo_omega_rad_s`` and ``servo_zeta``, or the atmosphere's ``density_scale`` (the
density at every altitude). The quantities whose nominal value is zero
are drawn as values (SI, >= 0; :data:`VALUE_QUANTITIES`): the input delays
``delay_thrust_s`` and ``delay_elevator_s`` (0 or at least ``dt_s``), the sensor noise's
standard deviations ``noise_h_m``, ``noise_V_m_s``, ``noise_gamma_rad``,
``noise_theta_rad``, ``noise_q_rad_s`` (the noise itself from the draw's own seed,
:meth:`Campaign.noise_seed`), and the flown vehicle's number of modes ``n_modes``
(``fixed`` or ``choice``; the design keeps ``campaign.modes``). Draw ``i`` comes from
``numpy.random.SeedSequence(seed, spawn_key=(i,))`` (the i-th child of
``SeedSequence(seed).spawn``): it depends on ``i`` alone, whatever the number of workers and the
order the runs finish in, and every controller flies every scenario with the same draw (paired
comparisons). The autopilot is designed on the nominal vehicle (its trim, linearisation and
gains) and flown on the dispersed one, which starts at its own trim: the campaign measures the
controller's robustness to what its design did not know. A run that diverges, or whose vehicle
cannot be trimmed, is a row with its status, never a crash of the campaign.
"""

from __future__ import annotations

import itertools
import math
import numbers
import tempfile
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from l1hsv._io import check_stem
from l1hsv.errors import L1HSVError, ParameterError
from l1hsv.studies.delay_margin import (
    DelayMarginSpec,
    control_hf_rms,
    delay_margin_from_dict,
    search_point,
    with_adaptation_gain,
)

#: Quantities of the autopilot a campaign may disperse, and of the atmosphere (the density at
#: every altitude, nominal 1); everything else: vehicle parameters. These are factors on their
#: nominal values.
AUTOPILOT_QUANTITIES = ("servo_omega_rad_s", "servo_zeta")
ENVIRONMENT_QUANTITIES = ("density_scale",)
#: Factors with a bounded range, as the model takes them: the atmosphere's density scale
#: (:class:`~l1hsv.vehicle.atmosphere.Atmosphere`: [0.2, 5]); a normal on one is cut there
#: unless its ``truncate`` says otherwise, and a distribution that can draw outside is refused.
FACTOR_RANGE = {"density_scale": (0.2, 5.0)}
#: Quantities whose nominal value is zero, drawn as values (SI, with the unit in the name): the
#: input time delays on the control channels, the sensor noise's standard deviation on each
#: measured state (quantity -> the simulator's name of the channel or state).
DELAY_QUANTITIES = {"delay_thrust_s": "thrust", "delay_elevator_s": "elevator"}
NOISE_QUANTITIES = {"noise_h_m": "h", "noise_V_m_s": "V", "noise_gamma_rad": "gamma",
                    "noise_theta_rad": "theta", "noise_q_rad_s": "q"}
#: The flown vehicle's number of modes (the design keeps ``campaign.modes``): a value.
MODES_QUANTITY = "n_modes"
VALUE_QUANTITIES = (*DELAY_QUANTITIES, *NOISE_QUANTITIES, MODES_QUANTITY)
#: Distributions and their parameters. A factor's normal has mean 1; a value's normal takes
#: its mean. "fixed" gives every run the same number, "choice" one of ``values`` (with
#: optional ``weights``).
DISTRIBUTIONS = {"normal": ("sigma",), "uniform": ("low", "high"), "fixed": ("value",),
                 "choice": ("values",)}
_OPTIONAL_PARAMS = {"normal": ("mean",), "choice": ("weights",)}
#: The metrics each row carries (from :func:`l1hsv.metrics.scenario_metrics`), then wall time.
METRICS = ("settling_time_to_command_s", "settling_time_s", "overshoot_pct",
           "steady_state_error_pct", "reference_error_pct", "rise_time_s",
           "delta_e_rms_dev_rad", "delta_e_peak_dev_rad", "T_rms_dev_N", "M_a_rms_dev_N_m",
           "xi1_peak_to_peak_m")
#: The control signal's high-frequency part: RMS of the elevator command above
#: :data:`l1hsv.studies.delay_margin.HF_CUTOFF_HZ` (from the 0.02 s log: up to 25 Hz).
HF_METRIC = "delta_e_cmd_hf_rms_rad"
#: Each row also carries its primary response and command sampled every TRAJECTORY_DT_S
#: (columns ``trajectory`` and ``command``, lists; NaN after a divergence), for the report's
#: percentile bands.
TRAJECTORY_DT_S = 1.0
#: A run that diverges after the step check marked it stiff (the adaptive laws outran the
#: step) is flown again at half the step, up to this many times; the row records the step that
#: gave its result (``dt_used_s``): a failure of the loop, not of the integrator.
STIFF_RETRIES = 2
#: Status of a row: the simulator's (ok, stiff, diverged) or "error" (e.g. no trim).
STATUSES = ("ok", "stiff", "diverged", "error")


def _number(v) -> bool:
    return not isinstance(v, bool) and isinstance(v, numbers.Real) and math.isfinite(v)


#: The names a dispersion may take besides the vehicle's parameters.
OTHER_QUANTITIES = AUTOPILOT_QUANTITIES + ENVIRONMENT_QUANTITIES + VALUE_QUANTITIES


def _vehicle_quantities() -> tuple[str, ...]:
    """The vehicle parameters a dispersion may take (the number of modes is a value)."""
    from l1hsv.vehicle.params import parameter_names

    return tuple(sorted(set(parameter_names()) - {"n_modes"}))


def _known_quantities() -> tuple[str, ...]:
    """Every name a dispersion may take: the vehicle's parameters, then the autopilot's, the
    atmosphere's and the values (:data:`VALUE_QUANTITIES`)."""
    return _vehicle_quantities() + OTHER_QUANTITIES


@dataclass(frozen=True)
class Dispersion:
    """A quantity's distribution: a positive factor on its nominal value, or for the
    :data:`VALUE_QUANTITIES` the value itself (>= 0; for ``n_modes`` whole numbers from 1 to
    :data:`~l1hsv.vehicle.modes.MAX_MODES`)."""

    quantity: str
    distribution: str
    params: tuple[tuple[str, object], ...]
    truncate: tuple[float, float] | None = None

    @property
    def is_factor(self) -> bool:
        return self.quantity not in VALUE_QUANTITIES

    @property
    def bounds(self) -> tuple[float, float]:
        """Where a normal or uniform draw is cut: its ``truncate``, else the quantity's range
        (:data:`FACTOR_RANGE`), else above 0 (a factor) or at or above 0 (a value)."""
        return self.truncate or FACTOR_RANGE.get(self.quantity, (0.0, math.inf))

    @property
    def column(self) -> str:
        """The table's column of the drawn number: ``factor_<q>`` or ``value_<q>``."""
        return f"{'factor' if self.is_factor else 'value'}_{self.quantity}"

    def __post_init__(self):
        where = f"dispersions.{self.quantity}"
        known = _known_quantities()
        if not isinstance(self.quantity, str) or self.quantity not in known:
            # built directly, an unknown name had been taken (and ignored by every run)
            raise ParameterError(where, "unknown quantity; known: " + ", ".join(known))
        tr = self.truncate
        if tr is not None:
            if isinstance(tr, str) or not isinstance(tr, tuple | list) or len(tr) != 2 or \
                    not all(isinstance(x, numbers.Real) and not isinstance(x, bool) for x in tr):
                raise ParameterError(f"{where}.truncate", f"must be [low, high], got {tr!r}")
            object.__setattr__(self, "truncate", (float(tr[0]), float(tr[1])))
        if not isinstance(self.distribution, str) or self.distribution not in DISTRIBUTIONS:
            raise ParameterError(f"{where}.distribution", f"must be one of "
                                 f"{sorted(DISTRIBUTIONS)}, got {self.distribution!r}")
        p = dict(self.params)
        allowed = DISTRIBUTIONS[self.distribution] + _OPTIONAL_PARAMS.get(self.distribution, ())
        for key in p:
            if key not in allowed:
                known = allowed + (("truncate",) if self.distribution == "normal" else ())
                raise ParameterError(f"{where}.{key}", f"unknown for a {self.distribution} "
                                     f"dispersion; known: {', '.join(known)}")
        for key in DISTRIBUTIONS[self.distribution]:
            if key not in p:
                raise ParameterError(f"{where}.{key}", f"a {self.distribution} dispersion "
                                                       f"needs it")
        what = ("a positive number (a factor on the nominal value)" if self.is_factor else
                "a number >= 0 (the value, SI)")
        modes = self.quantity == MODES_QUANTITY
        if modes and self.distribution not in ("fixed", "choice"):
            raise ParameterError(f"{where}.distribution", f"the number of modes is whole: "
                                 f"fixed or choice, got {self.distribution!r}")

        from l1hsv.vehicle.modes import MAX_MODES

        def check(key, v):
            ok = _number(v) and (v > 0 if self.is_factor or key == "sigma" else v >= 0)
            if modes:
                ok = isinstance(v, numbers.Integral) and not isinstance(v, bool) and \
                    1 <= v <= MAX_MODES
            if not ok:
                need = (f"a whole number 1..{MAX_MODES}" if modes else
                        "a number > 0 (the standard deviation)" if key == "sigma" else what)
                raise ParameterError(f"{where}.{key}", f"must be {need}, got {v!r}")

        if self.distribution == "choice":
            vals = p["values"]
            if not isinstance(vals, list | tuple) or not vals:     # a tuple: its own, replaced
                raise ParameterError(f"{where}.values", f"must be a non-empty list, got "
                                                        f"{vals!r}")
            for v in vals:
                check("values", v)
            w = p.get("weights")
            if w is not None and not (isinstance(w, list | tuple) and len(w) == len(vals) and
                                      all(_number(x) and x >= 0 for x in w) and sum(w) > 0):
                raise ParameterError(f"{where}.weights", f"must be {len(vals)} numbers >= 0, "
                                     f"not all 0, got {w!r}")
        else:
            for key in p:
                check(key, p[key])
        if self.distribution == "uniform" and not p["low"] < p["high"]:
            raise ParameterError(f"{where}.low", f"must be below high ({p['high']!r}), got "
                                 f"{p['low']!r}")
        if self.truncate is not None and self.distribution != "normal":
            raise ParameterError(f"{where}.truncate", f"truncates a normal only (a "
                                 f"{self.distribution} dispersion has its own bounds)")
        if self.truncate is not None:
            lo, hi = self.truncate
            centre = p.get("mean", 1.0 if self.is_factor else 0.0)
            # a value's normal may start at its mean: a half-normal of mean 0 capped at
            # [0, high] (refused before, with a message that contradicted itself)
            around = lo < centre < hi if self.is_factor else lo <= centre < hi
            ok = (math.isfinite(lo) and math.isfinite(hi) and around and
                  (lo > 0 if self.is_factor else lo >= 0)) and self.distribution == "normal"
            if not ok:
                rule = (f"low < {centre:g} < high, low > 0" if self.is_factor else
                        f"low <= the mean ({centre:g}) < high, low >= 0")
                raise ParameterError(f"{where}.truncate", f"must be two finite bounds "
                                     f"[low, high] with {rule}, got {list(self.truncate)}")
        if self.distribution == "normal" and not self.is_factor and "mean" not in p:
            raise ParameterError(f"{where}.mean", "a value's normal needs its mean")
        if self.distribution == "normal" and self.is_factor and "mean" in p:
            raise ParameterError(f"{where}.mean", "a factor's normal has mean 1")
        keys = DISTRIBUTIONS[self.distribution] + tuple(
            k for k in _OPTIONAL_PARAMS.get(self.distribution, ()) if k in p)
        object.__setattr__(self, "params", tuple(
            (k, tuple(p[k]) if isinstance(p[k], list | tuple) else float(p[k])) for k in keys))
        if self.distribution == "normal":
            # refused here, not at the first draw (rejection sampling: 10,000 tries a draw)
            lo, hi = self.bounds
            m, sd = p.get("mean", 1.0 if self.is_factor else 0.0), p["sigma"]

            def cdf(x):
                return 0.5 * math.erfc(-(x - m) / (sd * math.sqrt(2.0)))

            mass = cdf(hi) - cdf(max(lo, 0.0))
            if not mass >= MIN_DRAWN_MASS:
                key = "truncate" if self.truncate is not None else "sigma"
                raise ParameterError(f"{where}.{key}", f"the draws' range [{max(lo, 0.0):g}, "
                                     f"{hi:g}] holds {mass:.2g} of the normal's probability, "
                                     f"less than {MIN_DRAWN_MASS:g}: a draw would seldom fall "
                                     f"inside")

    def sample(self, rng: np.random.Generator) -> float:
        """One number (rejection sampling inside the truncation; a factor above 0, a value at
        or above 0)."""
        p = dict(self.params)
        if self.distribution == "fixed":
            return p["value"]
        if self.distribution == "choice":
            w = p.get("weights")
            k = rng.choice(len(p["values"]), p=None if w is None else np.array(w) / sum(w))
            return float(p["values"][int(k)])
        lo, hi = self.bounds
        for _ in range(10_000):
            v = (rng.normal(p.get("mean", 1.0), p["sigma"]) if self.distribution == "normal"
                 else rng.uniform(p["low"], p["high"]))
            if (lo < v if self.is_factor else lo <= v) and v < hi and v >= 0 and \
                    (v > 0 or not self.is_factor):
                return float(v)
        raise ParameterError(f"dispersions.{self.quantity}.truncate",
                             "the truncation leaves almost no probability")


#: Least probability a normal's draws may have inside their range (chosen: rejection sampling
#: tries 10,000 times a draw; at 2e-3 a draw fails once in e^20 = 5e8)
MIN_DRAWN_MASS = 2e-3


@dataclass(frozen=True)
class Campaign:
    """A validated campaign (see the module's docstring for the file)."""

    name: str
    controllers: tuple[str, ...]
    scenarios: tuple[str, ...]
    runs: int
    seed: int
    dispersions: tuple[Dispersion, ...] = ()
    modes: int = 1
    dt_s: float = 2e-3
    t_final_s: float | None = None
    atmosphere: str = "us76"
    atmospheres: Mapping[str, str] = field(default_factory=dict)   # scenario -> atmosphere
    base_dir: str = "."
    delay_margin: DelayMarginSpec | None = None

    def keys(self, only: Iterable[int] | None = None) -> list[tuple[int, str, str]]:
        """Every (run, controller, scenario) of the campaign, run-major."""
        runs = range(self.runs) if only is None else sorted(set(only))
        return [(i, c, s) for i in runs for c in self.controllers for s in self.scenarios]

    def draw(self, i: int) -> dict[str, float]:
        """The numbers of draw ``i`` (factors and values), in the order of
        :attr:`dispersions`."""
        if not self.runs:
            raise ParameterError("only", f"campaign {self.name!r} has no Monte Carlo runs "
                                         f"(only [delay_margin])")
        if not 0 <= i < self.runs:
            raise ParameterError("only", f"run {i} is not in 0..{self.runs - 1}")
        rng = np.random.default_rng(np.random.SeedSequence(self.seed, spawn_key=(i,)))
        return {d.quantity: d.sample(rng) for d in self.dispersions}

    def noise_seed(self, i: int) -> int:
        """The seed of draw ``i``'s sensor noise: from ``SeedSequence(seed, spawn_key=(i,
        0))``, the first child of the draw's own sequence (independent of the numbers)."""
        ss = np.random.SeedSequence(self.seed, spawn_key=(i, 0))
        return int(ss.generate_state(1, np.uint64)[0] >> np.uint64(1))

    def atmosphere_of(self, scenario: str) -> str:
        """The atmosphere ``scenario`` is flown in (us76 or frozen)."""
        return self.atmospheres.get(scenario, self.atmosphere)

    def with_runs(self, runs: int) -> Campaign:
        import dataclasses

        if not self.runs:
            raise ParameterError("runs", f"campaign {self.name!r} has no Monte Carlo part "
                                           f"(only [delay_margin])")
        _check_runs(runs, "runs")
        return dataclasses.replace(self, runs=int(runs))


def _check_runs(runs, where) -> None:
    if isinstance(runs, bool) or not isinstance(runs, numbers.Integral) or \
            not 1 <= runs <= 10_000_000:
        raise ParameterError(where, f"must be a whole number of runs in 1..1e7, got {runs!r}")


def campaign_from_dict(data: Mapping, base_dir=".", source: str = "<mapping>") -> Campaign:
    """A :class:`Campaign` from a campaign file's tables, every key checked."""
    from l1hsv.studies import _inputs
    from l1hsv.vehicle.modes import MAX_MODES

    for key in data:
        if key not in ("campaign", "dispersions", "delay_margin"):
            raise ParameterError(key, f"unknown table in {source}; known: campaign, "
                                      f"dispersions, delay_margin")
    c = data.get("campaign")
    if not isinstance(c, dict):
        raise ParameterError("campaign", f"missing table in {source}")
    dm = None
    if "delay_margin" in data:
        dm = delay_margin_from_dict(data["delay_margin"], base_dir)
        # a step no search can fly at its start (dt_s = 0.02) had been flown to margins of 0
        flown: dict = {}
        for ctrl, gamma in dm.points():
            ap = _inputs.autopilot(ctrl, base_dir)
            flown.setdefault(ctrl, []).append(ap if gamma is None
                                              else with_adaptation_gain(ap, gamma))
        _check_nominal_start({"controllers": dm.controllers, "scenarios": (dm.scenario,)},
                             dm.dt_s, dm.t_final_s, dm.modes, {dm.scenario: dm.atmosphere},
                             base_dir, "delay_margin", flown)
    mc_keys = ("controllers", "scenarios", "runs", "seed")
    if dm is not None and not any(k in c for k in mc_keys):    # a delay-margin study only
        if data.get("dispersions"):
            raise ParameterError("dispersions", f"need the Monte Carlo keys "
                                 f"{', '.join(mc_keys)} in [campaign]")
        for key in ("modes", "dt_s", "t_final_s", "atmosphere"):
            if key in c:      # they had been accepted and ignored (us76 flown for "frozen")
                raise ParameterError(f"campaign.{key}", f"sets the Monte Carlo runs, and this "
                                     f"file has none: a [delay_margin] study takes its own "
                                     f"(delay_margin.{key})")
        c = {**c, "controllers": [], "scenarios": [], "runs": 0, "seed": 0}
    known = {"name", "controllers", "scenarios", "runs", "seed", "modes", "dt_s", "t_final_s",
             "atmosphere"}
    for key in c:
        if key not in known:
            raise ParameterError(f"campaign.{key}", "unknown key; known: "
                                 + ", ".join(sorted(known)))
    for key in ("name", "controllers", "scenarios", "runs", "seed"):
        if key not in c:
            raise ParameterError(f"campaign.{key}", f"missing in {source}")
    check_stem(c["name"], "campaign.name")     # it names the default output folder
    lists = {}
    for key in ("controllers", "scenarios"):
        v = c[key]
        if not isinstance(v, list) or not (v or dm) or not all(isinstance(x, str) and x
                                                                for x in v):
            raise ParameterError(f"campaign.{key}", f"must be a non-empty list of names, got "
                                                    f"{v!r}")
        if len(set(v)) != len(v):
            raise ParameterError(f"campaign.{key}", f"names one twice: {v!r}")
        lists[key] = tuple(v)
    # each name loads (a shipped autopilot or scenario, or a file beside the campaign's)
    _inputs.check_loads("campaign.controllers", lists["controllers"], _inputs.autopilot, base_dir)
    _inputs.check_loads("campaign.scenarios", lists["scenarios"], _inputs.scenario, base_dir)
    _check_distinct(lists, base_dir)
    if c["runs"] != 0 or lists["controllers"]:
        _check_runs(c["runs"], "campaign.runs")
    seed = c["seed"]
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
        raise ParameterError("campaign.seed", f"must be a whole number >= 0, got {seed!r}")
    modes = c.get("modes", 1)
    if isinstance(modes, bool) or not isinstance(modes, numbers.Integral) or \
            not 1 <= modes <= MAX_MODES:
        raise ParameterError("campaign.modes", f"must be a whole number in 1..{MAX_MODES}, got "
                                               f"{modes!r}")
    dt = c.get("dt_s", 2e-3)
    if isinstance(dt, bool) or not isinstance(dt, numbers.Real) or not 0 < dt <= 0.02:
        raise ParameterError("campaign.dt_s", f"must be in (0, 0.02] s, got {dt!r}")
    tf = c.get("t_final_s")
    if tf is not None and (isinstance(tf, bool) or not isinstance(tf, numbers.Real)
                           or not 0 < tf <= 1e5):
        raise ParameterError("campaign.t_final_s", f"must be in (0, 1e5] s, got {tf!r}")
    atm = c.get("atmosphere", "us76")
    per = {}
    if isinstance(atm, dict):
        per = {k: v for k, v in atm.items() if k != "default"}
        for k in per:
            if k not in lists["scenarios"]:
                raise ParameterError(f"campaign.atmosphere.{k}", f"is not a scenario of the "
                                     f"campaign {list(lists['scenarios'])}")
        atm = atm.get("default", "us76")
    for where, v in [("campaign.atmosphere", atm)] + [(f"campaign.atmosphere.{k}", v)
                                                      for k, v in per.items()]:
        if v not in ("us76", "frozen"):
            raise ParameterError(where, f"must be us76 or frozen, got {v!r}")
    disp = []
    vehicle_names = _vehicle_quantities()
    known = vehicle_names + OTHER_QUANTITIES
    table = data.get("dispersions", {})
    if not isinstance(table, dict):
        raise ParameterError("dispersions", "must be a table of quantities")
    for q, d in table.items():
        if q not in known:
            raise ParameterError(f"dispersions.{q}", "unknown quantity; known: the vehicle "
                                 "parameters (" + ", ".join(vehicle_names) + ") and "
                                 + ", ".join(OTHER_QUANTITIES))
        if not isinstance(d, dict) or "distribution" not in d:
            raise ParameterError(f"dispersions.{q}", "must be a table with a distribution")
        if q in vehicle_names and getattr(_inputs.nominal_params(int(modes)), q) == 0.0:
            # a factor on 0 is 0: it had been accepted, changed nothing, and the report ranked
            # its drawn factors among the causes of the failures (pure noise)
            raise ParameterError(f"dispersions.{q}", "its nominal value is 0: a factor on it "
                                 "changes nothing (the campaign disperses factors on nominal "
                                 "values)")
        tr = d.get("truncate")
        if tr is not None:
            if not (isinstance(tr, list) and len(tr) == 2 and all(
                    isinstance(x, numbers.Real) and not isinstance(x, bool) for x in tr)):
                raise ParameterError(f"dispersions.{q}.truncate", f"must be [low, high], got "
                                                                  f"{tr!r}")
            tr = (float(tr[0]), float(tr[1]))
        params = tuple((k, v) for k, v in d.items() if k not in ("distribution", "truncate"))
        disp.append(Dispersion(q, d["distribution"], params, tr))
        _check_delay_support(disp[-1], float(dt))
        _check_factor_range(disp[-1])
        if q in NOISE_QUANTITIES and _support(disp[-1])[2] > 0:
            # the runs' noise, one sample every NOISE_PERIOD_S: the step must divide it
            from l1hsv.sim.simulate import NOISE_PERIOD_S, check_noise_period

            try:
                check_noise_period(NOISE_PERIOD_S, float(dt))
            except ParameterError as exc:
                raise ParameterError("campaign.dt_s", f"must divide the sensor noise's sample "
                                     f"period {NOISE_PERIOD_S:g} s ({q} is dispersed): "
                                     f"{exc.message}") from None
    _check_flyable(lists, float(dt), None if tf is None else float(tf), base_dir)
    _check_nominal_start(lists, float(dt), None if tf is None else float(tf), int(modes),
                         {s: per.get(s, atm) for s in lists["scenarios"]}, base_dir)
    return Campaign(c["name"], lists["controllers"], lists["scenarios"], int(c["runs"]),
                    int(seed), tuple(disp), int(modes), float(dt),
                    None if tf is None else float(tf), atm, per, str(base_dir), dm)


def _check_distinct(lists, base_dir, where: str = "campaign") -> None:
    """Refuse two names of one controller or scenario (an alias, a file spelled two ways): they
    would fly the same runs twice under two labels. ``lists``: "controllers" and, optionally,
    "scenarios"; ``where``: the table named in the error."""
    import json

    from l1hsv.studies import _inputs

    for key, what, content in (("controllers", "autopilot", _inputs.autopilot_content),
                               ("scenarios", "scenario", _inputs.scenario_content)):
        seen: dict[str, str] = {}
        for name in lists.get(key, ()):
            k = json.dumps(content(name, base_dir), sort_keys=True, default=str)
            if k in seen:
                raise ParameterError(f"{where}.{key}", f"{seen[k]!r} and {name!r} are the same "
                                     f"{what}: its runs would be flown twice")
            seen[k] = name


def _check_flyable(lists, dt: float, t_final: float | None, base_dir) -> None:
    """Refuse at load what would make every run of a controller or a scenario an error: a
    piecewise law whose sample time the step does not divide, a run that ends before (or at)
    its scenario's command changes (no step to measure)."""
    from l1hsv.sim.simulate import check_sampling
    from l1hsv.studies import _inputs

    for name in lists["controllers"]:
        check_sampling(_inputs.autopilot(name, base_dir), dt, "campaign.dt_s", name)
    for name in lists["scenarios"]:
        sc = _inputs.scenario(name, base_dir)
        end = sc.t_final_s if t_final is None else t_final
        end = round(end / dt) * dt          # a run ends at the step nearest its length
        t_event = sc.event_time_s()
        if math.isfinite(t_event) and end <= t_event:
            raise ParameterError("campaign.t_final_s", f"the runs end at {end:g} s (the step "
                                 f"of {dt:g} s nearest their length), before or as "
                                 f"{name!r} changes its command at {t_event:g} s: no step to "
                                 f"measure")


def _check_nominal_start(lists, dt: float, t_final: float | None, modes: int,
                         atmospheres: dict[str, str], base_dir, where: str = "campaign",
                         gains: dict | None = None) -> None:
    """Refuse at load a step or a run length that no run of a controller on a scenario can
    fly: each pair is prepared (trimmed, designed, packed, its step checked at the start) on the
    nominal vehicle, as its runs will be. A step too long for the closed loop at the start
    (``dt_s = 0.02`` against 0.0115 s for the paper's loops), more steps than a run may take
    (``dt_s = 1e-9``) or a start that cannot be trimmed had made every run an error row and the
    campaign "succeed". A dispersed run may still fail at its own start: a result. ``where``:
    the table the keys are named in (``campaign`` or ``delay_margin``); ``gains``: controller ->
    the configurations it flies (a delay-margin study's, one per adaptation gain), refused only
    when none can fly."""
    from l1hsv.errors import L1HSVError
    from l1hsv.sim.simulate import MAX_STEPS, prepare
    from l1hsv.studies import _inputs

    vehicle = _inputs.nominal_vehicle(modes)
    for scenario in lists["scenarios"]:
        sc = _inputs.scenario(scenario, base_dir)
        end = sc.t_final_s if t_final is None else t_final
        if end / dt > MAX_STEPS:
            raise ParameterError(f"{where}.dt_s", f"{dt:g} s makes each run of {scenario!r} "
                                 f"({end:g} s) {end / dt:.3g} steps, more than the "
                                 f"{MAX_STEPS:.3g} a run may take: lengthen the step or "
                                 f"shorten the runs ({where}.t_final_s)")
        atm = atmospheres[scenario]
        for controller in lists["controllers"]:
            # a delay-margin study flies each of its gains: refused only if none can fly (its
            # default gain alone had refused a study whose gains all flew)
            configs = (gains or {}).get(controller) or [_inputs.autopilot(controller, base_dir)]
            first = None
            for ap in configs:
                try:
                    prepare(vehicle, ap, sc, dt, t_final=end,
                            atmosphere=None if atm == "us76" else atm)
                    break
                except L1HSVError as exc:
                    first = first or exc
            else:
                exc = first
                field = getattr(exc, "field", None)
                key = {"dt": f"{where}.dt_s", "t_final": f"{where}.t_final_s"}.get(
                    field, f"{where}.scenario" if where == "delay_margin" else
                    f"{where}.scenarios")
                why = _one_line(exc.message if field in ("dt", "t_final") else exc)
                raise ParameterError(key, f"no run of {controller!r} on {scenario!r} can fly: "
                                          f"on the nominal vehicle, {why}") from None


def _support(d: Dispersion) -> tuple[str, float, float]:
    """The key of ``d`` that sets its range and the least and largest value it can draw."""
    p = dict(d.params)
    if d.distribution in ("fixed", "choice"):
        vals = p["values"] if d.distribution == "choice" else (p["value"],)
        return ("values" if d.distribution == "choice" else "value"), min(vals), max(vals)
    if d.distribution == "uniform":
        return "low", p["low"], p["high"]
    return ("truncate", *d.bounds)


def _check_factor_range(d: Dispersion) -> None:
    """Refuse a factor whose distribution can draw outside the range the model takes (every
    such run would be an error), naming its key."""
    if d.quantity not in FACTOR_RANGE:
        return
    lo, hi = FACTOR_RANGE[d.quantity]
    key, d_lo, d_hi = _support(d)
    if d_lo < lo or d_hi > hi:
        if key == "low" and d_lo >= lo:
            key = "high"
        raise ParameterError(f"dispersions.{d.quantity}.{key}", f"{d.quantity} must be a "
                             f"factor in [{lo:g}, {hi:g}]; this distribution draws in "
                             f"[{d_lo:g}, {d_hi:g}]" + (" (truncate it inside)"
                                                        if key == "truncate" else ""))


def _check_delay_support(d: Dispersion, dt: float) -> None:
    """An input delay is 0 or in [the step, :data:`~l1hsv.sim.simulate.MAX_DELAY_S`] (the loop
    does not resolve a shorter one, and keeps no longer history): refuse a distribution that
    can draw one outside, naming its key."""
    from l1hsv.sim.simulate import MAX_DELAY_S

    if d.quantity not in DELAY_QUANTITIES:
        return
    p = dict(d.params)
    where = f"dispersions.{d.quantity}"
    if d.distribution in ("fixed", "choice"):
        vals = p["values"] if d.distribution == "choice" else (p["value"],)
        key = "values" if d.distribution == "choice" else "value"
        bad = [v for v in vals if 0 < v < dt]
        long = [v for v in vals if v > MAX_DELAY_S]
        long_key = key
    elif d.distribution == "uniform":
        key, bad = "low", [f"delays from {p['low']:g} to {dt:g} s"] if p["low"] < dt else []
        long_key, long = "high", [p["high"]] if p["high"] > MAX_DELAY_S else []
    else:
        key = "truncate"     # a value's normal is cut at 0: its lower tail draws from 0 on
        low = 0.0 if d.truncate is None else d.truncate[0]
        bad = [] if low >= dt else [f"delays from {low:g} to {dt:g} s"]
        long_key = "truncate"
        long = [] if d.truncate is not None and d.truncate[1] <= MAX_DELAY_S else [math.inf]
    if bad:
        what = bad[0] if isinstance(bad[0], str) else f"{bad[0]:g} s"
        # (a range from 0 had been called "can draw 0 s", which is allowed)
        raise ParameterError(f"{where}.{key}", f"a delay is 0 or at least dt_s = {dt:g} s (a "
                             f"shorter one is not resolved); this distribution can draw "
                             f"{what}" + (" (truncate it at >= dt_s)"
                                          if key == "truncate" else ""))
    if long:
        raise ParameterError(f"{where}.{long_key}", f"a delay is at most {MAX_DELAY_S:g} s (far "
                             f"beyond any loop's margin); this distribution can draw "
                             f"{long[0]:g} s" + (f" (truncate it at <= {MAX_DELAY_S:g} s)"
                                                  if long_key == "truncate" else ""))


def load_campaign(path) -> Campaign:
    """Read and check a campaign file."""
    from l1hsv._io import read_toml_file

    data = read_toml_file(path, "campaign file", "campaign")     # "" named as such, not "."
    path = Path(path)
    return campaign_from_dict(data, base_dir=path.parent, source=str(path))


# ---- one run -----------------------------------------------------------------------------------

def _one_line(exc) -> str:
    """An error's message as one line (a solver's may hold line breaks: a table's cell, the
    report's list)."""
    return " ".join(str(exc).split())


def _blank_row(campaign: Campaign, drawn: dict, i: int, controller: str, scenario: str) -> dict:
    return {"run": i, "controller": controller, "scenario": scenario, "status": "error",
            "message": "", **{d.column: drawn[d.quantity] for d in campaign.dispersions},
            **dict.fromkeys(METRICS, math.nan), HF_METRIC: math.nan, "t_fail_s": math.nan,
            "wall_s": math.nan, "loop_s": math.nan, "dt_used_s": campaign.dt_s,
            "trajectory": [], "command": []}


def _case(campaign: Campaign, drawn: dict, i: int, controller: str, scenario: str):
    """Draw ``i`` (its numbers ``drawn``, :meth:`Campaign.draw`) flown by ``controller`` on
    ``scenario``: a :class:`~l1hsv.sim.ensemble.Case` at the campaign's step (raises
    :class:`~l1hsv.errors.L1HSVError` for a draw that cannot be built)."""
    from l1hsv.sim.ensemble import Case
    from l1hsv.studies import _inputs
    from l1hsv.vehicle.atmosphere import Atmosphere
    from l1hsv.vehicle.model import Vehicle

    sc = _inputs.scenario(scenario, campaign.base_dir)
    ap = _inputs.autopilot(controller, campaign.base_dir)
    factors = {q: v for q, v in drawn.items() if q not in VALUE_QUANTITIES}
    n_modes = int(drawn.get(MODES_QUANTITY, campaign.modes))
    params = _inputs.nominal_params(n_modes)
    vp = {q: getattr(params, q) * f for q, f in factors.items()
          if q not in AUTOPILOT_QUANTITIES + ENVIRONMENT_QUANTITIES}
    air = Atmosphere("us76", density_scale=factors.get("density_scale", 1.0))
    if vp:
        params = params.replace(**vp)
    ap_changes = {q: getattr(ap, q) * f for q, f in factors.items()
                  if q in AUTOPILOT_QUANTITIES}
    if ap_changes:
        ap = ap.replace(**ap_changes)
    delays = {ch: drawn[q] for q, ch in DELAY_QUANTITIES.items() if q in drawn}
    noise = {st: drawn[q] for q, st in NOISE_QUANTITIES.items() if q in drawn}
    # designed on the nominal vehicle (campaign.modes), flown on the dispersed one from its
    # own trim; the nominal vehicle one object for all, so that the runs share its design
    dispersed = vp or air.density_scale != 1.0 or n_modes != campaign.modes
    nominal = _inputs.nominal_vehicle(campaign.modes)
    atm = campaign.atmosphere_of(scenario)
    return Case(sc, Vehicle(params, air) if dispersed else nominal, ap, campaign.dt_s, overrides={
        "t_final": campaign.t_final_s, "atmosphere": None if atm == "us76" else atm,
        "design_vehicle": nominal if dispersed else None,
        "input_delay_s": delays or None, "sensor_noise": noise or None,
        "noise_seed": campaign.noise_seed(i)})


def _fill(row: dict, r, sc, dt: float) -> None:
    """The row's status, message, metrics and sampled trajectory from the result ``r``."""
    from l1hsv.metrics import scenario_metrics

    row["dt_used_s"] = dt
    row["status"] = r.status.value
    row["message"] = r.message
    row["t_fail_s"] = math.nan if r.t_fail_s is None else float(r.t_fail_s)
    row["loop_s"] = float(r.wall_time_s)
    try:                           # a run too short for its step has no metrics: NaN
        m = scenario_metrics(r, sc)         # from the log: no dataset built
    except L1HSVError as exc:
        m = {}
        row["message"] += f"; no metrics: {_one_line(exc)}"
    for k in METRICS:
        v = m.get(k)
        row[k] = float(v) if isinstance(v, (int, float)) and v is not None else math.nan
    row["trajectory"], row["command"] = _sampled(r.log, sc, r.t_fail_s)
    row[HF_METRIC] = control_hf_rms(r) if r.ok else math.nan


def run_many(campaign: Campaign, keys: Iterable[tuple[int, str, str]]) -> list[dict]:
    """Fly the (draw, controller, scenario) ``keys`` through the ensemble path
    (:func:`l1hsv.sim.ensemble.simulate_iter`, one worker): their rows, in order (never
    raises for a failing run: a draw that cannot be built or trimmed is status "error" with
    the message). A run that diverges after the step check marked it is flown again alone at
    half the step, up to :data:`STIFF_RETRIES` times. ``wall_s`` is the keys' wall time per
    run: its compiled loop, its metrics and retries, and an equal share of the rest
    (drawing, preparing, building the results; none if the loops' thread overlapped this
    thread's work by more than the rest took: ``wall_s`` >= ``loop_s`` always); ``loop_s``
    its compiled loop's (the last flight's)."""
    from l1hsv.sim.ensemble import simulate_iter
    from l1hsv.sim.simulate import simulate

    keys = list(keys)
    drawn = [campaign.draw(k[0]) for k in keys]
    rows = [_blank_row(campaign, d, *k) for d, k in zip(drawn, keys, strict=True)]
    t0 = time.perf_counter()
    cases, where = [], []
    for n, k in enumerate(keys):
        try:
            cases.append(_case(campaign, drawn[n], *k))
            where.append(n)
        except L1HSVError as exc:
            rows[n]["message"] = _one_line(exc)
    extra = [0.0] * len(keys)
    first_loop = [0.0] * len(keys)
    for j, r in simulate_iter(cases, workers=1, return_exceptions=True):
        n, c = where[j], cases[j]
        t1 = time.perf_counter()
        first_loop[n] = 0.0 if isinstance(r, L1HSVError) else r.wall_time_s
        dt = c.dt
        try:
            for _ in range(STIFF_RETRIES):
                # diverged after the step check marked it: the step, not (yet) the loop
                if isinstance(r, L1HSVError) or r.status.value != "diverged" or \
                        r.t_stiff_s is None:
                    break
                dt /= 2
                r = simulate(c.vehicle, c.autopilot, c.scenario, dt, **c.overrides)
        except L1HSVError as exc:
            r = exc
        if isinstance(r, L1HSVError):
            rows[n]["status"], rows[n]["message"] = "error", _one_line(r)
        else:
            _fill(rows[n], r, c.scenario, dt)
        extra[n] = time.perf_counter() - t1
    # the rest (drawing, preparing, the results' datasets) in equal shares; none when the
    # loops, run in a thread beside this one's metrics, overlapped them (the share had been
    # negative: wall_s 0.094 s beside loop_s 0.156 s)
    share = max(0.0, (time.perf_counter() - t0 - sum(extra) - sum(first_loop))
                / max(len(keys), 1))
    for row, e, lp in zip(rows, extra, first_loop, strict=True):
        row["wall_s"] = share + e + lp
    return rows


def run_one(campaign: Campaign, i: int, controller: str, scenario: str) -> dict:
    """Fly draw ``i`` with ``controller`` on ``scenario``: the row of the table
    (:func:`run_many` of one key)."""
    return run_many(campaign, [(i, controller, scenario)])[0]


def _sampled(log, sc, t_fail) -> tuple[list, list]:
    """The primary response and its command every :data:`TRAJECTORY_DT_S` from 0 to the
    run's end (NaN from a divergence on), from the run's :class:`~l1hsv.sim.simulate.Log`."""
    from l1hsv.metrics import CHANNEL_VARS

    y_name, r_name = CHANNEL_VARS[sc.primary]
    t = log.time
    grid = np.arange(0.0, float(log.attrs["t_final_s"]) + 1e-9, TRAJECTORY_DT_S)
    out = []
    for name in (y_name, r_name):
        v = np.interp(grid, t, log[name])
        if t_fail is not None:
            v[grid > t_fail] = math.nan
        out.append(v.tolist())
    return out[0], out[1]


# ---- the table ---------------------------------------------------------------------------------
class RunTable:
    """The campaign's table: a folder of Parquet parts, each written whole (atomic rename), so
    that a kill loses at most the rows not yet flushed and never leaves half a file; the rows
    on disk are the runs done (:meth:`done`), which ``--resume`` skips."""

    def __init__(self, folder):
        self.folder = Path(folder)      # created by the first flush, not by a reader (a
        self._pending: list[dict] = []  # mistyped path read as empty had been created)

    def parts(self) -> list[Path]:
        return sorted(self.folder.glob("part-*.parquet"))

    def read(self):
        """Every row on disk as a pandas DataFrame (sorted by run, controller, scenario)."""
        import pandas as pd
        import pyarrow.parquet as pq

        parts = self.parts()
        if not parts and any(next((self.folder / sub).glob("part-*.parquet"), None)
                             for sub in ("runs", "delay_margin")):
            raise ParameterError("folder", f"{str(self.folder)!r} is a campaign's folder: its "
                                 f"tables are its 'runs' and 'delay_margin' folders (e.g. "
                                 f"RunTable({str(self.folder / 'runs')!r}))")
        if not parts:
            return pd.DataFrame(columns=["run", "controller", "scenario", "status"])
        df = pd.concat([pq.read_table(p).to_pandas() for p in parts], ignore_index=True)
        return df.sort_values(["run", "controller", "scenario"], ignore_index=True)

    def done(self) -> set[tuple[int, str, str]]:
        df = self.read()
        return {(int(r), c, s) for r, c, s in zip(df["run"], df["controller"], df["scenario"],
                                                   strict=True)}

    def add(self, row: dict) -> None:
        self._pending.append(row)

    def flush(self) -> None:
        if not self._pending:
            return
        import pandas as pd
        import pyarrow as pa
        import pyarrow.parquet as pq

        from l1hsv._io import atomic_write_file

        table = pa.Table.from_pandas(pd.DataFrame(self._pending), preserve_index=False)
        n = len(self.parts()) if self.folder.is_dir() else 0
        name = f"part-{n:06d}-{time.time_ns():x}.parquet"
        # a part that cannot be written (a full disk) is an error naming it, not pyarrow's
        # traceback; the rows on disk stay, and --resume flies the rest
        atomic_write_file(self.folder / name, lambda tmp: pq.write_table(table, tmp), "out_dir")
        self._pending = []


#: How the local workers run: "processes" (default: measured faster, docs/campaigns.md) or
#: "threads" (the compiled loop releases the GIL, the Python around it does not).
POOLS = ("processes", "threads")


def _task(campaign: Campaign, kind: str, key) -> list[dict]:
    """One unit of work: Monte Carlo runs ("mc", a list of (run, controller, scenario): one
    batch of the ensemble path) or a delay-margin point ("dm", (point, controller,
    scenario)): its rows."""
    if kind == "mc":
        return run_many(campaign, key)
    spec = campaign.delay_margin
    controller, gamma = spec.points()[key[0]]
    return [{"run": key[0], "scenario": spec.scenario, **search_point(spec, controller, gamma)}]


def _worker_start(parent: int) -> None:
    """A worker process's initializer. It dies with the campaign's process ``parent``: on Linux
    the parent's death sends it SIGKILL (``prctl(PR_SET_PDEATHSIG)``), so a campaign killed
    with SIGKILL leaves no worker waiting forever for work (measured before: two workers of
    220 MB each, still there after minutes). And BLAS runs one thread per call for the
    process's life: the workers already occupy the cores; a BLAS pool's threads would spin on
    them after every small call (trim, the step check's eigenvalues, the metrics' filters)."""
    import os
    import signal
    import sys

    from l1hsv._blas import limit_blas

    if sys.platform.startswith("linux"):
        import ctypes

        try:
            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)   # PR_SET_PDEATHSIG
        except (OSError, AttributeError):      # pragma: no cover - no prctl: no such guard
            pass
        if os.getppid() != parent:             # the parent died before the guard was set
            os._exit(1)
    # an interrupt (a terminal's Ctrl-C reaches the whole process group) is the campaign's to
    # handle: a worker it killed broke the pool, and the pool's shutdown then waited forever
    # on a worker blocked writing its result
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    limit_blas()


def _chunks(keys: list, workers: int) -> list[list]:
    """The Monte Carlo keys in batches of one controller and scenario: full batches of
    :data:`~l1hsv.sim.ensemble.LANES` (the vector-lane loop advances that many lanes whatever
    the number filled: a batch of 5 costs what one of 8 does), fewer only where the campaign
    has fewer than a full batch per worker. Batches small enough for each worker to get four
    (the rule before) had made 40 runs on 2 workers batches of 5: 1.06 times the runs per
    second of 1 worker on its full batches, measured."""
    from l1hsv.sim.ensemble import LANES

    size = max(1, min(LANES, math.ceil(len(keys) / workers)))
    by: dict[tuple, list] = {}
    for k in keys:
        by.setdefault(k[1:], []).append(k)
    per_group = [[g[j:j + size] for j in range(0, len(g), size)] for g in by.values()]
    # the groups in turn, so that a campaign stopped half-way has all of them half done
    return [c for rnd in itertools.zip_longest(*per_group) for c in rnd if c is not None]


def run_campaign(campaign: Campaign, out_dir, *, workers: int | None = None,
                 resume: bool = False, only: Iterable[int] | None = None,
                 progress: Callable[[int, int, int], None] | None = None,
                 flush_every_s: float = 2.0, scheduler: str | None = None,
                 pool: str = "processes") -> RunTable:
    """Run every (draw, controller, scenario) not yet in ``out_dir``'s table (all of them
    unless ``resume``), and every point of the ``[delay_margin]`` study not yet in its table
    (``out_dir/delay_margin``), on ``workers`` local processes (default: the machine's cores;
    1 runs in this process), or on a Dask cluster: ``scheduler`` "local" (a
    ``distributed.LocalCluster`` of ``workers`` processes) or a scheduler's address
    ("tcp://host:port"; its workers need l1hsv installed). ``progress(done, total, failed)``
    is called as rows arrive. Returns the Monte Carlo table (:func:`delay_margin_table` the
    other). A campaign that fails or is interrupted before a row is on disk removes the
    folder it created (e.g. a scheduler that cannot be reached)."""
    import shutil

    if pool not in POOLS:
        raise ParameterError("pool", f"must be one of {POOLS}, got {pool!r}")
    if workers is not None and (isinstance(workers, bool) or not isinstance(
            workers, numbers.Integral) or workers < 1):
        raise ParameterError("workers", f"must be a whole number >= 1, or None (the machine's "
                                        f"cores), got {workers!r}")
    if scheduler is not None:
        _dask_api(scheduler)
    if only is not None:
        if isinstance(only, str | bytes) or not isinstance(only, Iterable):
            raise ParameterError("only", f"must be a list of draw numbers (e.g. [3, 17]), got "
                                         f"{only!r:.60}")
        only = list(only)
        if not only:        # it read "draw(s)  are in the table already"
            raise ParameterError("only", "names no draw: give the draws to fly (e.g. [3, 17])")
        for i in only:      # 1.5 and "1" had raised from inside numpy; True had flown draw 1
            if isinstance(i, bool) or not isinstance(i, numbers.Integral) or i < 0:
                raise ParameterError("only", f"draws are whole numbers >= 0, got {i!r}")
        only = [int(i) for i in only]

    from l1hsv._io import usable_path

    out = usable_path(out_dir, "out_dir")        # a name too long: OSError from exists()
    if out.exists() and not out.is_dir():
        raise ParameterError("out_dir", f"{str(out)!r} is a file, not a folder")
    created = not out.exists()
    recorded = (out / FINGERPRINT).is_file()
    try:
        try:        # writable? (a traceback from deep inside the table's first mkdir before)
            out.mkdir(parents=True, exist_ok=True)
            tempfile.TemporaryFile(dir=out).close()
        except OSError as exc:
            raise ParameterError("out_dir", f"cannot write to {str(out)!r}: "
                                            f"{exc.strerror or exc}") from None
        return _run_campaign(campaign, out, workers, resume, only, progress, flush_every_s,
                             scheduler, pool)
    except BaseException:
        if not any(out.rglob("part-*.parquet")):
            if created:
                shutil.rmtree(out, ignore_errors=True)
            elif not recorded:     # a folder of one's own: it had kept a record of no rows,
                (out / FINGERPRINT).unlink(missing_ok=True)     # refusing the next campaign
        raise


#: The file beside a campaign's tables that records what made them (:func:`fingerprint`).
FINGERPRINT = "campaign.json"


def fingerprint(campaign: Campaign) -> dict:
    """What a campaign's rows depend on, JSON-ready: every key of the file but the number of
    runs, with each controller's and scenario's content (a file's, not its name's: an edited
    autopilot file is another campaign)."""
    import dataclasses

    from l1hsv.studies._inputs import autopilot_content, scenario_content

    def dm_spec(d):
        spec = {k: v for k, v in dataclasses.asdict(d).items() if k != "base_dir"}
        spec["controllers"] = {c: autopilot_content(c, d.base_dir) for c in d.controllers}
        spec["scenario"] = scenario_content(d.scenario, d.base_dir)
        return spec

    b = campaign.base_dir
    return {"name": campaign.name, "seed": campaign.seed,
            "controllers": {c: autopilot_content(c, b) for c in campaign.controllers},
            "scenarios": {n: scenario_content(n, b) for n in campaign.scenarios},
            "dispersions": [[d.quantity, d.distribution, [list(kv) for kv in d.params],
                             None if d.truncate is None else list(d.truncate)]
                            for d in campaign.dispersions],
            "modes": campaign.modes, "dt_s": campaign.dt_s, "t_final_s": campaign.t_final_s,
            "atmosphere": campaign.atmosphere, "atmospheres": dict(campaign.atmospheres),
            "delay_margin": None if campaign.delay_margin is None
            else dm_spec(campaign.delay_margin)}


def _check_fingerprint(campaign: Campaign, out: Path, has_rows: bool) -> None:
    """Record the campaign beside its tables, or, when they exist (``--resume``, ``--only``),
    refuse a campaign that is not the one that made them: its rows would be mixed. Rows with no
    record (``has_rows``, the file deleted) are refused too: nothing tells whose they are."""
    import json

    from l1hsv._io import atomic_write_file

    path = out / FINGERPRINT
    mine = json.loads(json.dumps(fingerprint(campaign)))     # as it reads back
    if has_rows and not path.is_file():
        # it had resumed them as this campaign's, then stamped them all with its record
        raise ParameterError("out_dir", f"the table in {str(out)!r} has no {FINGERPRINT}: "
                             f"nothing tells which campaign made its rows, so they cannot be "
                             f"resumed or added to; use another folder")
    if path.is_file():
        theirs = json.loads(path.read_text())
        changed = [k for k in sorted(set(mine) | set(theirs)) if mine.get(k) != theirs.get(k)]
        if changed:
            raise ParameterError("out_dir", f"the table in {str(out)!r} was made by another "
                                 f"campaign (it differs in {', '.join(changed)}): its rows "
                                 f"would be mixed with this one's; use another folder")
        return
    text = json.dumps(mine, indent=1) + "\n"
    atomic_write_file(path, lambda p: Path(p).write_text(text), "out_dir")


def _run_campaign(campaign, out, workers, resume, only, progress, flush_every_s, scheduler,
                  pool) -> RunTable:
    import os

    table = RunTable(out / "runs")
    dm_table = RunTable(out / "delay_margin") if campaign.delay_margin is not None else None
    has_rows = bool(table.parts() or (dm_table and dm_table.parts()))
    if has_rows and not resume and only is None:
        raise ParameterError("out_dir", f"{out} already holds a campaign table; resume it "
                                        f"(resume=True, --resume) or use another folder")
    _check_fingerprint(campaign, out, has_rows)
    done = table.done() if resume or only is not None else set()
    mc_keys = [k for k in campaign.keys(only) if k not in done]
    if only is not None and not mc_keys:
        raise ParameterError("only", f"draw(s) {', '.join(map(str, sorted(set(only))))} are in "
                                     f"the table of {str(out)!r} already: nothing to fly "
                                     f"(another folder flies them again)")
    workers = int(workers or os.cpu_count() or 1)
    if dm_table is not None and only is None:
        dm_done = dm_table.done() if resume else set()
        spec = campaign.delay_margin
        # the slow searches first, so that the pool's last task is a short one
        todo = [("dm", (i, c, spec.scenario)) for i, (c, _) in enumerate(spec.points())
                if (i, c, spec.scenario) not in dm_done]
    else:
        todo = []
    todo += [("mc", chunk) for chunk in _chunks(mc_keys, workers)]
    total = len(mc_keys) + sum(kind == "dm" for kind, _ in todo)
    n_done = n_failed = 0
    last = time.monotonic()

    def take(kind, rows):
        nonlocal n_done, n_failed, last
        for row in rows:
            (table if kind == "mc" else dm_table).add(row)
            n_done += 1
            n_failed += kind == "mc" and row["status"] not in ("ok", "stiff")
        if progress:
            progress(n_done, total, n_failed)
        if time.monotonic() - last > flush_every_s:
            table.flush()
            if dm_table is not None:
                dm_table.flush()
            last = time.monotonic()

    from l1hsv._blas import one_blas_thread

    with one_blas_thread():           # in this process; the workers: _worker_start
        try:
            if scheduler is not None:
                _on_dask(campaign, todo, scheduler, workers, take)
            elif workers == 1 or total <= 1:
                for kind, k in todo:
                    take(kind, _task(campaign, kind, k))
            else:
                from concurrent.futures import (
                    ProcessPoolExecutor,
                    ThreadPoolExecutor,
                    as_completed,
                )

                if pool == "processes":
                    px = ProcessPoolExecutor(max_workers=workers, initializer=_worker_start,
                                             initargs=(os.getpid(),))
                else:
                    px = ThreadPoolExecutor(max_workers=workers)
                try:
                    futures = {px.submit(_task, campaign, kind, k): kind for kind, k in todo}
                    for f in as_completed(futures):
                        take(futures[f], f.result())
                except BaseException:
                    # an interrupt or a failure: the queued batches cancelled, the running ones
                    # let finish (not taken: a resume flies them); leaving the pool as a
                    # context had flown every queued batch first
                    px.shutdown(wait=True, cancel_futures=True)
                    raise
                finally:
                    px.shutdown(wait=True)
        finally:
            table.flush()
            if dm_table is not None:
                dm_table.flush()
    return table


def delay_margin_table(out_dir):
    """The ``[delay_margin]`` study's rows in ``out_dir`` (a pandas DataFrame; empty if
    none)."""
    folder = Path(out_dir) / "delay_margin"
    if not folder.is_dir():
        import pandas as pd

        return pd.DataFrame(columns=["run", "controller", "scenario"])
    return RunTable(folder).read()


def _dask_api(scheduler):
    """``distributed``'s (Client, LocalCluster, as_completed), once ``scheduler`` is checked:
    "local" or an address, and the optional dependency installed (before anything is
    written)."""
    if not isinstance(scheduler, str) or not (scheduler == "local" or "://" in scheduler):
        raise ParameterError("--scheduler", f"must be 'local' or an address "
                                            f"tcp://HOST:PORT, got {scheduler!r}")
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError as exc:          # an optional dependency: the extra "cluster"
        raise ParameterError("--scheduler", f"needs dask.distributed, not installed ({exc}): "
                                            "install the extra 'cluster' (pip install "
                                            "'l1hsv[cluster]', or -e '.[cluster]' in a "
                                            "checkout)") from None
    return Client, LocalCluster, as_completed


def _on_dask(campaign, todo, scheduler: str, workers: int, take) -> None:
    """The runs as tasks of a Dask cluster, their rows taken as they complete."""
    Client, LocalCluster, as_completed = _dask_api(scheduler)
    cluster = None
    try:
        if scheduler == "local":
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   dashboard_address=None)
            client = Client(cluster)
        else:
            try:
                client = Client(scheduler, timeout="20s")
            except OSError as exc:
                raise ParameterError("--scheduler", f"cannot reach {scheduler} ({exc})") from None
        with client:
            futures = [client.submit(_task, campaign, kind, k, pure=False) for kind, k in todo]
            kinds = {f.key: kind for f, (kind, _) in zip(futures, todo, strict=True)}
            for f in as_completed(futures):
                take(kinds[f.key], f.result())
    finally:
        if cluster is not None:
            cluster.close()
