"""With aerodynamics, thrust, damping and the actuator switched off, the total energy
(kinetic + strain + gravity) is constant under the integrator."""

import numpy as np

from l1hsv.vehicle.integrate import simulate_open_loop
from l1hsv.vehicle.model import Vehicle
from l1hsv.vehicle.params import paper_params

AERO_OFF = {k: 0.0 for k in ("CL0", "CL_alpha", "CL_delta", "CD0", "CD_alpha", "CD_alpha2",
                             "CD_delta", "CD_delta2", "CM0", "CM_alpha", "CM_delta")}


def _conservative_vehicle(n_modes, d=0.3):
    # flat-earth gravity (huge radius) so that gravity has the potential m g h exactly
    return Vehicle(paper_params(n_modes).replace(damping=0.0, earth_radius=1e15, d=d,
                                                 **AERO_OFF))


def _check(n_modes, dt=2e-4, t_final=100.0, tol=1e-8):
    v = _conservative_vehicle(n_modes)
    rng = np.random.default_rng(n_modes)
    x0 = v.state(h=30000.0, V=400.0, gamma=0.5, theta=0.4, q=0.3, delta_e=0.2,
                 delta_e_dot=-1.0, xi=rng.uniform(-0.05, 0.05, n_modes),
                 xi_dot=rng.uniform(-0.3, 0.3, n_modes))
    t, X = simulate_open_loop(v, x0, np.zeros(2), dt, t_final, record_every=500)
    assert np.all(np.isfinite(X))
    E = np.array([v.energy(x) for x in X])
    drift = np.max(np.abs(E - E[0])) / abs(E[0])
    assert drift <= tol, drift
    # the total is mostly m g h and translational kinetic energy: hold the drift also against
    # the beam's strain energy, so that an error in the flexible terms cannot hide (measured
    # 1.2e-4 J against 416 J for one mode)
    p = v.params
    n = v.n_modes
    strain = [0.5 * p.EI * x[7 : 7 + n] @ p.modes.K3 @ x[7 : 7 + n] for x in X]
    assert np.max(np.abs(E - E[0])) <= 1e-5 * max(strain)
    # the motion is not trivial: the vehicle climbed and fell, the beam vibrated
    assert np.ptp(X[:, 0]) > 1e3
    assert np.ptp(X[:, 7]) > 1e-3
    return drift


def test_energy_is_conserved_one_mode():
    _check(1)


def test_energy_is_conserved_three_modes():
    _check(3, dt=1e-4, t_final=20.0)


def test_energy_changes_when_damping_is_on():
    v = Vehicle(_conservative_vehicle(1).params.replace(damping=50.0))
    x0 = v.state(h=30000.0, V=400.0, xi=[0.05], xi_dot=[0.3])
    t, X = simulate_open_loop(v, x0, np.zeros(2), 1e-3, 5.0, record_every=100)
    E = np.array([v.energy(x) for x in X])
    assert np.all(np.diff(E) < 0)   # damping only removes energy
