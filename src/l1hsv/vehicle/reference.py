"""The paper's published numbers (docs/paper-notes.md), each with where it is printed.

State order of the appendix matrices: ``[V, gamma, theta, q, delta_e, delta_e_dot, xi, xi_dot]``,
inputs ``[T, M_a]``. The extraction split ``A`` in two blocks; it is put back together here.
"""

from __future__ import annotations

import numpy as np

PAPER_STATES = ("V", "gamma", "theta", "q", "delta_e", "delta_e_dot", "xi1", "xi1_dot")
PAPER_INPUTS = ("T", "M_a")

#: Appendix A (four decimals as printed).
A_PAPER = np.array([
    [-0.0016, 4.4895, -14.219, 0, -11.0521, 0, 0.6006, 0.0009],
    [0, -0.2025, 0.2025, 0, -0.009, 0, -0.0107, -0.0],
    [0, 0, 0, 1, 0, 0, 0, 0],
    [0.0009, -47.4562, 47.4571, 0, -9.5514, 0, 1.7965, 0.0023],
    [0, 0, 0, 0, 0, 1, 0, 0],
    [-0.0009, 47.4562, -47.4571, 0, 9.5514, 0, -1.7965, -0.0023],
    [0, 0, 0, 0, 0, 0, 0, 1],
    [0.0387, -1507.2073, 1507.2566, 0, -181.9497, 0, -236.3847, -0.3005],
])
A_PAPER.setflags(write=False)

#: Appendix B (four decimals as printed; "-0" entries are zeros).
B_PAPER = np.array([
    [0.0001, 0], [0, 0], [0, 0], [0, 0], [0, 0], [0, 0.1607], [0, 0], [0, -0.0001],
])
B_PAPER.setflags(write=False)

#: Appendix B_sas (inconsistent with A's delta_e column: docs/paper-notes.md).
B_SAS_PAPER = np.array([0.0126, -0.0054, 0, -0.4315])

#: Section IV-A: the trim point, level flight at Mach 8 (the one place it is written).
PAPER_SPEED_M_S = 2380.0
PAPER_ALTITUDE_FT = 85000.0

#: Section IV-A: trim at V = 2380 m/s, 85,000 ft, gamma = 0.
TRIM_PAPER = {
    "theta_deg": (1.62, "paper, Section IV-A"),
    "delta_e_deg": (11.4, "paper, Section IV-A"),
    "xi_m": (0.04, "paper, Section IV-A"),
    "thrust_N": (1.12e4, "paper, Section IV-A"),
}

#: Section IV-A, eigenvalues of the subsystem blocks (text).
RIGID_EIGS_PAPER = np.array([-0.0007 - 0.0073j, -0.0007 + 0.0073j, 6.7883, -6.8911])
ACTUATOR_EIGS_PAPER = np.array([3.0971, -3.0971])
FLEX_FREQ_HZ_PAPER = 1.9       # Section IV-A-3 (text); the appendix's xi block gives 2.45 Hz
FLEX_DAMPING_PAPER = 0.013     # Section IV-A-3 (text); the appendix's xi block gives 0.0098


def flex_block_paper() -> tuple[float, float]:
    """(frequency [Hz], damping ratio) of the appendix A's [xi, xi_dot] block."""
    k, c = -A_PAPER[7, 6], -A_PAPER[7, 7]
    wn = np.sqrt(k)
    return wn / (2 * np.pi), c / (2 * wn)
