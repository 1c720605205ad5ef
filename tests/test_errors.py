"""Typed errors cross process boundaries (pools of runs, campaign workers) with their fields."""

import pickle

import pytest

from l1hsv import errors as E


@pytest.mark.parametrize("exc", [
    E.ParameterError("dt", "must be in (0, 0.02] s, got -1"),
    E.DesignError("Am", "is not Hurwitz"),
    E.AtmosphereRangeError("altitude_m", "above 81000 m"),
    E.TrimError("trim did not converge", {"residual": [1.0, 2.0]}),
    E.CalibrationError("calibration failed"),
])
def test_errors_pickle_with_type_message_and_fields(exc):
    exc.add_note("a note")
    back = pickle.loads(pickle.dumps(exc))
    assert type(back) is type(exc) and str(back) == str(exc) and isinstance(back, E.L1HSVError)
    assert back.__notes__ == ["a note"]
    if isinstance(exc, E.ParameterError):
        assert (back.field, back.message) == (exc.field, exc.message)
    if isinstance(exc, E.TrimError):
        assert back.diagnostics == exc.diagnostics
