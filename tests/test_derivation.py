"""The compiled vector-form kernel equals a fresh SymPy derivation of Section II (1..3 modes),
and the paper's printed H(x) differs from the derivation only where docs/model.md says so."""

import numpy as np
import pytest

from l1hsv.vehicle import kernel
from l1hsv.vehicle.derivation import compare_with_paper, numeric_model
from l1hsv.vehicle.model import Vehicle
from l1hsv.vehicle.params import paper_params


def _random_vehicle(rng, n):
    p = paper_params(n)
    return Vehicle(p.replace(
        I0=rng.uniform(5e3, 5e4), mt=rng.uniform(5.0, 100.0), It=rng.uniform(1.0, 20.0),
        d=rng.uniform(-0.5, 0.8), EI=rng.uniform(1e6, 5e7), damping=rng.uniform(0.0, 100.0),
        a=rng.uniform(0.5, 3.0), length=rng.uniform(5.0, 15.0)))


def _random_state(rng, v):
    n = v.n_modes
    return v.state(h=rng.uniform(2e4, 3e4), V=rng.uniform(500, 3000),
                   gamma=rng.uniform(-0.2, 0.2), theta=rng.uniform(-0.3, 0.3),
                   q=rng.uniform(-1, 1), delta_e=rng.uniform(-0.4, 0.4),
                   delta_e_dot=rng.uniform(-2, 2), xi=rng.uniform(-0.3, 0.3, n),
                   xi_dot=rng.uniform(-2, 2, n))


@pytest.mark.parametrize("n", [1, 2, 3])
def test_kernel_equals_sympy_derivation(n):
    rng = np.random.default_rng(42 + n)
    f = numeric_model(n)
    for _ in range(5):
        v = _random_vehicle(rng, n)
        p = v.params
        m = p.modes
        x = _random_state(rng, v)
        u = np.array([rng.uniform(0, 5e4), rng.uniform(-5e3, 5e3)])
        dx = v.rhs(x, u)
        aero = v.aero(x)
        P, _ = v.packed
        g = p.g0 * (p.earth_radius / (p.earth_radius + x[kernel.H])) ** 2
        par = {"m0": p.m0, "I0": p.I0, "sigma": p.sigma, "l": p.length, "a": p.a, "EI": p.EI,
               "c": p.damping, "mt": p.mt, "It": p.It, "d": p.d, "g": g}
        for i in range(n):
            par[f"b1_{i}"], par[f"b2_{i}"] = m.b1[i], m.b2[i]
            par[f"phil_{i}"], par[f"dphil_{i}"] = m.phi_tip[i], m.dphi_tip[i]
            for j in range(i, n):
                par[f"K1_{i}{j}"], par[f"K3_{i}{j}"] = m.K1[i, j], m.K3[i, j]
        V, gam = x[kernel.V], x[kernel.GAMMA]
        xi = x[kernel.XI0 : kernel.XI0 + n]
        dxi = x[kernel.XI0 + n :]
        q = [0.0, x[kernel.H], x[kernel.THETA], x[kernel.DE], *xi]
        qd = [V * np.cos(gam), V * np.sin(gam), x[kernel.Q], x[kernel.DDE], *dxi]
        qdd = f(q, qd, u, (aero["lift_N"], aero["drag_N"], aero["moment_Nm"]), par)
        Vdot = qdd[0] * np.cos(gam) + qdd[1] * np.sin(gam)
        gdot = (qdd[1] * np.cos(gam) - qdd[0] * np.sin(gam)) / V
        expected = np.concatenate([[V * np.sin(gam), Vdot, gdot, x[kernel.Q], qdd[2],
                                    x[kernel.DDE], qdd[3]], dxi, qdd[4:]])
        scale = np.maximum(np.abs(expected), 1e-6)
        # measured: agreement to about 1e-14 relative (round-off of two evaluation orders)
        np.testing.assert_allclose(dx, expected, rtol=1e-12, atol=1e-12 * scale.max())


@pytest.mark.parametrize("n", [1, 4, 8])
def test_structured_solve_equals_a_dense_solve_of_the_mass_matrix(n):
    """The kernel solves M z'' = Q - h through the Schur complement of the constant modal block
    (docs/model.md); a dense LAPACK solve of the full matrix (``kernel.assemble``) gives the
    same accelerations, also for mode counts beyond the SymPy test's."""
    rng = np.random.default_rng(7 + n)
    N = 4 + n
    for _ in range(5):
        v = _random_vehicle(rng, n)
        P, atm = v.packed
        x = _random_state(rng, v)
        u = np.array([rng.uniform(0, 5e4), rng.uniform(-5e3, 5e3)])
        M, r = np.empty((N, N)), np.empty(N)
        kernel.assemble(x, u, P, atm, M, r)
        want = np.linalg.solve(M, r)
        dx = v.rhs(x, u)
        got = np.concatenate([[dx[kernel.Q], dx[kernel.DDE]], dx[kernel.XI0 + n:]])
        want = np.concatenate([want[2:4], want[4:]])
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())


#: Entries of the paper's H(x) (eq. (2) with the appendix's a1..a7, b1..b5) that differ from the
#: derivation, and the reason (see docs/model.md, "The paper's H(x) against the derivation").
PAPER_H_MISPRINTS = {
    ("V", "theta''"): "a1 omits the elevator offset term m_t d sin(alpha + delta_e)",
    ("gamma", "theta''"): "a2 omits m_t d cos(alpha + delta_e)",
    ("theta", "V'"): "a1 again (H is symmetric in these rows)",
    ("theta", "gamma'"): "V a2 again",
    ("theta", "theta''"): "a6 has xi^T K1 xi without the density sigma",
    ("theta", "xi''"): "b3 omits sigma b2",
    ("xi", "theta''"): "b5 has sigma^2 where sigma is meant",
}


def test_paper_H_differs_only_where_documented():
    rows = compare_with_paper()
    differing = {(r, c) for r, c, _, _, diff in rows if diff != "0"}
    assert differing == set(PAPER_H_MISPRINTS)


def test_paper_forcing_differs_only_where_documented():
    """f1 + f2 + G u as printed against the derivation (docs/model.md): the translational rows
    agree; theta has the opposite sign of the gravity term in sin(theta); delta_e the opposite
    sign of a4 theta'^2; xi has a3 where a8 = sigma K1 + m_t phi(l)^2 belongs and c b1 xi'
    where the damping's virtual work gives c K1 xi'."""
    import sympy as sp

    from l1hsv.vehicle.derivation import compare_forcing_with_paper, paper_forcing

    diff = compare_forcing_with_paper()
    _, _, sym = paper_forcing()
    der = sym["der"]
    X, Y, th, de, xi = sym["pos"]
    Xd, Yd, thd, ded, xid = sym["vel"]
    P = der.params
    sig, l, a, mt, d, c, g = (P[k] for k in "sigma l a mt d c g".split())
    b1, phl, K1 = der.b1[0], der.phi_tip[0], der.K1[0, 0]
    a3 = (a + l) * mt * d * sp.cos(de) + mt * d * phl * xi * sp.sin(de)
    a4 = (a + l) * mt * d * sp.sin(de) - mt * d * phl * xi * sp.cos(de)
    a8 = sig * K1 + mt * phl**2
    expected = {
        "V": 0,
        "gamma": 0,
        "theta": -2 * sig * g * b1 * xi * sp.sin(th),
        "delta_e": -2 * a4 * thd**2,
        "xi": (a8 - a3) * thd**2 * xi - c * (K1 - b1) * xid,
    }
    for row, exp in expected.items():
        assert sp.simplify(sp.expand_trig(sp.expand(diff[row] - exp))) == 0, (row, diff[row])
