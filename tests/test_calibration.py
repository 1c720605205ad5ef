"""The shipped fitted parameters are the calibration's result, and plausible."""

import math

import pytest

from l1hsv.vehicle.calibrate import FREE, calibrate, evaluate
from l1hsv.vehicle.params import paper_params


def test_shipped_values_are_a_converged_fit():
    shipped = paper_params()
    cost0 = 0.5 * sum(t.residual**2 for t in evaluate(shipped)[0])
    result = calibrate(shipped, max_nfev=200)
    # re-running the fit from the shipped values does not improve it materially ...
    assert result.cost >= cost0 * (1 - 1e-4)
    # ... and does not move the parameters that the targets determine
    for name in FREE:
        assert getattr(result.params, name) == pytest.approx(getattr(shipped, name), rel=0.02,
                                                             abs=1e-6), name
    for name in FREE:
        assert shipped.provenance[name].startswith("fitted")


def test_fitted_values_are_physically_plausible():
    p = paper_params()
    assert p.I0 > 0 and p.It > 0 and p.EI > 0 and p.damping > 0
    assert p.mt <= 0.025 * p.mass          # a small elevator
    assert p.CD0 > 0 and p.CD_alpha2 >= 0 and p.CD_delta2 >= 0
    assert p.CL_alpha > 0                  # lift grows with angle of attack
    assert p.CM_alpha > 0                  # statically unstable, as the paper's +6.79 root says
    assert math.isfinite(p.CM_delta) and p.CM_delta < 0
