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
