"""Generic L1 adaptive control library (imports nothing from ``l1hsv.vehicle``).

Friendly layer: :class:`L1Design` (frozen, validated design), :class:`TransferFilter` (D(s)),
:class:`PiecewiseConstantLaw`, :func:`simulate`, and the design checks of
:mod:`l1hsv.l1.analysis`. Compiled kernels (plain functions on arrays) live in
:mod:`l1hsv.l1.core`, :mod:`l1hsv.l1.projection` and :mod:`l1hsv.l1.piecewise`.
"""

from l1hsv.l1.analysis import (
    DelayMargin,
    DesignCheck,
    L1NormResult,
    PerformanceBounds,
    StabilityCondition,
    delay_margin_tf,
    design_check,
    l1_norm,
    loop_transfer,
    omega_conditions,
    performance_bounds,
    r0_linf,
    stability_condition,
    time_delay_margin,
)
from l1hsv.l1.core import l1_clip, l1_control, l1_deriv, l1_deriv_into, l1_step
from l1hsv.l1.design import L1Design
from l1hsv.l1.filters import TransferFilter
from l1hsv.l1.piecewise import PiecewiseConstantLaw, pc_deriv_into, pc_sample, zoh_matrices
from l1hsv.l1.sim import SimResult, simulate, simulate_reference_system

__all__ = [
    "DelayMargin",
    "DesignCheck",
    "L1Design",
    "L1NormResult",
    "PerformanceBounds",
    "PiecewiseConstantLaw",
    "SimResult",
    "StabilityCondition",
    "TransferFilter",
    "delay_margin_tf",
    "design_check",
    "l1_clip",
    "l1_control",
    "l1_deriv",
    "l1_deriv_into",
    "l1_norm",
    "l1_step",
    "loop_transfer",
    "omega_conditions",
    "pc_deriv_into",
    "pc_sample",
    "performance_bounds",
    "r0_linf",
    "simulate",
    "simulate_reference_system",
    "stability_condition",
    "time_delay_margin",
    "zoh_matrices",
]
