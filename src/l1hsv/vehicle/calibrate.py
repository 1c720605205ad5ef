"""Calibration: fit the parameters the paper does not publish to the numbers it does publish.

Run ``l1hsv calibrate`` (``--write FILE`` to store the result in a parameter file). The fit is
a bounded nonlinear least-squares problem (``scipy.optimize.least_squares``, trust-region
reflective) in the free parameters :data:`FREE` at the paper's trim state
(2380 m/s, 85,000 ft, gamma 0, theta 1.62 deg, delta_e 11.4 deg, T = 1.12e4 N). Its targets:

* equilibrium at that state (V', gamma', theta'' = 0; the beam's static deflection follows from EI
  and is fitted to the published xi = 0.04 m);
* the entries of the appendix's ``A`` (rows V, gamma, q, delta_e_dot, xi_dot) and ``B`` (the
  delta_e_dot and xi_dot rows of M_a), each relative to its own size with a floor of 1 % of its
  row's largest entry, since they are printed to four decimals;
* the rigid-body block's eigenvalues of Section IV-A (the short-period pair and the slow pair).

Published numbers the fit cannot meet together (docs/paper-notes.md section 4) are reported with
their residuals, not forced: the text's flexible mode (1.9 Hz, zeta 0.013) against the appendix's
(2.45 Hz, zeta 0.0098), ``B[V, T] = 0.0001`` against ``1/m = 2.2e-4`` (4400 kg given + m_t), and
the stated EI = 1.9e6 N m^2 against the published trim deflection (it gives xi = 0.52 m; see
docs/calibration.md).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from l1hsv.errors import CalibrationError
from l1hsv.units import FT
from l1hsv.vehicle import kernel
from l1hsv.vehicle.linearize import jacobians
from l1hsv.vehicle.model import Vehicle
from l1hsv.vehicle.params import VehicleParams, paper_params
from l1hsv.vehicle.reference import (
    A_PAPER,
    ACTUATOR_EIGS_PAPER,
    B_PAPER,
    FLEX_DAMPING_PAPER,
    FLEX_FREQ_HZ_PAPER,
    PAPER_ALTITUDE_FT,
    PAPER_SPEED_M_S,
    RIGID_EIGS_PAPER,
    TRIM_PAPER,
    flex_block_paper,
)

#: Free parameters: name -> (lower bound, upper bound, log-scaled?)
FREE: dict[str, tuple[float, float, bool]] = {
    "I0": (1e3, 1e6, True),
    "mt": (1.0, 100.0, True),
    "It": (0.1, 200.0, True),
    "EI": (1e6, 1e9, True),
    "damping": (1e-3, 1e4, True),
    "CL0": (-1.0, 1.0, False),
    "CL_alpha": (-20.0, 20.0, False),
    "CL_delta": (-20.0, 20.0, False),
    "CD0": (0.0, 1.0, False),
    "CD_alpha2": (0.0, 100.0, False),
    "CD_delta2": (0.0, 100.0, False),
    "CM0": (-1.0, 1.0, False),
    "CM_alpha": (-20.0, 20.0, False),
    "CM_delta": (-20.0, 20.0, False),
}

#: What a fitted value's provenance must add (its plausibility)
NOTES = {
    "I0": "; large (radius of gyration 17 m for the 2800 kg mid-fuselage): the published trim "
          "deflection and flexible frequency need it together in the free-free mechanics "
          "(docs/calibration.md, item 3)",
    "mt": "; near its bound of 100 kg (2.2 % of the vehicle's mass), the 'small elevator' the "
          "paper assumes",
}

#: rows and columns of the appendix A used as targets (indices in PAPER_STATES)
_A_ROWS = (0, 1, 3, 5, 7)
_A_COLS = (0, 1, 2, 4, 6, 7)
_A_FLOOR = 0.01
_EQ_WEIGHT = 1e3
_EIG_WEIGHT = 1.0
#: weight of the numbers the paper states in its text (trim, subsystem eigenvalues, B[de_dot,M_a])
_PRIMARY_WEIGHT = 10.0
#: slow-pair targets are absolute (rad/s): printed to 4 decimals of 1e-3 magnitude
_SLOW_SCALE = 1e-3


def _paper_state(vehicle: Vehicle, xi: np.ndarray) -> np.ndarray:
    return vehicle.state(h=PAPER_ALTITUDE_FT * FT, V=PAPER_SPEED_M_S, gamma=0.0,
                         theta=math.radians(TRIM_PAPER["theta_deg"][0]),
                         delta_e=math.radians(TRIM_PAPER["delta_e_deg"][0]), xi=xi)


def _static_xi(p: VehicleParams, theta: float, g: float) -> np.ndarray:
    m = p.modes
    return np.linalg.solve(p.EI * m.K3, p.sigma * g * math.cos(theta) * m.b1)


def _paper_indices(vehicle: Vehicle) -> list[int]:
    names = vehicle.state_names
    return [names.index(s) for s in ("V", "gamma", "theta", "q", "delta_e", "delta_e_dot",
                                     "xi1", "xi1_dot")]


@dataclass(frozen=True)
class Target:
    name: str
    paper: float
    model: float
    scale: float
    weight: float
    source: str

    @property
    def residual(self) -> float:
        return self.weight * (self.model - self.paper) / self.scale


@dataclass
class CalibrationResult:
    params: VehicleParams
    targets: list[Target]
    report: list[dict[str, Any]] = field(default_factory=list)
    cost: float = 0.0
    nfev: int = 0
    message: str = ""

    def table(self) -> str:
        # relative error (model - paper) / paper, as docs/calibration.md gives it; "-" for a
        # target of 0 (the residual itself is the model column)
        lines = [f"{'target':28s} {'paper':>12s} {'model':>12s} {'rel.err':>9s}  source"]
        for t in self.targets + [Target(**r) for r in self.report]:
            rel = f"{(t.model - t.paper) / t.paper:9.2%}" if t.paper else f"{'-':>9s}"
            lines.append(f"{t.name:28s} {t.paper:12.5g} {t.model:12.5g} {rel}  {t.source}")
        return "\n".join(lines)


def evaluate(params: VehicleParams) -> tuple[list[Target], list[dict[str, Any]]]:
    """The fit's targets (and report-only comparisons) for ``params`` (one mode)."""
    v = Vehicle(params.with_modes(1) if params.n_modes != 1 else params)
    p = v.params
    P, atm = v.packed
    h = PAPER_ALTITUDE_FT * FT
    g = p.g0 * (p.earth_radius / (p.earth_radius + h)) ** 2
    theta = math.radians(TRIM_PAPER["theta_deg"][0])
    xi = _static_xi(p, theta, g)
    x = _paper_state(v, xi)
    u = np.array([TRIM_PAPER["thrust_N"][0], 0.0])
    dx = np.empty_like(x)
    kernel.vehicle_rhs(x, u, P, atm, dx)
    targets = [
        Target("equilibrium V' [m/s^2]", 0.0, dx[kernel.V], 1.0, _EQ_WEIGHT, "trim, Sec. IV-A"),
        Target("equilibrium V gamma' [m/s^2]", 0.0, dx[kernel.GAMMA] * x[kernel.V], 1.0,
               _EQ_WEIGHT, "trim, Sec. IV-A"),
        Target("equilibrium theta'' [rad/s^2]", 0.0, dx[kernel.Q], 1.0, _EQ_WEIGHT,
               "trim, Sec. IV-A"),
        Target("trim xi [m]", TRIM_PAPER["xi_m"][0], xi[0], TRIM_PAPER["xi_m"][0],
               _PRIMARY_WEIGHT, "trim, Sec. IV-A"),
    ]
    A, B = jacobians(v, x, u)
    idx = _paper_indices(v)
    A8 = A[np.ix_(idx, idx)]
    B8 = B[idx, :]
    names = ("V", "gamma", "theta", "q", "de", "de_dot", "xi", "xi_dot")
    for i in _A_ROWS:
        floor = _A_FLOOR * np.abs(A_PAPER[i]).max()
        for j in _A_COLS:
            tgt = A_PAPER[i, j]
            targets.append(Target(f"A[{names[i]},{names[j]}]", tgt, A8[i, j],
                                  max(abs(tgt), floor), 1.0, "appendix A"))
    targets.append(Target("B[de_dot,M_a]", B_PAPER[5, 1], B8[5, 1], B_PAPER[5, 1],
                          _PRIMARY_WEIGHT, "appendix B"))
    targets.append(Target("B[xi_dot,M_a]", B_PAPER[7, 1], B8[7, 1], 5e-5, 0.1, "appendix B"))
    rig = np.linalg.eigvals(A8[:4, :4])
    real = np.sort(rig[np.abs(rig.imag) < 1e-12].real)
    slow = rig[np.argsort(np.abs(rig))[:2]]
    slow_re, slow_im = float(np.mean(slow.real)), float(np.max(np.abs(slow.imag)))
    if real.size >= 2:
        sp_pos, sp_neg = float(real[-1]), float(real[0])
    else:  # pragma: no cover - far from the fitted region
        sp_pos, sp_neg = 0.0, 0.0
    act = math.sqrt(max(A8[5, 4], 0.0))  # actuator block [[0, 1], [A, 0]]: +-sqrt(A)
    fb = A8[6:8, 6:8]
    wn = math.sqrt(max(-fb[1, 0], 0.0))
    f_app, z_app = flex_block_paper()
    targets += [
        Target("rigid short-period +", RIGID_EIGS_PAPER[2].real, sp_pos,
               abs(RIGID_EIGS_PAPER[2].real), _PRIMARY_WEIGHT, "Sec. IV-A-1"),
        Target("rigid short-period -", RIGID_EIGS_PAPER[3].real, sp_neg,
               abs(RIGID_EIGS_PAPER[3].real), _PRIMARY_WEIGHT, "Sec. IV-A-1"),
        Target("rigid slow pair Re [1/s]", RIGID_EIGS_PAPER[0].real, slow_re, _SLOW_SCALE,
               _EIG_WEIGHT, "Sec. IV-A-1"),
        Target("rigid slow pair |Im| [rad/s]", abs(RIGID_EIGS_PAPER[0].imag), slow_im,
               _SLOW_SCALE, _EIG_WEIGHT, "Sec. IV-A-1"),
        Target("actuator block +eig [1/s]", ACTUATOR_EIGS_PAPER[0], act, ACTUATOR_EIGS_PAPER[0],
               _PRIMARY_WEIGHT, "Sec. IV-A-2"),
        Target("flex block freq [Hz]", f_app, wn / (2 * math.pi), f_app, _PRIMARY_WEIGHT,
               "appendix A xi block"),
        Target("flex block zeta", z_app, -fb[1, 1] / (2 * wn) if wn else 0.0, z_app,
               _PRIMARY_WEIGHT, "appendix A xi block"),
    ]
    report = [
        {"name": "flex block freq [Hz] (text)", "paper": FLEX_FREQ_HZ_PAPER,
         "model": wn / (2 * math.pi), "scale": 1.0, "weight": 0.0,
         "source": "Sec. IV-A-3 (report only)"},
        {"name": "flex block zeta (text)", "paper": FLEX_DAMPING_PAPER,
         "model": -fb[1, 1] / (2 * wn) if wn else float("nan"), "scale": 1.0, "weight": 0.0,
         "source": "Sec. IV-A-3 (report only)"},
        {"name": "B[V,T]", "paper": B_PAPER[0, 0], "model": B8[0, 0], "scale": 1.0,
         "weight": 0.0, "source": "appendix B (report only: 1/m = 2.2e-4)"},
        {"name": "EI [N m^2] (stated)", "paper": 1.9e6, "model": p.EI, "scale": 1.0,
         "weight": 0.0, "source": "Sec. V (report only: gives xi = 0.52 m)"},
    ]
    return targets, report


def _to_vector(p: VehicleParams) -> np.ndarray:
    return np.array([math.log(getattr(p, k)) if lg else getattr(p, k)
                     for k, (_, _, lg) in FREE.items()])


def _from_vector(base: VehicleParams, z: np.ndarray) -> VehicleParams:
    values = {k: (math.exp(zi) if lg else float(zi))
              for zi, (k, (_, _, lg)) in zip(z, FREE.items(), strict=True)}
    return base.replace(**values)


def calibrate(start: VehicleParams | None = None, max_nfev: int = 400) -> CalibrationResult:
    """Fit :data:`FREE` from ``start`` (default: the shipped parameter set)."""
    base = start or paper_params(1)
    lo = np.array([math.log(b[0]) if b[2] else b[0] for b in FREE.values()])
    hi = np.array([math.log(b[1]) if b[2] else b[1] for b in FREE.values()])
    z0 = np.clip(_to_vector(base), lo + 1e-9, hi - 1e-9)

    def fun(z):
        try:
            targets, _ = evaluate(_from_vector(base, z))
        except (ValueError, ArithmeticError):
            return np.full(len(_targets0), 1e6)
        r = np.array([t.residual for t in targets])
        return np.where(np.isfinite(r), r, 1e6)

    _targets0, _ = evaluate(base)
    sol = least_squares(fun, z0, bounds=(lo, hi), method="trf", x_scale="jac",
                        xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=max_nfev)
    if not np.all(np.isfinite(sol.fun)) or sol.status < 0:
        raise CalibrationError(f"calibration failed: {sol.message}")
    fitted = _from_vector(base, sol.x)
    prov = {k: "fitted: `l1hsv calibrate` to the paper's trim, appendix A/B and Sec. IV-A "
               "eigenvalues (docs/calibration.md)" + NOTES.get(k, "") for k in FREE}
    fitted = fitted.replace(provenance=prov)
    targets, report = evaluate(fitted)
    return CalibrationResult(fitted, targets, report, float(sol.cost), int(sol.nfev),
                             str(sol.message))


def write_params(params: VehicleParams, path) -> Path:
    """Write ``params`` to the parameter TOML file ``path`` (atomically), in the layout of the
    shipped file (whose ``[meta]`` description it keeps). Never into the installed package
    unless that is the path given: a source checkout updates its
    ``src/l1hsv/vehicle/data/paper.toml`` by naming it."""
    path = Path(path)
    shipped = resources.files("l1hsv.vehicle").joinpath("data/paper.toml")
    original = tomllib.loads(shipped.read_text())
    lines = ["# The paper's vehicle. Each entry: value (SI, rad), unit, provenance.",
             "# \"fitted\" entries are written by `l1hsv calibrate --write FILE`; see "
             "docs/calibration.md.", "[meta]",
             f"description = {_toml_str(original.get('meta', {}).get('description', ''))}", ""]
    for row in params.table():
        name = row["name"]
        value = row["value"]
        value_s = str(int(value)) if name == "n_modes" else repr(float(value))
        lines += [f"[{name}]", f"value = {value_s}", f"unit = {_toml_str(row['unit'])}",
                  f"provenance = {_toml_str(row['provenance'])}", ""]
    text = "\n".join(lines)
    from l1hsv._io import atomic_write_file

    # atomic: never a half-written parameter file; a path under a file or a folder of that
    # name said so ("cannot write 'x.py/p.toml': File exists" before)
    return atomic_write_file(path, lambda t: Path(t).write_text(text))


def _toml_str(s: str) -> str:
    return '"' + str(s).replace("\\", "\\\\").replace('"', '\\"') + '"'
