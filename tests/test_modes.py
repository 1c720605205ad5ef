"""Cantilever mode shapes and integrals against analytic facts (tolerances beside each check)."""

import numpy as np
import pytest

from l1hsv.errors import ParameterError
from l1hsv.vehicle.modes import eigenvalue_parameters, mode_integrals, phi

KNOWN_ROOTS = [1.875104069, 4.694091133, 7.854757438, 10.99554073, 14.13716839]


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5])
def test_roots_and_integrals(n):
    roots = np.array(eigenvalue_parameters(n))
    np.testing.assert_allclose(roots, KNOWN_ROOTS[:n], rtol=1e-9)
    np.testing.assert_allclose(np.cosh(roots) * np.cos(roots) + 1.0, 0.0,
                               atol=1e-9 * np.cosh(roots).max())
    length = 10.0
    m = mode_integrals(length, n)
    # orthogonality with this normalisation: int phi_i phi_j = l delta_ij
    np.testing.assert_allclose(m.K1, length * np.eye(n), atol=1e-9)
    # int phi_i'' phi_j'' = beta_i^4 l delta_ij
    np.testing.assert_allclose(m.K3, np.diag(m.beta**4 * length), rtol=1e-9,
                               atol=1e-9 * m.beta.max() ** 4 * length)
    # tip values phi_i(l) = 2 (-1)^(i+1)
    np.testing.assert_allclose(m.phi_tip, [2.0 * (-1) ** i for i in range(n)], rtol=1e-9)
    # closed form int phi_i = 2 s_i / beta_i, s_i = (cosh + cos)/(sinh + sin) at beta_i l
    s = (np.cosh(roots) + np.cos(roots)) / (np.sinh(roots) + np.sin(roots))
    np.testing.assert_allclose(m.b1, 2.0 * s / m.beta, rtol=1e-9)
    # clamped root: phi(0) = phi'(0) = 0; free tip: phi''(l) = 0
    np.testing.assert_allclose(phi([0.0], length, n)[:, 0], 0.0, atol=1e-12)
    np.testing.assert_allclose(phi([0.0], length, n, 1)[:, 0], 0.0, atol=1e-12)
    np.testing.assert_allclose(phi([length], length, n, 2)[:, 0] / m.beta**2, 0.0, atol=1e-7)


def test_tip_slope_matches_finite_difference():
    m = mode_integrals(10.0, 3)
    h = 1e-6
    fd = (phi([10.0], 10.0, 3)[:, 0] - phi([10.0 - h], 10.0, 3)[:, 0]) / h
    np.testing.assert_allclose(m.dphi_tip, fd, rtol=1e-4)


@pytest.mark.parametrize("bad", [0, 9, -1, 1.5, True, "2"])
def test_bad_mode_count_is_rejected(bad):
    with pytest.raises(ParameterError, match="n_modes"):
        mode_integrals(10.0, bad)


def test_the_quadrature_nodes_are_found_with_one_blas_thread_and_the_setting_restored(
        monkeypatch):
    """numpy's leggauss(256) is a dense 256 x 256 eigenproblem: with OpenBLAS's default threads
    it took 0.5-1.0 s on a loaded 2-core machine (18-50 ms with one), paid by every process
    that builds a vehicle. It runs with one BLAS thread, the caller's setting given back, and
    the nodes and weights are leggauss's own."""
    from threadpoolctl import threadpool_info, threadpool_limits

    from l1hsv._blas import THREAD_VARIABLES
    from l1hsv.vehicle import modes

    for var in THREAD_VARIABLES:         # as a Python user's process (the CLI sets them to 1)
        monkeypatch.delenv(var, raising=False)

    def blas_threads():
        return {i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"}

    seen = []
    plain = np.polynomial.legendre.leggauss

    def recording(n):
        seen.append(blas_threads())
        return plain(n)

    monkeypatch.setattr(np.polynomial.legendre, "leggauss", recording)
    modes._gauss_legendre.cache_clear()
    try:
        with threadpool_limits(limits=2, user_api="blas"):
            nodes, weights = modes._gauss_legendre()
            assert blas_threads() == {2}
    finally:
        modes._gauss_legendre.cache_clear()
    assert seen == [{1}]
    x, w = plain(modes._QUAD_POINTS)
    assert np.array_equal(nodes, x) and np.array_equal(weights, w)
