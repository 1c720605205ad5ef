"""The paper's published numbers (Section IV-A, appendix), each test with its tolerance.

The paper quotes eigenvalues of the diagonal blocks of A (Section IV-A), so the blocks are
compared like with like; the full-system eigenvalues are reported beside them by
``l1hsv linearize``.
"""

import math

import numpy as np
import pytest

from l1hsv.vehicle.compare import flex_block, paper_comparison, rigid_block_eigs
from l1hsv.vehicle.linearize import linearize
from l1hsv.vehicle.trim import trim


@pytest.fixture(scope="module")
def lm8():
    return linearize(trim()).without_altitude()


def test_rigid_block_short_period_within_5_percent(lm8):
    r = rigid_block_eigs(lm8)
    assert r["short_period_unstable"] == pytest.approx(6.7883, rel=0.05)
    assert r["short_period_stable"] == pytest.approx(-6.8911, rel=0.05)


def test_rigid_block_slow_pair_within_30_percent(lm8):
    r = rigid_block_eigs(lm8)
    slow = r["slow_pair"]
    assert abs(slow[0].imag) > 0 and slow[0] == pytest.approx(np.conj(slow[1]))
    assert r["slow_frequency_rad_s"] == pytest.approx(abs(-0.0007 + 0.0073j), rel=0.30)
    assert abs(slow[0].imag) == pytest.approx(0.0073, rel=0.30)


def test_actuator_block_within_10_percent(lm8):
    e = lm8.subsystems()["actuator"].eigenvalues
    np.testing.assert_allclose(np.sort(e.real), [-3.0971, 3.0971], rtol=0.10)
    np.testing.assert_allclose(e.imag, 0.0, atol=1e-12)


def test_flexible_block_frequency_and_damping(lm8):
    f, z = flex_block(lm8)
    assert 1.7 <= f <= 2.6
    assert 0.008 <= z <= 0.02


@pytest.mark.parametrize("n_modes", [3, 8])
def test_the_flexible_block_with_more_modes_is_the_first_modes_pair(lm8, n_modes):
    """The comparison row reads the whole flexible block's first pair: mode 1's own [xi1,
    xi1_dot] sub-block, without its coupling to the others, drifted to 2.42 Hz with 3 modes
    and 2.50 with 8 while the block printed above it (and the 1-mode model) gave 2.28-2.29."""
    from l1hsv.vehicle.model import Vehicle

    lm = linearize(trim(Vehicle.paper(n_modes))).without_altitude()
    f, z = flex_block(lm)
    e = np.linalg.eigvals(lm.subsystems()["flexible"].A)
    first = min((w for w in e if w.imag > 0), key=abs)
    assert f == pytest.approx(abs(first) / (2 * math.pi), rel=1e-12)
    f1, z1 = flex_block(lm8)
    assert f == pytest.approx(f1, rel=0.005) and z == pytest.approx(z1, rel=0.01)
    row = next(r for r in paper_comparison(trim(Vehicle.paper(n_modes)), lm)
               if r["name"] == "flexible block frequency")
    assert row["ours"] == pytest.approx(f, rel=1e-12)


def test_B_actuator_entry_within_5_percent(lm8):
    assert lm8.B[lm8.index("delta_e_dot"), 1] == pytest.approx(0.1607, rel=0.05)


def test_full_system_flexible_mode_is_the_lightly_damped_pair(lm8):
    flex = [m for m in lm8.modes() if m.dominant_state.startswith("xi")]
    assert len(flex) == 1
    assert 1.5 < flex[0].frequency_hz < 3.0 and 0 < flex[0].damping_ratio < 0.05


def test_comparison_table_covers_notes_section_2(lm8):
    op = lm8.op
    rows = {r["name"]: r for r in paper_comparison(op, linearize(op))}
    for key in ("trim theta", "trim delta_e", "trim xi", "trim T", "rigid block short period (+)",
                "actuator block eigenvalue", "flexible block frequency", "B[delta_e_dot, M_a]",
                "mid-fuselage mass", "EI", "beta_1 l"):
        assert key in rows
    assert math.isclose(rows["beta_1 l"]["ours"], 1.8751, rel_tol=1e-4)
    assert len(rows["full 8-state A eigenvalues"]["ours"]) == 8


def test_comparison_with_more_modes_does_not_call_its_eigenvalues_8_state():
    """With 3 modes the full A has 12 eigenvalues beside the paper's 8: the row says so (it was
    named "full 8-state A eigenvalues")."""
    from l1hsv.vehicle.model import Vehicle
    from l1hsv.vehicle.trim import trim

    op = trim(Vehicle.paper(3))
    rows = {r["name"]: r for r in paper_comparison(op, linearize(op))}
    row = rows["full A eigenvalues (12 states; the paper's A has 8)"]
    assert len(row["ours"]) == 12 and len(row["paper"]) == 8
    assert "full 8-state A eigenvalues" not in rows
