"""Trim at the paper's point (its published numbers) and at the manoeuvres' start points."""

import math
import re

import numpy as np
import pytest

from l1hsv.errors import AtmosphereRangeError, ParameterError, TrimError
from l1hsv.units import FT
from l1hsv.vehicle.model import Vehicle
from l1hsv.vehicle.trim import trim


def test_paper_trim_point():
    op = trim()
    d = op.to_dict()
    assert d["theta_deg"] == pytest.approx(1.62, abs=0.05)
    assert d["delta_e_deg"] == pytest.approx(11.4, abs=0.3)
    assert d["xi_m"][0] == pytest.approx(0.04, abs=0.01)
    assert d["thrust_N"] == pytest.approx(1.12e4, rel=0.05)
    assert d["residual_norm"] < 1e-9
    assert op.solver_result.success


@pytest.mark.parametrize("speed,alt_ft", [(2400.0, 85000.0), (2500.0, 85000.0),
                                          (2380.0, 88000.0), (2400.0, 88000.0)])
def test_manoeuvre_start_points_trim(speed, alt_ft):
    op = trim(speed_m_s=speed, altitude_ft=alt_ft)
    assert op.residual_norm < 1e-9
    assert 0.0 < op.to_dict()["thrust_N"] < 3e4


def test_climb_trim_and_more_modes():
    op = trim(gamma_rad=math.radians(3.0))
    base = trim()
    assert op.u[0] > base.u[0]     # climbing needs more thrust
    op3 = trim(Vehicle.paper(3))
    assert op3.xi.size == 3
    assert op3.to_dict()["theta_deg"] == pytest.approx(base.to_dict()["theta_deg"], abs=0.05)


def test_trim_outside_aero_range_raises_with_diagnostics():
    with pytest.raises(TrimError, match=r"Mach 3\.01, outside") as exc:
        trim(speed_m_s=900.0)
    assert "residuals" in exc.value.diagnostics
    # the speeds that are allowed at this altitude, in both units (a file may give either)
    lo, hi = exc.value.diagnostics["speed_range_m_s"]
    a = Vehicle.paper().air_data(85000 * FT).speed_of_sound_m_s
    assert (lo, hi) == pytest.approx((6 * a, 10 * a))
    # shown rounded inwards to 0.1: the bounds shown trim (2990 m/s was shown as the upper
    # bound of the range it was refused from, 2989.96 m/s)
    shown = re.search(r"must be in \[([0-9.]+), ([0-9.]+)\] m/s \(\[([0-9.]+), ([0-9.]+)\] "
                      r"ft/s\)", str(exc.value))
    s_lo, s_hi, f_lo, f_hi = (float(v) for v in shown.groups())
    assert lo <= s_lo < lo + 0.1 and hi - 0.1 < s_hi <= hi
    assert lo / FT <= f_lo < lo / FT + 0.1 and hi / FT - 0.1 < f_hi <= hi / FT
    for speed in (s_lo, s_hi, lo * 1.001, hi * 0.999):         # inside: it trims
        trim(speed_m_s=speed)
    with pytest.raises(TrimError, match=r"Mach 10\.000[0-9]*, outside"):
        trim(speed_m_s=hi + 0.05)                   # rounds to 10 with three digits
    with pytest.raises(TrimError, match="Mach 334, outside"):
        trim(speed_m_s=1e5)
    # inside the Mach range, but the thin air needs more elevator than it has (50 deg)
    with pytest.raises(TrimError, match=r"delta_e range .*delta_e = 49\.99") as exc:
        trim(speed_m_s=1900.0, altitude_ft=115000)
    assert exc.value.diagnostics["delta_e_rad"] > 0.5


@pytest.mark.parametrize("kw,field", [({"speed_m_s": -1.0}, "speed"),
                                      ({"altitude_ft": 400000.0}, "altitude_ft"),
                                      ({"altitude_m": float("nan")}, "altitude_m"),
                                      ({"gamma_rad": 2.0}, "gamma")])
def test_bad_inputs(kw, field):
    with pytest.raises((ParameterError, AtmosphereRangeError), match=field):
        trim(**kw)


def test_operating_point_is_read_only():
    op = trim()
    with pytest.raises(ValueError):
        op.x[0] = 0.0
    assert np.all(np.isfinite(op.x))


@pytest.mark.parametrize("speed, alt_ft, gamma_deg", [
    (1770.4169610561996, 55000.0, -3.0),
    (1917.951707807047, 55000.0, -10.0),
    (2684.501315866034, 74507.87428231393, -4.602731766440415)])
def test_a_point_solved_to_round_off_is_a_trim_whatever_the_solver_says(speed, alt_ft,
                                                                         gamma_deg, monkeypatch):
    """MINPACK's hybr ended these with "not making good progress" (its step tolerance finer
    than it can reach) at residual norms of 1e-14 on one machine: they were refused as not
    converged, 6 of 1500 random points in the envelope. The residual decides. Whether hybr's
    flag is down at a given point depends on the machine's floating point (on another CPU it
    converged at all three), so the flag is put down here, as hybr sets it, on the solution it
    reached."""
    from scipy.optimize import root

    import l1hsv.vehicle.trim as T

    def flag_down(fun, x0, **kw):
        sol = root(fun, x0, **kw)
        sol.success, sol.status = False, 5
        sol.message = "The iteration is not making good progress."
        return sol

    monkeypatch.setattr(T, "root", flag_down)
    op = trim(speed_m_s=speed, altitude_ft=alt_ft, gamma_rad=math.radians(gamma_deg))
    assert not op.solver_result.success            # the case: hybr's own flag is down
    assert op.residual_norm <= 1e-9


def test_a_refused_trim_says_why_on_one_line(monkeypatch):
    """The solver's message (scipy's carries a line break) is joined into the one line."""
    from scipy.optimize import OptimizeResult

    import l1hsv.vehicle.trim as T

    def failing(fun, x0, **kw):
        return OptimizeResult(x=x0, success=False, status=5, nfev=1,
                              message="The iteration is not making good progress, as measured "
                                      "by the \n  improvement from the last ten iterations.")
    monkeypatch.setattr(T, "root", failing)
    with pytest.raises(TrimError, match="did not converge") as exc:
        trim()
    assert "\n" not in str(exc.value) and "by the improvement" in str(exc.value)


@pytest.mark.parametrize("kw, field, match", [
    ({"speed_m_s": None}, "speed_m_s", "must be a number"),
    ({"gamma_rad": None}, "gamma_rad", "must be a number"),
    ({"speed_m_s": 10**400}, "speed_m_s", "401 digits"),
    ({"altitude_ft": 10**400}, "altitude_ft", "401 digits"),
    ({"altitude_m": "85000"}, "altitude_m", "must be a number"),
    ({"guess": "abc"}, "guess", "OperatingPoint"),
    ({"altitude_ft": 300000.0}, "altitude_ft", r"300000\.0 ft is outside .*265748\] ft")])
def test_bad_arguments_are_named_in_their_own_units(kw, field, match):
    with pytest.raises(ParameterError, match=match) as exc:
        trim(**kw)
    assert exc.value.field == field


def test_a_guess_of_another_mode_count_is_refused():
    with pytest.raises(ParameterError, match="2 mode") as exc:
        trim(Vehicle.paper(), guess=trim(Vehicle.paper(2)))
    assert exc.value.field == "guess"


def test_an_absurd_vehicle_is_one_trim_error_without_numpy_warnings():
    """A wing of 1e300 m^2 overflowed inside the solver: two RuntimeWarnings of numpy's
    ("overflow encountered in dot") came before the error line."""
    import warnings

    from l1hsv.vehicle.params import paper_params

    v = Vehicle(paper_params().replace(S=1e300))
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        with pytest.raises(TrimError, match="did not converge"):
            trim(v)
    assert not [w for w in seen if issubclass(w.category, RuntimeWarning)], seen
