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


def test_implausible_inertia_is_stated_where_it_is_used():
    p = paper_params()
    k = math.sqrt(p.I0 / p.m0)            # radius of gyration of the mid-fuselage
    assert 16.0 < k < 18.0                # "17 m" in its provenance and docs/calibration.md
    assert "radius of gyration 17 m" in p.provenance["I0"]
    assert "near its bound" in p.provenance["mt"] and p.mt > 90.0
