"""Index layout of the packed parameter array (:meth:`L1Design.pack`) and of the controller state.

Packed parameters ``p`` (float64, 1-D)::

    p[N] n            p[ND] filter order   p[NTH] size of theta   p[REG] 0 inf-norm / 1 state
    p[K] k            p[KG] k_g            p[G_TH], p[G_SI], p[G_OM] Gamma_theta/sigma/omega
    p[TH_MAX] L1      p[SI_B] sigma_b      p[OM_LO], p[OM_HI] omega_l, omega_h   p[EPS] epsilon
    p[HEADER:]        A_m (n*n, row major), b (n), P b (n), A_D (nd*nd), B_D (nd), C_D (nd)

Controller state ``x_l1``::

    [x_hat (n), theta_hat (n_theta), sigma_hat, omega_hat, x_D (nd)]
"""

N, ND, NTH, REG, K, KG, G_TH, G_SI, G_OM, TH_MAX, SI_B, OM_LO, OM_HI, EPS = range(14)
HEADER = 14
