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

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from l1hsv.autopilot.cascade import LOOPS
from l1hsv.autopilot.config import AutopilotConfig, load_autopilot
from l1hsv.autopilot.synthesis import synthesize
from l1hsv.errors import ParameterError
from l1hsv.scenarios import Scenario, Start
from l1hsv.sim.simulate import closed_loop_jacobian, pack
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

    @property
    def unstable(self) -> tuple[Pole, ...]:
        return tuple(p for p in self.poles if p.eigenvalue.real > UNSTABLE_ABOVE)

    @property
    def least_damped(self) -> Pole:
        """The pole with the least damping ratio (poles at the origin left out)."""
        return min((p for p in self.poles if not math.isnan(p.damping)),
                   key=lambda p: p.damping)

    def to_dict(self) -> dict[str, Any]:
        return {"eigenvalues": [p.to_dict() for p in self.poles],
                "unstable": [p.to_dict() for p in self.unstable],
                "outer": self.outer, "controller": self.controller, "n_modes": self.n_modes,
                "atmosphere": self.atmosphere, "warnings": list(self.warnings)}


def _state_names(vehicle: Vehicle, casc) -> list[str]:
    names = list(vehicle.state_names)
    for loop in LOOPS:
        a, b = casc.slices[loop]
        parts = casc.laws[loop].split_state(np.zeros((1, b - a)))
        for key, arr in parts.items():
            width = 1 if np.asarray(arr).ndim == 1 else np.asarray(arr).shape[1]
            names += [f"{loop}.{key}" if width == 1 else f"{loop}.{key}{i + 1}"
                      for i in range(width)]
    return names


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

    if outer not in ("gamma", "altitude"):
        raise ParameterError("outer", f"must be 'gamma' or 'altitude', got {outer!r}")
    vehicle = vehicle or Vehicle.paper()
    if autopilot is None or isinstance(autopilot, str):
        autopilot = load_autopilot(autopilot)
    speed = PAPER_SPEED_M_S if speed_m_s is None else float(speed_m_s)
    h = PAPER_ALTITUDE_FT * FT if altitude_m is None else float(altitude_m)
    if atmosphere is not None:
        vehicle = vehicle.with_atmosphere(atmosphere, h if atmosphere == "frozen" else None)
    op = trim(vehicle, speed_m_s=speed, altitude_m=h, gamma_rad=gamma_rad)
    gains = synthesize(autopilot, op, linearize(op))
    sc = Scenario("analysis", Start(speed, h, gamma_rad), {}, outer=outer,
                  primary="altitude" if outer == "altitude" else "gamma", t_final_s=1.0)
    pk = pack(vehicle, autopilot, gains, op, sc)
    J = closed_loop_jacobian(pk)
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
    return ClosedLoopAnalysis(tuple(poles), tuple(names), outer, autopilot.controller,
                              vehicle.n_modes, vehicle.atmosphere.to_attr(), tuple(warnings))
