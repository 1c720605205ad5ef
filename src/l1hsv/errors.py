"""Typed exceptions of l1hsv.

Every error raised for bad user input derives from :class:`L1HSVError` and from the
matching builtin (``ValueError`` or ``RuntimeError``), so callers can catch either.
Messages name the offending field or value and what is allowed. They pickle (so that they
cross process boundaries, e.g. from a pool of runs) with their fields.
"""

from __future__ import annotations


class L1HSVError(Exception):
    """Base class of every error l1hsv raises on purpose."""


class ParameterError(L1HSVError, ValueError):
    """A parameter is missing, non-finite, of the wrong sign or shape, or unknown."""

    def __init__(self, field: str, message: str):
        self.field = field
        self.message = message
        super().__init__(f"{field}: {message}")

    def __reduce__(self):
        return type(self), (self.field, self.message), self.__dict__


class AtmosphereRangeError(ParameterError):
    """An altitude lies outside the tabulated atmosphere."""


class TrimError(L1HSVError, RuntimeError):
    """Trim did not converge, or converged outside the aerodynamic model's validity range.

    ``diagnostics`` holds the solver's last iterate, residuals and message.
    """

    def __init__(self, message: str, diagnostics: dict | None = None):
        self.diagnostics = diagnostics or {}
        super().__init__(message)

    def __reduce__(self):
        return type(self), (self.args[0], self.diagnostics), self.__dict__


class DesignError(ParameterError):
    """An L1 design is invalid (A_m not Hurwitz, mixed-sign bounds, D(s) not strictly proper...)."""


class CalibrationError(L1HSVError, RuntimeError):
    """The calibration fit failed."""
