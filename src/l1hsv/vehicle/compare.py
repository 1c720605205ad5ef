"""Our numbers beside the paper's (docs/paper-notes.md, section 2), for the CLI, docs and tests."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from l1hsv.vehicle.linearize import LinearModel
from l1hsv.vehicle.modes import eigenvalue_parameters
from l1hsv.vehicle.reference import (
    A_PAPER,
    ACTUATOR_EIGS_PAPER,
    B_PAPER,
    FLEX_DAMPING_PAPER,
    FLEX_FREQ_HZ_PAPER,
    RIGID_EIGS_PAPER,
    TRIM_PAPER,
    flex_block_paper,
)
from l1hsv.vehicle.trim import OperatingPoint

_FIT = "fit target: equilibrium at this state is calibrated (docs/calibration.md)"


def _row(name, ours, paper, unit, source, note=""):
    return {"name": name, "ours": ours, "paper": paper, "unit": unit, "source": source,
            "note": note}


def flex_block(lm: LinearModel, mode: int = 1) -> tuple[float, float]:
    """(natural frequency [Hz], damping ratio) of mode ``mode`` of the flexible block of A
    (every [xi..., xi_dot...] row and column: the paper's block with its one mode): the
    ``mode``-th oscillatory pair by frequency. With more modes, mode 1's own [xi1, xi1_dot]
    sub-block leaves out its coupling to the others (2.42 Hz with 3 modes, 2.50 with 8, against
    2.28-2.29 Hz for the block's pair); a mode whose pair is not oscillatory falls back to its
    own sub-block."""
    e = np.linalg.eigvals(lm.subsystems()["flexible"].A)
    pairs = sorted((z for z in e if z.imag > 0), key=abs)
    if mode <= len(pairs):
        z = complex(pairs[mode - 1])
        return abs(z) / (2 * math.pi), -z.real / abs(z)
    blk = lm.subsystems()["flexible_modes"][mode - 1].A
    wn = math.sqrt(max(-blk[1, 0], 0.0))
    return wn / (2 * math.pi), (-blk[1, 1] / (2 * wn) if wn else float("nan"))


def rigid_block_eigs(lm: LinearModel) -> dict[str, Any]:
    """Short-period roots and slow pair of the rigid block [V, gamma, theta, q]."""
    e = lm.subsystems()["rigid"].eigenvalues
    slow = e[np.argsort(np.abs(e))[:2]]
    fast = e[np.argsort(np.abs(e))[2:]]
    fast = np.sort(fast.real)
    return {"short_period_unstable": float(fast[-1]), "short_period_stable": float(fast[0]),
            "slow_pair": [complex(z) for z in slow],
            "slow_frequency_rad_s": float(np.mean(np.abs(slow)))}


def paper_comparison(op: OperatingPoint, lm: LinearModel) -> list[dict[str, Any]]:
    """Each published number of docs/paper-notes.md section 2 with ours beside it."""
    p = op.vehicle.params
    d = op.to_dict()
    rows = [
        _row("mid-fuselage mass", p.m0, 2800.0, "kg", "Sec. V", "used as given"),
        _row("aft-fuselage mass", p.beam_mass, 1600.0, "kg", "Sec. V", "used as given"),
        _row("beam length l", p.length, 10.0, "m", "Sec. V", "used as given"),
        _row("root offset a", p.a, 2.0, "m", "Sec. V", "used as given"),
        _row("EI", p.EI, 1.9e6, "N m^2", "Sec. V",
             "fitted: the stated EI gives xi = 0.52 m at trim (docs/paper-notes.md 4.1)"),
        _row("beta_1 l", eigenvalue_parameters(1)[0], 1.875, "1", "Sec. IV-A", "root of "
             "cosh cos + 1 = 0; the paper rounds"),
        _row("trim theta", d["theta_deg"], TRIM_PAPER["theta_deg"][0], "deg", "Sec. IV-A",
             _FIT),
        _row("trim delta_e", d["delta_e_deg"], TRIM_PAPER["delta_e_deg"][0], "deg",
             "Sec. IV-A", _FIT),
        _row("trim xi", d["xi_m"][0], TRIM_PAPER["xi_m"][0], "m", "Sec. IV-A",
             "fit target (through EI)"),
        _row("trim T", d["thrust_N"], TRIM_PAPER["thrust_N"][0], "N", "Sec. IV-A", _FIT),
    ]
    lm8 = lm.without_altitude() if "h" in lm.states else lm
    r = rigid_block_eigs(lm8)
    slow = r["slow_pair"][0]
    rows += [
        _row("rigid block short period (+)", r["short_period_unstable"],
             RIGID_EIGS_PAPER[2].real, "1/s", "Sec. IV-A-1"),
        _row("rigid block short period (-)", r["short_period_stable"],
             RIGID_EIGS_PAPER[3].real, "1/s", "Sec. IV-A-1"),
        _row("rigid block slow pair Re", slow.real, RIGID_EIGS_PAPER[0].real, "1/s",
             "Sec. IV-A-1"),
        _row("rigid block slow pair |Im|", abs(slow.imag), abs(RIGID_EIGS_PAPER[0].imag),
             "rad/s", "Sec. IV-A-1", "printed A_sas gives a real pair (docs/paper-notes.md 4.3)"),
        _row("rigid block slow pair |lambda|", r["slow_frequency_rad_s"],
             abs(RIGID_EIGS_PAPER[0]), "rad/s", "Sec. IV-A-1"),
    ]
    act = lm8.subsystems()["actuator"].eigenvalues
    rows.append(_row("actuator block eigenvalue", float(np.max(act.real)),
                     ACTUATOR_EIGS_PAPER[0], "1/s", "Sec. IV-A-2",
                     "the appendix's block gives 3.0905"))
    f, z = flex_block(lm8)
    fa, za = flex_block_paper()
    rows += [
        _row("flexible block frequency", f, FLEX_FREQ_HZ_PAPER, "Hz", "Sec. IV-A-3",
             f"the appendix's block gives {fa:.3f} Hz (docs/paper-notes.md 4.2); fitted to the "
             "appendix"),
        _row("flexible block damping ratio", z, FLEX_DAMPING_PAPER, "1", "Sec. IV-A-3",
             f"the appendix's block gives {za:.4f}; fitted to the appendix"),
    ]
    iv = lm8.index("delta_e_dot")
    ix = lm8.index("xi1_dot")
    rows += [
        _row("B[delta_e_dot, M_a]", float(lm8.B[iv, 1]), B_PAPER[5, 1], "1/(kg m^2)",
             "appendix B"),
        _row("B[xi_dot, M_a]", float(lm8.B[ix, 1]), B_PAPER[7, 1], "1/(kg m)", "appendix B"),
        _row("B[V, T]", float(lm8.B[lm8.index("V"), 0]), B_PAPER[0, 0], "1/kg", "appendix B",
             "1/m = 2.2e-4 with the given masses and the fitted m_t"),
    ]
    full = lm8.eigenvalues
    paper_full = np.linalg.eigvals(A_PAPER)
    n = len(lm8.states)               # 8 with the paper's one mode, 2 more per further mode
    rows.append(_row("full 8-state A eigenvalues" if n == 8 else
                     f"full A eigenvalues ({n} states; the paper's A has 8)",
                     [[float(e.real), float(e.imag)] for e in full],
                     [[float(e.real), float(e.imag)] for e in paper_full], "1/s",
                     "appendix A (computed from the printed matrix)"))
    return rows
