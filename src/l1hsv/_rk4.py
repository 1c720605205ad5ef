"""The classical fourth-order Runge-Kutta step's two pieces, shared by every integrator off the
hot path (the vehicle's open-loop runs, the L1 library's simulator and step function). The
compiled closed loop (:mod:`l1hsv.sim.engine`) keeps its own specialised, allocation-free step.

A step from ``x`` with slopes ``k1..k4``: stages ``x + (h/2) k1``, ``x + (h/2) k2``,
``x + h k3`` (:func:`stage`), then ``x + (h/6)(k1 + 2 k2 + 2 k3 + k4)`` (:func:`combine`).
"""

from __future__ import annotations

from l1hsv._numba import njit


@njit(inline="always")
def stage(x, k, c):
    """``x + c k``: the state at which a stage's slope is evaluated."""
    return x + c * k


@njit(inline="always")
def combine(x, k1, k2, k3, k4, h):
    """``x + (h/6)(k1 + 2 k2 + 2 k3 + k4)``: the step's result."""
    return x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
