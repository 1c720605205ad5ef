"""The tabulated atmosphere against ambiance, gravity against US-76 and the paper."""

import numpy as np
import pytest
from ambiance import Atmosphere

from l1hsv.errors import AtmosphereRangeError
from l1hsv.vehicle.atmosphere import FT, air_data, atmosphere_table, density_and_sound_speed


def test_density_and_sound_speed_match_ambiance_between_grid_points():
    rng = np.random.default_rng(0)
    h = rng.uniform(0.0, 80000.0, 200)
    ref = Atmosphere(h)
    table = atmosphere_table()
    got = np.array([density_and_sound_speed(x, table) for x in h])
    np.testing.assert_allclose(got[:, 0], ref.density, rtol=2e-6)
    np.testing.assert_allclose(got[:, 1], ref.speed_of_sound, rtol=1e-6)


def test_paper_point_air_data():
    a = air_data(85000 * FT)
    assert a.density_kg_m3 == pytest.approx(0.034754, rel=1e-4)
    assert 2380.0 / a.speed_of_sound_m_s == pytest.approx(7.96, abs=0.01)   # "Mach 8"
    # US-76 inverse-square gravity; the paper's appendix implies 9.7297 (0.03 % apart)
    assert a.gravity_m_s2 == pytest.approx(9.72720, abs=1e-4)
    assert a.gravity_m_s2 == pytest.approx(9.7297, rel=5e-4)


@pytest.mark.parametrize("h", [-6000.0, 90000.0, float("nan")])
def test_outside_table_raises(h):
    with pytest.raises(AtmosphereRangeError, match="altitude"):
        air_data(h)


def test_a_frozen_run_holds_density_sound_speed_and_gravity():
    from l1hsv.scenarios import BUILTIN
    from l1hsv.sim.simulate import simulate

    r = simulate(scenario=BUILTIN["gamma-step"], atmosphere="frozen")
    ds = r.dataset
    assert ds.attrs["atmosphere"].startswith("frozen@")
    assert float(ds.h.max() - ds.h.min()) > 1000.0        # it climbs, the air does not change
    for k in ("air_density", "speed_of_sound", "gravity"):
        v = ds[k].values
        assert np.all(np.abs(v - v[0]) <= 1e-12 * abs(v[0])), k
    us = simulate(scenario=BUILTIN["gamma-step"], t_final=1.0).dataset
    for k in ("air_density", "speed_of_sound", "gravity"):   # the values at the trim point
        assert float(ds[k][0]) == pytest.approx(float(us[k][0]), rel=1e-12)


def test_frozen_trim_and_linearisation_agree_with_us76_at_the_trim_point():
    from l1hsv.vehicle.linearize import linearize
    from l1hsv.vehicle.model import Vehicle
    from l1hsv.vehicle.trim import trim

    v = Vehicle.paper()
    op = trim(v)
    opf = trim(v.with_atmosphere("frozen", op.x[0]))
    np.testing.assert_allclose(opf.x, op.x, rtol=1e-12, atol=0)     # measured: equal
    np.testing.assert_allclose(opf.u, op.u, rtol=1e-12, atol=0)
    la, lf = linearize(op), linearize(opf)
    np.testing.assert_allclose(lf.A[:, 1:], la.A[:, 1:], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(lf.B, la.B, rtol=1e-12, atol=1e-15)
    assert np.all(lf.A[:, 0] == 0.0) and np.abs(la.A[:, 0]).max() > 0   # the altitude column


def _frozen(h):
    from l1hsv.vehicle.atmosphere import Frozen

    return Frozen(h)


def _paper():
    from l1hsv.vehicle.model import Vehicle

    return Vehicle.paper()


@pytest.mark.parametrize("call, field", [
    (lambda: _frozen("abc"), "frozen_at_m"),
    (lambda: _frozen(None), "atmosphere"),        # none given: "needs the altitude"
    (lambda: _paper().with_atmosphere("frozen", "abc"), "frozen_at_m"),
    (lambda: _paper().air_data("x"), "altitude_m"),
    (lambda: _paper().air_data(10**400), "altitude_m")])
def test_an_altitude_that_is_not_a_number_is_named(call, field):
    """float() raised ValueError / TypeError / OverflowError from inside the check."""
    with pytest.raises(AtmosphereRangeError) as exc:
        call()
    assert exc.value.field == field


def test_a_numpy_density_scale_is_a_number():
    import numpy as np

    from l1hsv.vehicle.atmosphere import Atmosphere

    assert Atmosphere(density_scale=np.float32(1.5)).density_scale == 1.5
