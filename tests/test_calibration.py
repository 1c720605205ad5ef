"""The shipped fitted parameters are the calibration's result, and plausible."""

import math

from l1hsv.vehicle.calibrate import FREE, calibrate, evaluate
from l1hsv.vehicle.params import paper_params


def test_shipped_values_are_a_converged_fit():
    shipped = paper_params()
    cost0 = 0.5 * sum(t.residual**2 for t in evaluate(shipped)[0])
    result = calibrate(shipped, max_nfev=200)
    # re-running the fit from the shipped values does not improve it materially ...
    # (where the refit stops along the fit's flat directions depends on the machine's floating
    # point: with numpy 2.4.6 and scipy 1.17.1 it lowered the cost by 5.7e-5 of it on an Intel
    # CPU with AVX-512 and by 1.0e-4 on an AMD EPYC (Zen 2), each stopped by xtol, each moving
    # no determined parameter by 1 %; the bound, 1e-3, is ten times the larger: a fit that much
    # lower would be a different fit, not the same one read on another machine)
    assert result.cost >= cost0 * (1 - 1e-3)
    # ... and does not move the parameters that the targets determine: each by less than 2 %,
    # CL0 (an offset near zero) by less than 2 % of the lift coefficient it is part of at the
    # trim point. Measured: the refit moves CL0 by 1.8 % of itself on the Intel machine and
    # 7.9 % on the AMD one (6e-5 and 2.7e-4: 0.11 % and 0.5 % of the trim lift coefficient),
    # the others by at most 0.87 % (CD_alpha2) and 0.57 % (CM_alpha): the targets barely see
    # CL0 alone.
    from l1hsv import Vehicle, trim

    alpha = trim(Vehicle(shipped)).alpha
    scale = {"CL0": abs(shipped.CL0 + shipped.CL_alpha * alpha)}
    for name in FREE:
        new, old = getattr(result.params, name), getattr(shipped, name)
        assert abs(new - old) <= max(0.02 * scale.get(name, abs(old)), 1e-6), (name, new, old)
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


def test_calibrate_json_gives_the_fitted_parameters_with_their_units(capsys):
    import json

    from l1hsv.cli import main
    from l1hsv.vehicle.calibrate import FREE

    assert main(["calibrate", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert set(d["fitted"]) == set(FREE) == set(d["fitted_units"])
    assert d["fitted_units"]["EI"] == "N m^2" and d["fitted_units"]["I0"] == "kg m^2"
