"""The plant: parameters, mode shapes, atmosphere, aerodynamics, equations of motion, trim,
linearisation and calibration (``docs/model.md``). Knows nothing of control."""
