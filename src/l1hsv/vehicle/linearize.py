"""Linearisation about an operating point, modal analysis and the paper's subsystem blocks.

``A = df/dx`` and ``B = df/du`` are taken by central differences of the compiled right-hand side
with steps ``eps^(1/3)`` times each variable's typical size (truncation and rounding error below
1e-9 relative; ``tests/test_linearize.py`` checks A against a small-perturbation nonlinear run).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from l1hsv.errors import ParameterError
from l1hsv.vehicle import kernel
from l1hsv.vehicle.model import INPUT_NAMES, INPUT_UNITS
from l1hsv.vehicle.trim import OperatingPoint

_STEP = np.finfo(float).eps ** (1.0 / 3.0)


def _typical_state(n_modes: int) -> np.ndarray:
    # h [m], V [m/s], gamma, theta [rad], q [rad/s], delta, delta_dot, xi [m], xi_dot [m/s]
    return np.concatenate([[1.0, 10.0, 0.01, 0.01, 0.01, 0.01, 0.01],
                           np.full(n_modes, 0.01), np.full(n_modes, 0.01)])


_TYPICAL_INPUT = np.array([1e3, 100.0])


#: The rigid-body subsystem's states (paper, Section IV-A).
RIGID_STATES = ("V", "gamma", "theta", "q")


@dataclass(frozen=True)
class Subsystem:
    """A diagonal block of A (paper, Section IV-A)."""

    name: str
    states: tuple[str, ...]
    A: np.ndarray

    @property
    def eigenvalues(self) -> np.ndarray:
        return _sorted_eigs(np.linalg.eigvals(self.A))

    def to_dict(self) -> dict[str, Any]:
        return {"states": list(self.states), "A": self.A.tolist(),
                "eigenvalues": [[float(e.real), float(e.imag)] for e in self.eigenvalues],
                "eigenvalue_units": EIGENVALUE_UNITS}


#: How an eigenvalue is written in the dictionaries (JSON): its unit and form.
EIGENVALUE_UNITS = "1/s, [real, imaginary]"


def _sorted_eigs(e: np.ndarray) -> np.ndarray:
    return e[np.lexsort((e.imag, e.real))]


@dataclass(frozen=True)
class ModeInfo:
    """One eigenvalue (one per complex pair) with frequency, damping and dominant state. An
    eigenvalue zero within round-off (:data:`ZERO_RELATIVE`) has no frequency or damping
    (NaN) and ``zero_within_round_off``."""

    eigenvalue: complex
    frequency_hz: float          # natural frequency |lambda| / 2 pi
    damped_frequency_hz: float   # |Im lambda| / 2 pi
    damping_ratio: float         # -Re lambda / |lambda|
    dominant_state: str
    participation: dict[str, float]
    zero_within_round_off: bool = False

    def to_dict(self) -> dict[str, Any]:
        return {"eigenvalue": [float(self.eigenvalue.real), float(self.eigenvalue.imag)],
                "eigenvalue_units": EIGENVALUE_UNITS, "frequency_hz": self.frequency_hz,
                "damped_frequency_hz": self.damped_frequency_hz,
                "damping_ratio": self.damping_ratio, "dominant_state": self.dominant_state,
                "participation": self.participation,
                "zero_within_round_off": self.zero_within_round_off}


#: An eigenvalue below this fraction of the largest rigid-body one (a mode not dominated by a
#: bending state) is zero within round-off (chosen: at the paper's trim point a triple zero of
#: the 9-state model comes out at 2.5e-6 to 4.1e-6 1/s, 5.4e-7 of the largest rigid-body
#: eigenvalue, 7.63 1/s; the slowest true mode there is at 0.039 1/s, 5.1e-3 of it, and in the
#: frozen atmosphere the speed's at 1.9e-3 1/s, 2.5e-4 of it). Not the largest of all: each
#: added bending mode raises that one (tens to thousands of 1/s), and a true slow pole of
#: 1.7e-3 1/s was hidden with 3 modes. A physical root this slow (a time constant above
#: 1 / 7.6e-5 1/s = 3.6 h at the paper's point) cannot be told from round-off and is flagged:
#: a climbing trim's V-dominated root, +1.08e-4 1/s per degree of climb, below about 0.7 deg.
ZERO_RELATIVE = 1e-5


@dataclass(frozen=True)
class LinearModel:
    """``dx = A dx + B du`` about ``op``, with names and units of states and inputs."""

    A: np.ndarray
    B: np.ndarray
    states: tuple[str, ...]
    state_units: tuple[str, ...]
    inputs: tuple[str, ...]
    input_units: tuple[str, ...]
    op: OperatingPoint | None = None

    def __post_init__(self):
        # shapes and numbers agree (a 2x2 A with a 3-row B was taken; a NaN in A reached
        # numpy's eig as a LinAlgError)
        n, m = len(self.states), len(self.inputs)
        for key, value, shape in (("A", self.A, (n, n)), ("B", self.B, (n, m))):
            try:
                arr = np.asarray(value, dtype=float)
            except (TypeError, ValueError):
                raise ParameterError(key, f"must be a matrix of numbers, got "
                                          f"{value!r:.60}") from None
            if arr.shape != shape:
                raise ParameterError(key, f"must have shape {shape} ({n} states, {m} inputs), "
                                          f"got {arr.shape}")
            if not np.all(np.isfinite(arr)):
                raise ParameterError(key, "must be finite")
        if len(self.state_units) != n or len(self.input_units) != m:
            raise ParameterError("state_units", f"need one unit per state ({n}) and input "
                                                f"({m}), got {len(self.state_units)} and "
                                                f"{len(self.input_units)}")

    def index(self, name: str) -> int:
        """The position of the state ``name`` in :attr:`states`."""
        try:
            return self.states.index(name)
        except ValueError:
            raise ParameterError("state", f"{name!r} is not a state; states: "
                                 + ", ".join(self.states)) from None

    def select(self, states: tuple[str, ...] | list[str]) -> LinearModel:
        """The model restricted to ``states`` (rows and columns; inputs kept)."""
        idx = [self.index(s) for s in states]
        return LinearModel(self.A[np.ix_(idx, idx)], self.B[idx, :], tuple(states),
                           tuple(self.state_units[i] for i in idx), self.inputs,
                           self.input_units, self.op)

    def without_altitude(self) -> LinearModel:
        """The paper's 8-state form (altitude dropped, as in the paper's appendix)."""
        return self.select([s for s in self.states if s != "h"])

    @property
    def eigenvalues(self) -> np.ndarray:
        return _sorted_eigs(np.linalg.eigvals(self.A))

    def modes(self) -> list[ModeInfo]:
        """Modal table: one row per real eigenvalue or complex pair, slowest first. Those zero
        within round-off (below :data:`ZERO_RELATIVE` of the largest rigid-body eigenvalue: a
        multiple zero, the altitude's integrator with the modes it couples to, comes out of
        the eigensolver split into tiny roots whose damping means nothing; or a physical root
        too slow to be told from them) are flagged, with NaN frequency and damping (the JSON
        said 4e-7 Hz, damping 1.0, where the table said n/a); the eigenvalue itself is kept."""
        w, vr = np.linalg.eig(self.A)
        try:
            vl = np.linalg.inv(vr)  # rows: left eigenvectors normalised so vl @ vr = I
        except np.linalg.LinAlgError:
            # a defective A (a double root with one eigenvector: a damping of 1e300 gave one)
            # has no basis of eigenvectors: the left ones from the eigensolver instead (each
            # row's scale cancels in the normalised participation below)
            from scipy.linalg import eig

            w, vl, vr = eig(self.A, left=True, right=True)
            vl = vl.conj().T
        rows = []
        for k in np.argsort(np.abs(w)):
            lam = w[k]
            if lam.imag < -1e-12:
                continue
            part = np.abs(vr[:, k] * vl[k, :])
            part = part / part.sum() if part.sum() > 0 else part
            rows.append((complex(lam), self.states[int(np.argmax(part))], part))
        rigid = max((abs(lam) for lam, dom, _ in rows if not dom.startswith("xi")), default=0.0)
        out = []
        nan = float("nan")
        for lam, dom, part in rows:
            mag = abs(lam)
            zero = mag < ZERO_RELATIVE * rigid
            out.append(ModeInfo(
                eigenvalue=lam, frequency_hz=nan if zero else mag / (2 * math.pi),
                damped_frequency_hz=nan if zero else abs(lam.imag) / (2 * math.pi),
                damping_ratio=float(-lam.real / mag) if mag > 0 and not zero else nan,
                dominant_state=dom,
                participation={s: float(p) for s, p in zip(self.states, part, strict=True)},
                zero_within_round_off=bool(zero)))
        return out

    def subsystems(self) -> dict[str, Any]:
        """The paper's Section IV-A blocks: rigid, actuator, flexible (and each mode alone)."""
        n = sum(1 for s in self.states if s.startswith("xi") and not s.endswith("_dot"))
        xi = [f"xi{i + 1}" for i in range(n)]
        dxi = [f"xi{i + 1}_dot" for i in range(n)]

        def block(name, states):
            idx = [self.index(s) for s in states]
            return Subsystem(name, tuple(states), self.A[np.ix_(idx, idx)].copy())

        return {"rigid": block("rigid", list(RIGID_STATES)),
                "actuator": block("actuator", ["delta_e", "delta_e_dot"]),
                "flexible": block("flexible", xi + dxi),
                "flexible_modes": [block(f"mode{i + 1}", [xi[i], dxi[i]]) for i in range(n)]}

    def to_statespace(self):
        """The model as a ``control.StateSpace`` with named states and inputs (C = I, D = 0)."""
        import control

        n, m = self.B.shape
        return control.ss(self.A, self.B, np.eye(n), np.zeros((n, m)), states=list(self.states),
                          inputs=list(self.inputs), outputs=list(self.states))

    def to_dict(self) -> dict[str, Any]:
        subs = self.subsystems()
        return {
            "states": list(self.states), "state_units": list(self.state_units),
            "inputs": list(self.inputs), "input_units": list(self.input_units),
            "A": self.A.tolist(), "B": self.B.tolist(),
            "eigenvalues": [[float(e.real), float(e.imag)] for e in self.eigenvalues],
            "eigenvalue_units": EIGENVALUE_UNITS,
            "modes": [m.to_dict() for m in self.modes()],
            "subsystems": {"rigid": subs["rigid"].to_dict(),
                           "actuator": subs["actuator"].to_dict(),
                           "flexible": subs["flexible"].to_dict(),
                           "flexible_modes": [b.to_dict() for b in subs["flexible_modes"]]},
        }


def jacobians(vehicle, x, u) -> tuple[np.ndarray, np.ndarray]:
    """Central-difference ``(df/dx, df/du)`` of the compiled right-hand side; one-sided
    (second order) for the altitude within a step of the atmosphere table's ends, where the
    table is clamped (at its lowest altitude every entry of A's h column had been halved)."""
    from l1hsv.vehicle.atmosphere import H_MAX_M, H_MIN_M

    P, atm = vehicle.packed
    x = np.array(x, dtype=float)
    u = np.array(u, dtype=float)
    n = x.size
    fp = np.empty(n)
    fm = np.empty(n)
    f0 = np.empty(n)

    def columns(v, typical, call, bounds=()):
        out = np.empty((n, v.size))
        for j in range(v.size):
            hstep = _STEP * max(abs(v[j]), typical[j])
            lo, hi = bounds[j] if j < len(bounds) else (-math.inf, math.inf)
            if v[j] - hstep < lo or v[j] + hstep > hi:     # f'(v) = (-3 f0 + 4 f1 - f2)/(2 d)
                d = hstep if v[j] - hstep < lo else -hstep
                v1, v2 = v.copy(), v.copy()
                v1[j] += d
                v2[j] += 2 * d
                call(v, f0)
                call(v1, fp)
                call(v2, fm)
                out[:, j] = (-3.0 * f0 + 4.0 * fp - fm) / (2 * d)
                continue
            vp, vm = v.copy(), v.copy()
            vp[j] += hstep
            vm[j] -= hstep
            call(vp, fp)
            call(vm, fm)
            out[:, j] = (fp - fm) / (vp[j] - vm[j])
        return out

    A = columns(x, _typical_state(vehicle.n_modes),
                lambda xv, f: kernel.vehicle_rhs(xv, u, P, atm, f), bounds=[(H_MIN_M, H_MAX_M)])
    B = columns(u, _TYPICAL_INPUT, lambda uv, f: kernel.vehicle_rhs(x, uv, P, atm, f))
    return A, B


def linearize(op: OperatingPoint) -> LinearModel:
    """Linearise the vehicle of ``op`` about its state and input."""
    if not isinstance(op, OperatingPoint):
        raise ParameterError("op", f"must be an OperatingPoint (from trim), got "
                                   f"{type(op).__name__}")
    v = op.vehicle
    A, B = jacobians(v, op.x, op.u)
    return LinearModel(A, B, v.state_names, v.state_units, INPUT_NAMES, INPUT_UNITS, op)
