"""From the L1 designs and the trim linearisation to the gains of the cascaded autopilot.

Each loop ``i`` sees a known linear model of its own state ``x_i`` (deviation from trim) taken
from the linearisation ``A, B`` at the starting trim point, with the inner loop assumed to
follow its command:

=========  =====================  ==========================  =========================  ======
loop       state x                known model                 physical command           input
=========  =====================  ==========================  =========================  ======
pitch      [theta - theta*, q]    [[0, 1], [A_qth, A_qq]] x   delta_e_cmd                [0, A_qde]
gamma      gamma - gamma*         A_gg x                      theta_cmd                  A_gth
velocity   V - V*                 A_VV x                      T                          B_VT
altitude   h - h*                 A_hh x (= 0)                gamma_cmd                  A_hg
=========  =====================  ==========================  =========================  ======

Outer loops work on ``x = s_x (deviation)`` with a unit factor ``s_x`` from the configuration
(the altitude loop in km: see docs/autopilot.md); the known model then has input gain
``s_x b_p``. The physical command is ``u* + k_x^T x + s u_L1``. With
``nominal_feedback = "linear-model"`` the static gain ``k_x = (A_m - a_p) / b_p`` puts the known
dynamics at the design's A_m (paper eq. (3) assumes it is there; docs/paper-notes.md
section 5); with ``"none"`` it is zero. With
``scaling = "match-b"`` the scale ``s = b_L1 / b_p`` makes the loop's input gain omega nominally
1; with ``"unit"``, ``s = 1`` (the L1 signal is the command in SI). What the model leaves out
(cross-couplings, the flexible mode, the servo, nonlinearity, the other loops) is the
uncertainty the adaptive laws estimate.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from l1hsv.autopilot.config import AutopilotConfig
from l1hsv.errors import DesignError, ParameterError
from l1hsv.vehicle.linearize import LinearModel, linearize
from l1hsv.vehicle.trim import OperatingPoint


@dataclass(frozen=True)
class LoopGains:
    """Known model, nominal feedback and scaling of one loop."""

    name: str
    states: tuple[str, ...]
    command: str
    a_plant: np.ndarray
    b_plant: np.ndarray
    k_x: np.ndarray
    scale: float
    state_unit: float = 1.0

    def to_dict(self) -> dict[str, Any]:
        return {"states": list(self.states), "command": self.command,
                "a_plant": np.atleast_1d(self.a_plant).tolist(),
                "b_plant": np.atleast_1d(self.b_plant).tolist(),
                "k_x": self.k_x.tolist(), "scale": self.scale, "state_unit": self.state_unit}


@dataclass(frozen=True)
class AutopilotGains:
    """All loops' gains plus the servo's, about the operating point ``op``."""

    op: OperatingPoint
    loops: dict[str, LoopGains]
    servo_J: float

    def to_dict(self) -> dict[str, Any]:
        return {"loops": {k: v.to_dict() for k, v in self.loops.items()},
                "servo_inertia_kgm2": self.servo_J}


def _scalar_loop(name, design, a_p, b_p, states, command, cfg):
    """Scalar loop in the L1 state x = s_x (deviation): x' = a_p x + s_x b_p u_phys."""
    if b_p == 0.0:
        raise DesignError(f"{name}.b_plant", "the linear model gives no control authority")
    sx = cfg.state_units[name]
    bs = sx * b_p
    am, b = float(design.Am[0, 0]), float(design.b[0])
    k_x = (am - a_p) / bs if cfg.nominal_feedback == "linear-model" else 0.0
    scale = b / bs if cfg.scaling == "match-b" else 1.0
    return LoopGains(name, states, command, np.array([[a_p]]), np.array([b_p]),
                     np.array([k_x]), float(scale), float(sx))


def synthesize(config: AutopilotConfig, op: OperatingPoint,
               lm: LinearModel | None = None) -> AutopilotGains:
    """Loop gains from the linearisation about ``op`` (computed if ``lm`` is not given). A trim
    outside the autopilot's own limits (its thrust beyond [thrust_min_N, thrust_max_N], its
    elevator beyond delta_e_max) is refused, naming the limit: the loops would start
    saturated (a 5000 N limit against 11,200 N at trim was flown with the speed falling
    170 m/s, and analyze showed the pinned speed loop with infinite margins)."""
    import math

    from l1hsv.vehicle.kernel import DE

    thrust, de = float(op.u[0]), float(op.x[DE])       # u = [T, M_a]
    if not config.thrust_min_N <= thrust <= config.thrust_max_N:
        key = "thrust_max_N" if thrust > config.thrust_max_N else "thrust_min_N"
        raise ParameterError(f"limits.{key}", f"the trim needs T = {thrust:.5g} N, outside the "
                             f"autopilot's [{config.thrust_min_N:g}, {config.thrust_max_N:g}] N: "
                             f"the speed loop would start saturated")
    if not abs(de) <= config.delta_e_max_rad:
        raise ParameterError("limits.delta_e_max_deg", f"the trim needs delta_e = "
                             f"{math.degrees(de):.4g} deg, beyond the autopilot's "
                             f"+-{math.degrees(config.delta_e_max_rad):g} deg: the pitch loop "
                             f"would start saturated")
    lm = lm or linearize(op)
    A, B = lm.A, lm.B
    ix = lm.index
    d = config.designs
    # pitch: [theta, q] with theta' = q, q' = A_qth theta + A_qq q + A_qde delta_e
    am = d["pitch"].Am
    if not np.allclose(am[0], [0.0, 1.0]) or d["pitch"].b[0] != 0.0:
        raise DesignError("designs.pitch", "needs the form A_m = [0 1; a b], b = [0; b2] "
                          "(theta' = q)")
    a_p = np.array([[0.0, 1.0], [A[ix("q"), ix("theta")], A[ix("q"), ix("q")]]])
    b_p = np.array([0.0, A[ix("q"), ix("delta_e")]])
    if b_p[1] == 0.0:
        raise DesignError("pitch.b_plant", "the linear model gives no elevator authority")
    if config.nominal_feedback == "linear-model":
        k_p = (am[1] - a_p[1]) / b_p[1]
    else:
        k_p = np.zeros(2)
    s_p = d["pitch"].b[1] / b_p[1] if config.scaling == "match-b" else 1.0
    loops = {"pitch": LoopGains("pitch", ("theta", "q"), "delta_e_cmd", a_p, b_p,
                                np.asarray(k_p, dtype=float), float(s_p))}
    loops["gamma"] = _scalar_loop("gamma", d["gamma"], A[ix("gamma"), ix("gamma")],
                                  A[ix("gamma"), ix("theta")], ("gamma",), "theta_cmd", config)
    loops["velocity"] = _scalar_loop("velocity", d["velocity"], A[ix("V"), ix("V")],
                                     B[ix("V"), 0], ("V",), "T", config)
    loops["altitude"] = _scalar_loop("altitude", d["altitude"], A[ix("h"), ix("h")],
                                     A[ix("h"), ix("gamma")], ("h",), "gamma_cmd", config)
    b_act = B[ix("delta_e_dot"), 1]
    if not b_act > 0:
        raise DesignError("servo", f"B[delta_e_dot, M_a] = {b_act} must be positive")
    return AutopilotGains(op=op, loops=loops, servo_J=float(1.0 / b_act))
