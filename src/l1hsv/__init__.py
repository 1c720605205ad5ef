"""l1hsv: a flexible air-breathing hypersonic vehicle model with L1 adaptive control.

The public API is this flat namespace, imported lazily (PEP 562) so that ``import l1hsv`` and
the command line stay fast::

    import l1hsv
    op = l1hsv.trim(l1hsv.Vehicle.paper(n_modes=2), speed_m_s=2450.0, altitude_ft=86000)
    lin = l1hsv.linearize(op)
    result = l1hsv.simulate(scenario=l1hsv.load_scenario("speed-step"),
                            autopilot=l1hsv.load_autopilot("mrac"))

Subpackages
-----------
``l1hsv.vehicle``   the plant: parameters, mode shapes, atmosphere, aerodynamics, equations of
                    motion, trim, linearisation, calibration.
``l1hsv.l1``        a generic L1 adaptive control library (no dependency on the vehicle).
``l1hsv.autopilot`` the paper's cascaded autopilot as a compiled part: configuration, loop
                    gains, the laws (L1, MRAC, baseline) and its kernel (``docs/autopilot.md``).
``l1hsv.sim``       the engine (plant + controller + integrator) and ``simulate()``
                    (``docs/simulation.md``).
``l1hsv.studies``   robustness campaigns (Monte Carlo, time-delay margin) and their report
                    (``docs/campaigns.md``).
``l1hsv.scenarios``, ``l1hsv.metrics``, ``l1hsv.plots``, ``l1hsv.report``
                    around a simulation result: manoeuvres, step metrics, figures, report and
                    files (``docs/scenarios.md``).
``l1hsv.cli``       the command line (the only package that imports argparse).
"""

from __future__ import annotations

import importlib

from l1hsv.errors import (
    AtmosphereRangeError,
    CalibrationError,
    DesignError,
    L1HSVError,
    ParameterError,
    TrimError,
)

__version__ = "0.1.0"

#: public name -> module that defines it (imported on first access)
_LAZY = {
    "Vehicle": "l1hsv.vehicle.model",
    "VehicleParams": "l1hsv.vehicle.params",
    "Atmosphere": "l1hsv.vehicle.atmosphere",
    "US76": "l1hsv.vehicle.atmosphere",
    "Frozen": "l1hsv.vehicle.atmosphere",
    "trim": "l1hsv.vehicle.trim",
    "OperatingPoint": "l1hsv.vehicle.trim",
    "linearize": "l1hsv.vehicle.linearize",
    "LinearModel": "l1hsv.vehicle.linearize",
    "load_autopilot": "l1hsv.autopilot.config",
    "AutopilotConfig": "l1hsv.autopilot.config",
    "simulate": "l1hsv.sim.simulate",
    "SimResult": "l1hsv.sim.simulate",
    "Log": "l1hsv.sim.simulate",
    "Status": "l1hsv.sim.simulate",
    "Cause": "l1hsv.sim.simulate",
    "simulate_many": "l1hsv.sim.ensemble",
    "simulate_iter": "l1hsv.sim.ensemble",
    "Case": "l1hsv.sim.ensemble",
    "load_scenario": "l1hsv.scenarios",
    "Scenario": "l1hsv.scenarios",
    "BUILTIN": "l1hsv.scenarios",
    "scenario_metrics": "l1hsv.metrics",
    "L1Design": "l1hsv.l1.design",
    "design_check": "l1hsv.l1.analysis",
    "analyze": "l1hsv.sim.analysis",
}

__all__ = [
    "AtmosphereRangeError",
    "CalibrationError",
    "DesignError",
    "L1HSVError",
    "ParameterError",
    "TrimError",
    "__version__",
    *_LAZY,
]


#: the subpackages and modules ``l1hsv.<name>`` reaches without an import of its own
_SUBMODULES = ("vehicle", "l1", "autopilot", "sim", "scenarios", "metrics", "plots", "report",
               "studies", "units")


def __getattr__(name: str):
    if name in _SUBMODULES:
        return importlib.import_module(f"l1hsv.{name}")    # sets the attribute itself
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'l1hsv' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted([*__all__, *_SUBMODULES])
