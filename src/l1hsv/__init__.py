"""l1hsv: a flexible air-breathing hypersonic vehicle model with L1 adaptive control.

Subpackages
-----------
``l1hsv.vehicle``  the plant: parameters, mode shapes, atmosphere, aerodynamics, equations of
                   motion, trim, linearisation, calibration.
``l1hsv.l1``       a generic L1 adaptive control library (no dependency on the vehicle).
``l1hsv.autopilot`` the paper's cascaded autopilot: configuration, loop gains from the trim
                   linearisation, the four L1 designs (``docs/autopilot.md``).
``l1hsv.sim``      the compiled closed loop and ``simulate()`` (``docs/simulation.md``).
``l1hsv.scenarios``, ``l1hsv.metrics``, ``l1hsv.plots``, ``l1hsv.report``
                   around a simulation result: manoeuvres, step metrics, figures, report and
                   files (``docs/scenarios.md``).
"""

from l1hsv.errors import (
    AtmosphereRangeError,
    CalibrationError,
    DesignError,
    L1HSVError,
    ParameterError,
    TrimError,
    WorkerError,
)

__version__ = "0.1.0"

__all__ = [
    "AtmosphereRangeError",
    "CalibrationError",
    "DesignError",
    "L1HSVError",
    "ParameterError",
    "TrimError",
    "WorkerError",
    "__version__",
]
