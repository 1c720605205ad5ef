"""The linear model agrees with a small-perturbation nonlinear run; labelled output."""

import numpy as np
import pytest
from scipy.linalg import expm

from l1hsv.vehicle.integrate import simulate_open_loop
from l1hsv.vehicle.linearize import linearize
from l1hsv.vehicle.trim import trim


@pytest.fixture(scope="module")
def lin():
    return linearize(trim())


def test_linear_model_predicts_small_perturbation_run(lin):
    op = lin.op
    v = op.vehicle
    dx0 = np.zeros(v.n_states)
    dx0[lin.index("theta")] = 1e-6
    dx0[lin.index("q")] = -2e-6
    dx0[lin.index("xi1")] = 1e-6
    du = np.array([5.0, 0.02])
    t_final = 0.5
    t, X = simulate_open_loop(v, op.x + dx0, op.u + du, 1e-4, t_final, record_every=1000)
    Ad = expm(np.block([[lin.A, lin.B], [np.zeros((2, v.n_states + 2))]]) * t_final)
    pred = Ad[: v.n_states] @ np.concatenate([dx0, du])
    got = X[-1] - op.x
    scale = np.abs(pred).max()
    # second-order terms: the elevator moves by ~4e-4 rad about its trim 0.2 rad, so the
    # quadratic drag adds ~1e-3 of the linear response; integration error is far smaller
    np.testing.assert_allclose(got, pred, atol=3e-3 * scale)
    # and the agreement is second order: ten times smaller perturbations, ~ten times closer
    t, X = simulate_open_loop(v, op.x + dx0 / 10, op.u + du / 10, 1e-4, t_final,
                              record_every=1000)
    np.testing.assert_allclose(X[-1] - op.x, pred / 10, atol=3e-4 * scale / 10)


def test_labels_and_statespace(lin):
    assert lin.states[:7] == ("h", "V", "gamma", "theta", "q", "delta_e", "delta_e_dot")
    assert lin.inputs == ("T", "M_a")
    assert lin.state_units[1] == "m/s"
    sys = lin.to_statespace()
    assert sys.nstates == 9 and sys.ninputs == 2
    np.testing.assert_array_equal(sys.A, lin.A)
    d = lin.to_dict()
    assert len(d["eigenvalues"]) == 9
    assert {"rigid", "actuator", "flexible"} <= set(d["subsystems"])


def test_paper_form_drops_altitude(lin):
    lm8 = lin.without_altitude()
    assert lm8.states == ("V", "gamma", "theta", "q", "delta_e", "delta_e_dot", "xi1",
                          "xi1_dot")


def test_elevator_keeps_inertial_angle_when_d_is_zero():
    # with the elevator's centre of mass on the hinge (d = 0) and M_a = 0 nothing turns the
    # elevator: delta_e'' = -q' exactly, the appendix's pattern (docs/paper-notes.md section 1)
    from l1hsv.vehicle.model import Vehicle

    op = trim(Vehicle(Vehicle.paper().params.replace(d=0.0)))
    lm8 = linearize(op).without_altitude()
    np.testing.assert_allclose(lm8.A[5], -lm8.A[3], atol=1e-7 * np.abs(lm8.A[3]).max())


def test_a_defective_matrix_still_gets_its_modal_table(monkeypatch):
    """A damping of 1e300 made A defective (its eigenvectors singular on one machine):
    ``modes`` raised LinAlgError from ``inv`` and ``l1hsv linearize`` printed a traceback. The
    participation factors then come from the eigensolver's left eigenvectors, each row
    normalised. Whether LAPACK's eigenvectors come out exactly singular depends on the machine,
    so the fallback is forced here, on the paper's vehicle, and must give the same table."""
    import numpy as np

    import l1hsv.vehicle.linearize as L
    from l1hsv.vehicle.model import Vehicle
    from l1hsv.vehicle.params import paper_params
    from l1hsv.vehicle.trim import trim

    lin = L.linearize(trim(Vehicle(paper_params(1)), speed_m_s=2380.0, altitude_m=25908.0,
                           gamma_rad=0.0))
    rows = lin.modes()

    def singular(a):
        raise np.linalg.LinAlgError("Singular matrix")

    monkeypatch.setattr(L.np.linalg, "inv", singular)
    forced = lin.modes()
    assert [r.dominant_state for r in forced] == [r.dominant_state for r in rows]
    for a, b in zip(forced, rows, strict=True):
        assert abs(a.eigenvalue - b.eigenvalue) <= 1e-9 * max(1.0, abs(b.eigenvalue))
        pa, pb = (np.array(list(r.participation.values())) for r in (a, b))
        # the left eigenvectors solved for directly against inv's rows: equal to the eigenbasis'
        # conditioning (measured: 3.6e-5 at most, 8.1e-5 in the cluster at zero)
        assert np.max(np.abs(pa - pb)) < 1e-3
    monkeypatch.undo()
    v = Vehicle(paper_params(1).replace(damping=1e300))     # and the case itself: no raise
    for r in L.linearize(trim(v, speed_m_s=2380.0, altitude_m=25908.0, gamma_rad=0.0)).modes():
        part = np.array(list(r.participation.values()))
        assert np.all(np.isfinite(part)) and np.all(part >= 0) and part.sum() <= 1 + 1e-9


def test_the_altitude_column_at_the_atmosphere_table_s_end_is_not_halved():
    """At the table's lowest altitude (-5000 m, accepted by trim) the central difference read
    the clamped table on one side: every entry of A's h column was half its value 5 m above
    (dV_dot/dh 0.002815 against 0.005630). Now one-sided there, it agrees to 1e-3."""
    from l1hsv.vehicle.atmosphere import H_MIN_M

    edge = linearize(trim(speed_m_s=2200.0, altitude_m=H_MIN_M)).A[:, 0]
    above = linearize(trim(speed_m_s=2200.0, altitude_m=H_MIN_M + 5.0)).A[:, 0]
    big = np.abs(above) > 1e-9
    assert np.count_nonzero(big) >= 3
    np.testing.assert_allclose(edge[big], above[big], rtol=1e-3)
