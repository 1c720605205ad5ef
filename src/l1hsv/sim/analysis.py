"""The closed loop linearised at trim: its eigenvalues, with frequency, damping, the state that
dominates each and the loop it belongs to (``l1hsv analyze``).

The whole closed loop (plant, servo, the autopilot's loops with their predictors, estimates and
filters) is linearised by central differences of the compiled derivative the simulator runs
(:func:`l1hsv.sim.simulate.closed_loop_jacobian`), at the trim point, every estimate at its
initial value and every command held at trim. A pole's dominant state is the largest entry of
its participation factors (right times left eigenvector, normalised); its loop is the loop
that state belongs to (plant states: ``h`` altitude, ``V`` velocity, ``gamma`` gamma, ``theta``
and ``q`` pitch, the elevator ``servo``, the beam ``structure``).
"""

from __future__ import annotations

import cmath
import math
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import brentq

from l1hsv.autopilot.config import AutopilotConfig, load_autopilot
from l1hsv.autopilot.synthesis import synthesize
from l1hsv.errors import ParameterError
from l1hsv.scenarios import Scenario, Start
from l1hsv.sim import engine as E
from l1hsv.sim.simulate import (
    check_parts,
    closed_loop_jacobian,
    notice_compile,
    pack,
    structure_label,
)
from l1hsv.vehicle.linearize import linearize
from l1hsv.vehicle.model import Vehicle
from l1hsv.vehicle.trim import trim

_PLANT_LOOP = {"h": "altitude", "V": "velocity", "gamma": "gamma", "theta": "pitch",
               "q": "pitch", "delta_e": "servo", "delta_e_dot": "servo"}

#: A pole is reported unstable above this real part [1/s] (the central differences' noise on
#: the Jacobian is far below it).
UNSTABLE_ABOVE = 1e-9


@dataclass(frozen=True)
class Pole:
    """One eigenvalue of the closed loop (one per complex pair, Im >= 0)."""

    eigenvalue: complex
    frequency_hz: float
    damping: float
    dominant_state: str
    loop: str

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready; the damping of a pole at the origin (undefined) is None."""
        return {"re": float(self.eigenvalue.real), "im": float(self.eigenvalue.imag),
                "frequency_hz": self.frequency_hz,
                "damping": None if math.isnan(self.damping) else self.damping,
                "dominant_state": self.dominant_state, "loop": self.loop}


@dataclass(frozen=True)
class ClosedLoopAnalysis:
    """The poles of the closed loop at one trim point, the unstable ones first."""

    poles: tuple[Pole, ...]
    states: tuple[str, ...]
    outer: str
    controller: str
    n_modes: int
    atmosphere: str
    warnings: tuple[str, ...] = field(default=())
    loops: dict = field(default_factory=dict)

    @property
    def unstable(self) -> tuple[Pole, ...]:
        return tuple(p for p in self.poles if p.eigenvalue.real > UNSTABLE_ABOVE)

    def to_dict(self) -> dict[str, Any]:
        return {"eigenvalues": [p.to_dict() for p in self.poles],
                "unstable": [p.to_dict() for p in self.unstable],
                "outer": self.outer, "controller": self.controller, "n_modes": self.n_modes,
                "atmosphere": self.atmosphere, "warnings": list(self.warnings),
                "loops": {k: v.to_dict() for k, v in self.loops.items()}}


def _state_names(vehicle: Vehicle, casc) -> list[str]:
    return list(vehicle.state_names) + casc.state_names()


def _loop_of(name: str) -> str:
    if "." in name:
        return name.split(".", 1)[0]
    if name.startswith("xi"):
        return "structure"
    return _PLANT_LOOP.get(name, "plant")


def analyze(vehicle: Vehicle | None = None, autopilot: AutopilotConfig | str | None = None,
            speed_m_s: float | None = None, altitude_m: float | None = None,
            gamma_rad: float = 0.0, outer: str = "altitude", atmosphere: str | None = None
            ) -> ClosedLoopAnalysis:
    """Linearise the closed loop of ``vehicle`` and ``autopilot`` at a trim point (default: the
    paper's) with the outer loop ``outer`` ("altitude": all four loops closed; "gamma": the
    flight-path loop takes the command) and return its poles."""
    from l1hsv.units import FT
    from l1hsv.vehicle.reference import PAPER_ALTITUDE_FT, PAPER_SPEED_M_S
    from l1hsv.vehicle.trim import _real

    if not isinstance(outer, str) or outer not in ("gamma", "altitude"):
        raise ParameterError("outer", f"must be 'gamma' or 'altitude', got {outer!r}")
    # the kinds checked up front, as simulate does (a string speed raised a ValueError, an
    # autopilot of 3 an AttributeError; "25908" was taken as an altitude)
    check_parts(vehicle, autopilot)
    vehicle = vehicle or Vehicle.paper()
    if autopilot is None or isinstance(autopilot, str | os.PathLike):
        autopilot = load_autopilot(autopilot)
    speed = PAPER_SPEED_M_S if speed_m_s is None else _real(speed_m_s, "speed_m_s")
    h = PAPER_ALTITUDE_FT * FT if altitude_m is None else _real(altitude_m, "altitude_m")
    gamma_rad = _real(gamma_rad, "gamma_rad")
    if atmosphere is not None:
        vehicle = vehicle.with_atmosphere(atmosphere, h)
    op = trim(vehicle, speed_m_s=speed, altitude_m=h, gamma_rad=gamma_rad)
    gains = synthesize(autopilot, op, linearize(op))
    try:        # the scenario's rules (outer = "altitude" starts level), this function's names
        sc = Scenario("analysis", Start(speed, h, gamma_rad), {}, outer=outer,
                      primary="altitude" if outer == "altitude" else "gamma", t_final_s=1.0)
    except ParameterError as exc:
        if exc.field != "start.gamma_rad":
            raise
        raise ParameterError("gamma_rad", exc.message) from None
    pk = pack(vehicle, autopilot, gains, op, sc)
    notice_compile(("derivative", pk.code), (E._bound_deriv(pk.code),),
                   structure_label(vehicle.n_modes, autopilot) + " (its derivative)")
    J, J_aux = closed_loop_jacobian(pk, with_aux=True)
    order = ["pitch", "gamma", "velocity"] + (["altitude"] if outer == "altitude" else [])
    margins = loop_margins(pk, order, J, J_aux)
    names = _state_names(vehicle, pk.cascade)
    if outer == "gamma":          # the altitude loop's states are frozen: not part of the loop
        keep = [i for i, n in enumerate(names) if not n.startswith("altitude.")]
        J = J[np.ix_(keep, keep)]
        names = [names[i] for i in keep]
    w, vr = np.linalg.eig(J)
    vl = np.linalg.inv(vr)
    poles = []
    for k in range(w.size):
        lam = complex(w[k])
        if lam.imag < -1e-12:
            continue
        part = np.abs(vr[:, k] * vl[k, :])
        dom = names[int(np.argmax(part))]
        mag = abs(lam)
        poles.append(Pole(lam, mag / (2 * math.pi),
                          -lam.real / mag if mag > 0 else float("nan"), dom, _loop_of(dom)))
    poles.sort(key=lambda p: (p.eigenvalue.real <= UNSTABLE_ABOVE, -p.eigenvalue.real
                              if p.eigenvalue.real > UNSTABLE_ABOVE else abs(p.eigenvalue)))
    warnings = [f"unstable: {p.eigenvalue.real:+.4g} {p.eigenvalue.imag:+.4g}j "
                f"({p.frequency_hz:.4g} Hz), dominated by {p.dominant_state} ({p.loop} loop)"
                for p in poles if p.eigenvalue.real > UNSTABLE_ABOVE]
    if autopilot.law == "piecewise":
        warnings.append(f"the piecewise-constant law updates its estimates every "
                        f"{autopilot.sample_time_s:g} s, outside the continuous derivative "
                        f"linearised here: these poles and margins hold the estimates (the loops "
                        f"as the baseline's, without adaptation), not the law's sampled dynamics")
    if gamma_rad != 0.0 and vehicle.atmosphere.frozen_at_m is None:
        # a climb or dive through air that changes is no equilibrium: the loops' aero gains
        # move with the density (a 3 deg dive held by paper-corrected diverged at 19.6 s, its
        # margins read 1.59 dB / 8.4 deg here with no word)
        from l1hsv.vehicle.atmosphere import H_MAX_M, H_MIN_M, air_data

        rate = speed * math.sin(gamma_rad)
        lo, hi = max(h - 50.0, H_MIN_M), min(h + 50.0, H_MAX_M)
        rho = air_data(h).density_kg_m3
        drho = (air_data(hi).density_kg_m3 - air_data(lo).density_kg_m3) / (hi - lo)
        warnings.append(f"a {'climb' if rate > 0 else 'dive'} at {math.degrees(gamma_rad):.3g} "
                        f"deg in the {vehicle.atmosphere.name} atmosphere is no equilibrium: the "
                        f"density changes by {100 * abs(drho * rate) / rho:.2g} % per s along it, "
                        f"and the loops' gains with it; these poles and margins hold at the "
                        f"trim instant only (atmosphere 'frozen' makes it one)")
    inner = {"gamma": "pitch", "altitude": "gamma"}      # the loop each outer loop commands
    for loop, below in inner.items():
        if loop in margins and below in margins:
            wo, wi = margins[loop].crossover_rad_s, margins[below].crossover_rad_s
            if math.isfinite(wo) and math.isfinite(wi) and wo > 0 and wi > 0 and wi < 3 * wo:
                warnings.append(f"the {loop} loop crosses over at {wo:.3g} rad/s, within a "
                                f"factor 3 of the {below} loop inside it ({wi:.3g} rad/s): the "
                                f"time-scale separation of the cascade is thin")
    return ClosedLoopAnalysis(tuple(poles), tuple(names), outer, autopilot.controller,
                              vehicle.n_modes, vehicle.atmosphere.to_attr(), tuple(warnings),
                              margins)


#: loop -> index of its physical command in the logged signals (AUX_NAMES)
_LOOP_COMMAND = {"altitude": 0, "gamma": 1, "pitch": 2, "velocity": 5}


@dataclass(frozen=True)
class LoopMargins:
    """One loop broken at its input (its physical command), the others closed."""

    loop: str
    gain_margin_db: float
    phase_margin_deg: float
    delay_margin_s: float
    crossover_rad_s: float

    def to_dict(self) -> dict[str, Any]:
        def num(v):
            return None if not math.isfinite(v) else float(v)

        return {"gain_margin_db": num(self.gain_margin_db),
                "phase_margin_deg": num(self.phase_margin_deg),
                "delay_margin_s": num(self.delay_margin_s),
                "crossover_rad_s": num(self.crossover_rad_s)}


def loop_margins(pk, loops, A, A_aux, systems=None) -> dict[str, LoopMargins]:
    """Loop-at-a-time margins: for each loop, a signal w added to its physical command (the
    break points :data:`l1hsv.autopilot.cascade.BREAKS`) and the command the loop computes, y,
    give the closed-loop transfer T = y/w; with the loop cut, its loop transfer is
    L = -T/(1 + T) (negative-feedback convention), whose gain and phase margins, crossover and
    delay margin (phase margin / crossover) are the loop's. ``A`` and ``A_aux`` are the closed
    loop's linearisation and its logged signals' (:func:`~l1hsv.sim.simulate.
    closed_loop_jacobian` with ``with_aux``); only the break signal's column is computed here.
    States that the linearisation leaves constant (a zero row of A and B: the estimates with
    no signal at trim) are left out. ``systems``, a dict, receives each loop's (A, B, C, D)
    of T."""
    from l1hsv.autopilot.cascade import BREAKS, C_AP

    n = pk.z0.size
    c0 = int(pk.data[E.D_C])
    ap0 = c0 + int(pk.data[c0 + C_AP])
    out = {}
    systems = {} if systems is None else systems
    for loop in loops:
        k = _LOOP_COMMAND[loop]
        aux = np.zeros(E.N_AUX)
        E.closed_loop_rhs(pk.data, pk.code, aux)(0.0, pk.z0)
        hw = 1e-7 * max(1.0, abs(float(aux[k])))      # relative to the command's size
        columns = []
        for sign in (1.0, -1.0):
            D = pk.data.copy()
            D[ap0 + BREAKS[loop]] += sign * hw
            dz = E.closed_loop_rhs(D, pk.code, aux)(0.0, pk.z0)
            columns.append((dz, aux[k]))
        B = ((columns[0][0] - columns[1][0]) / (2 * hw))[:, None]
        d = (columns[0][1] - columns[1][1]) / (2 * hw) - 1.0    # y = command - w
        keep = [i for i in range(n) if np.any(A[i] != 0.0) or B[i, 0] != 0.0]
        systems[loop] = (A[np.ix_(keep, keep)], B[keep], A_aux[k:k + 1, keep], float(d))
        out[loop] = _margins(loop, *systems[loop])
    return out


#: Frequency grid of the margins [rad/s]: from far below the slowest loop to above the servo.
_W = np.logspace(-4, 3.5, 6000)
#: Around each lightly damped pole of T and of L (eigenvalue s = -a + j w0, a << w0), whose peak
#: is a few a wide, the grid is refined: :data:`_PEAK_POINTS` points over w0 +- _PEAK_SPAN a
#: (a bending mode damped 1e-4 is 0.02 rad/s wide at 224 rad/s, where _W is 0.65 rad/s apart:
#: the printed pitch loop's crossings there had been missed, its margins read 4.1 dB and 40.8
#: deg, 224 rad/s giving -1.7 dB and -14.4 deg)
_PEAK_POINTS, _PEAK_SPAN = 80, 10.0        # (even: w0 itself, singular for a pole on the axis,
#                                             is never a point)


def _grid(A, B, C, D) -> np.ndarray:
    """:data:`_W` with the points around the lightly damped poles of T = C (sI - A)^-1 B + D
    (eigenvalues of A) and of L = -T/(1 + T) (the zeros of 1 + T: eigenvalues of
    A - B C / (1 + D))."""
    lam = [np.linalg.eigvals(A)] if A.size else []
    if A.size and abs(1.0 + D) > 0:
        lam.append(np.linalg.eigvals(A - B @ C / (1.0 + D)))
    extra = []
    for s in np.concatenate(lam) if lam else ():
        w0, a = abs(s.imag), abs(s.real)
        if _W[0] < w0 < _W[-1] and a < 0.05 * w0:          # a peak narrower than 10 % of w0
            a = max(a, 1e-9 * w0)
            extra.append(w0 + a * np.linspace(-_PEAK_SPAN, _PEAK_SPAN, _PEAK_POINTS))
    if not extra:
        return _W
    w = np.unique(np.concatenate([_W, *extra]))
    return w[(w >= _W[0]) & (w <= _W[-1])]          # a wide peak reaches below 0 rad/s


def _margins(loop, A, B, C, D) -> LoopMargins:
    """Margins of L = -T/(1 + T), T(jw) = C (jw I - A)^-1 B + D evaluated directly on a dense
    frequency grid (linear solves, no polynomials: a 30-state loop is too ill-conditioned for
    a transfer function; refined around lightly damped poles, :func:`_grid`), each crossing
    found between its two samples on the exact response; the smallest margins over all
    crossings."""
    n = A.shape[0]
    eye = np.eye(n)

    def transfer(w: float) -> complex:          # C (jw I - A)^-1 B, the feedthrough apart
        return complex((C @ np.linalg.solve(1j * w * eye - A, B))[0, 0])

    grid = _grid(A, B, C, D)
    G = np.array([transfer(w) for w in grid])
    # 1 + T = G + (D + 1) summed without the 1: where the loop's gain is high, T is -1 to the
    # last digit and 1.0 + T was exactly 0 (MRAC, 2 modes: L = inf below 2e-4 rad/s, then
    # NaN phases through the whole unwrapped grid); the frequencies where L is still not
    # finite are left out
    S = G + (D + 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        L = (1.0 - S) / S
    ok = np.isfinite(L) & (L != 0)
    W, L = grid[ok], L[ok]
    mag = np.abs(L)
    ph = np.unwrap(np.angle(L))

    def loop_at(w: float) -> complex:
        s_ = transfer(w) + (D + 1.0)
        return (1.0 - s_) / s_

    def phase_at(w: float, near: float) -> float:       # unwrapped: the branch nearest `near`
        p = cmath.phase(loop_at(w))
        return p + 2 * math.pi * round((near - p) / (2 * math.pi))

    def root(fun, i: int) -> float:
        """The crossing between samples i and i + 1, found on the exact response (brentq in
        log w): an interpolation between samples had been 0.3 % off at a resonance."""
        lo, hi = math.log(W[i]), math.log(W[i + 1])
        try:
            return math.exp(brentq(lambda lw: fun(math.exp(lw)), lo, hi, xtol=1e-14,
                                   rtol=1e-13))
        except (ValueError, RuntimeError):        # no sign change on the exact response
            return math.nan

    crossings = []                                  # (phase margin [deg], frequency)
    for i in np.flatnonzero(np.diff(np.sign(np.log(mag))) != 0):
        mid = 0.5 * (ph[i] + ph[i + 1])
        w = root(lambda w_: math.log(abs(loop_at(w_))), i)
        if not math.isfinite(w):
            f = math.log(mag[i]) / (math.log(mag[i]) - math.log(mag[i + 1]))
            w = W[i] * (W[i + 1] / W[i]) ** f
        p = phase_at(w, mid)
        crossings.append(((math.degrees(p) + 360.0) % 360.0 - 180.0, w))   # in (-180, 180]
    pm, wc = min(crossings, key=lambda c: abs(c[0]), default=(math.inf, math.nan))
    gm = math.inf
    rel = (ph + math.pi) / (2 * math.pi)            # phase crossings of -180 deg (mod 360)
    for i in np.flatnonzero(np.floor(rel[:-1]) != np.floor(rel[1:])):
        target = (2 * math.pi * (math.ceil(rel[i]) if rel[i + 1] > rel[i] else
                                 math.floor(rel[i])) - math.pi)
        mid = 0.5 * (ph[i] + ph[i + 1])
        w = root(lambda w_, t=target, c=mid: phase_at(w_, c) - t, i)
        if math.isfinite(w):
            m = abs(loop_at(w))
        else:
            f = (math.ceil(rel[i]) - rel[i]) / (rel[i + 1] - rel[i]) if rel[i + 1] > rel[i] \
                else (rel[i] - math.floor(rel[i])) / (rel[i] - rel[i + 1])
            m = mag[i] * (mag[i + 1] / mag[i]) ** f
        g = -20.0 * math.log10(m)
        if abs(g) < abs(gm):
            gm = g
    # the delay margin: 0 if the closed loop is unstable at zero delay, else the least over
    # every gain crossing of the delay that turns its phase to -180 deg, (PM_i mod 360) / w_i
    # (as l1hsv.l1.analysis.delay_margin_tf). It was the smallest PM's crossing's alone (2.317 s
    # for the printed gamma loop, which also crosses at 12.3 rad/s with 54 deg: 0.076 s), and 0
    # whenever that PM was negative: 0 s for the printed pitch loop with 2 modes, stable, whose
    # crossings at a bending resonance (81.2 rad/s, -11 and -41 deg) take 69-75 ms and whose
    # first (58.3 rad/s, 16.8 deg) 5.0 ms
    stable = bool(np.all(np.linalg.eigvals(A).real <= UNSTABLE_ABOVE)) if n else True
    if not stable:
        dm = 0.0
    elif not crossings:
        dm = math.inf
    else:
        dm = min(math.radians(m % 360.0) / w for m, w in crossings)
    return LoopMargins(loop, gm, pm, dm, wc)
