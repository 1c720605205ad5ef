"""The textbook test plant (Hovakimyan & Cao 2010, Section 2.2 example form).

x' = A_m x + b (omega u + theta(t)^T x + sigma(t)),  A_m = [0 1; -1 -1.4], b = [0; 1],
theta(t) = [2 + sin 0.5t, -2 + cos 0.3t] (||theta||_2 <= 3.7 < 5 = theta_bound),
sigma(t) = 0.5 sin 0.7t (< 5 = sigma_bound), omega = 0.8 in [0.5, 1.5]. Matched, time varying,
inside the bounds; the open loop (u = 0) is unstable (A_m + b theta^T has a positive eigenvalue
for theta = [2, -2]).
"""

import numpy as np

from l1hsv._numba import njit
from l1hsv.l1 import L1Design

AM = np.array([[0.0, 1.0], [-1.0, -1.4]])
B = np.array([0.0, 1.0])
OMEGA = 0.8


@njit(cache=False)  # test module: no on-disk cache (import path differs)
def uncertainty(t, x):
    return (2.0 + np.sin(0.5 * t)) * x[0] + (-2.0 + np.cos(0.3 * t)) * x[1] + 0.5 * np.sin(0.7 * t)


@njit(cache=False)  # test module: no on-disk cache (import path differs)
def plant(t, x, u):
    dx = np.empty(2)
    dx[0] = x[1]
    dx[1] = -x[0] - 1.4 * x[1] + OMEGA * u + uncertainty(t, x)
    return dx


@njit(cache=False)  # test module: no on-disk cache (import path differs)
def open_loop_plant(t, x, u):
    return plant(t, x, 0.0)


def step_reference(t):
    return 1.0 if t >= 1.0 else 0.0


def textbook_design(gamma: float = 1e4, **changes) -> L1Design:
    kw = dict(Am=AM, b=B, c=[1.0, 0.0], Q=np.eye(2), gamma_theta=gamma, gamma_sigma=gamma,
              gamma_omega=gamma, D=([1.0], [1.0, 0.0]), k=60.0, theta_bound=5.0,
              sigma_bound=5.0, omega_bounds=(0.5, 1.5), omega0=1.0, regressor="state")
    kw.update(changes)
    return L1Design(**kw)
