"""Bad designs raise typed errors naming the field."""

import numpy as np
import pytest

from l1hsv.errors import DesignError
from l1hsv.l1 import L1Design, TransferFilter

from .plants import textbook_design


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"Am": [[0.0, 1.0], [1.0, -1.0]]}, "Am"),  # not Hurwitz
        ({"Am": [[0.0, 1.0], [-1.0, 0.0]]}, "Am"),  # marginal
        ({"omega_bounds": (-0.5, 1.5)}, "omega_bounds"),
        ({"omega_bounds": (0.0, 1.5)}, "omega_bounds"),
        ({"omega_bounds": (1.5, 0.5)}, "omega_bounds"),
        ({"D": ([1.0, 1.0], [1.0, 2.0])}, "D"),  # proper, not strictly
        ({"D": ([1.0], [1.0, -1.0])}, "D"),  # unstable pole
        ({"D": ([1.0], [1.0, 0.0, 4.0])}, "D"),  # imaginary-axis poles
        ({"gamma_theta": -1.0}, "gamma_theta"),
        ({"gamma_sigma": 0.0}, "gamma_sigma"),
        ({"gamma_omega": -5.0}, "gamma_omega"),
        ({"k": -60.0}, "k"),
        ({"theta_bound": -1.0}, "theta_bound"),
        ({"sigma_bound": -1.0}, "sigma_bound"),
        ({"Q": -np.eye(2)}, "Q"),
        ({"Q": [[1.0, 2.0], [0.0, 1.0]]}, "Q"),
        ({"b": [0.0, 1.0, 2.0]}, "b"),
        ({"theta0": [10.0, 0.0]}, "theta0"),
        ({"sigma0": 9.0}, "sigma0"),
        ({"omega0": 3.0}, "omega0"),
        ({"c": [0.0, 1.0]}, "c"),  # c^T A_m^-1 b = 0
        ({"regressor": "linear"}, "regressor"),
        ({"predictor_gain": -1.0}, "predictor_gain"),
        ({"predictor_gain": float("nan")}, "predictor_gain"),
    ],
)
def test_bad_design_names_field(changes, field):
    with pytest.raises(DesignError) as info:
        textbook_design(**changes)
    assert info.value.field == field
    assert isinstance(info.value, ValueError)


def test_filter_higher_order_accepted_and_realised():
    filt = TransferFilter((6.0,), (1.0, 6.0, 11.0, 6.0))  # 6/((s+1)(s+2)(s+3))
    a, b, c = filt.state_space()
    for s in (0.3j, 2.0 + 1j, 5.0):
        val = c @ np.linalg.solve(s * np.eye(3) - a, b)
        assert val == pytest.approx(filt(s), rel=1e-12)
    d = textbook_design(D=filt, k=5.0)
    assert d.state_size() == 2 + 2 + 2 + 3
    assert d.C0() == pytest.approx(5.0 / 6.0, rel=1e-12)


def test_design_is_frozen_and_arrays_read_only():
    d = textbook_design()
    with pytest.raises(AttributeError):
        d.k = 3.0
    with pytest.raises(ValueError):
        d.Am[0, 0] = 1.0


def test_pack_roundtrip_sizes():
    d = textbook_design()
    p = d.pack()
    assert p.dtype == np.float64 and p.ndim == 1
    x = d.initial_state([0.1, 0.2])
    assert x.size == d.state_size()
    parts = d.split_state(x)
    assert np.allclose(parts["x_hat"], [0.1, 0.2]) and parts["omega_hat"] == 1.0


def test_paper_form_scalar_regressor():
    d = L1Design(Am=[[-1.0]], b=[1.0], c=[1.0], Q=[[1.0]], gamma_theta=10, gamma_sigma=10,
                 gamma_omega=10, D=([1.0], [1.0, 0.0]), k=10, theta_bound=1.0, sigma_bound=1.0,
                 omega_bounds=(0.5, 2.0))
    assert d.n_theta == 1 and d.omega0 == 1.25


def test_a_design_round_trips_through_json():
    """to_dict writes D(s) as {num, den}: the constructor takes it back (it raised a
    ValueError), the same design."""
    import json

    from l1hsv.l1.design import L1Design

    from .plants import textbook_design

    d = textbook_design()
    again = L1Design(**json.loads(json.dumps(d.to_dict())))
    assert again.to_dict() == d.to_dict()
