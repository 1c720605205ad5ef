"""``l1hsv analyze``: the closed loop linearised at trim finds the poles a probe of the issue
tracker measured by other means (the third bending mode made unstable by the printed pitch loop
with 3 modes; the altitude loop made unstable by an integrating filter)."""

import json
from types import MappingProxyType

import pytest

from l1hsv.autopilot.config import load_autopilot
from l1hsv.cli import main
from l1hsv.sim.analysis import analyze
from l1hsv.vehicle.model import Vehicle


def test_the_paper_autopilot_with_one_mode_has_no_unstable_pole():
    a = analyze()
    assert a.unstable == ()
    assert len(a.poles) > 10
    # the open-loop short period (+6.7 1/s) is held: no pole in the right half-plane at all
    assert max(p.eigenvalue.real for p in a.poles) <= 1e-9


def test_three_modes_the_printed_pitch_loop_destabilises_the_third_bending_mode():
    """Measured by a probe outside the project: +0.071 1/s at 35.5 Hz with the whole loop
    (3 modes). Here: +0.07102 +- 223.8j, 35.61 Hz, dominated by xi3_dot."""
    a = analyze(Vehicle.paper(3))
    assert len(a.unstable) == 1
    p = a.unstable[0]
    assert p.eigenvalue.real == pytest.approx(0.071, abs=0.002)
    assert p.frequency_hz == pytest.approx(35.5, abs=0.3)
    assert p.dominant_state == "xi3_dot" and p.loop == "structure"


def test_an_integrating_altitude_filter_is_reported_unstable():
    """D(s) = 0.1/s in the altitude loop (C(0) = 1): a slow pair dominated by h turns unstable
    (measured here: +0.0257 +- 0.1305j; the probe's linearisation, with other initial
    estimates, gave +0.053 +- 0.143j); with the printed 0.1/(s + 0.1) it is stable."""
    ap = load_autopilot()
    d = dict(ap.designs)
    d["altitude"] = d["altitude"].replace(D=([0.1], [1.0, 0.0]))
    a = analyze(autopilot=ap.replace(designs=MappingProxyType(d)))
    assert len(a.unstable) == 1
    p = a.unstable[0]
    assert p.dominant_state == "h" and p.loop == "altitude"
    assert 0.0 < p.eigenvalue.real < 0.1 and 0.1 < p.eigenvalue.imag < 0.2


def test_analyze_json(capsys):
    assert main(["analyze", "--modes", "3", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert {"eigenvalues", "unstable", "warnings"} <= set(d)
    assert d["unstable"] and d["unstable"][0]["loop"] == "structure"
    assert {"re", "im", "frequency_hz", "damping", "dominant_state", "loop"} == set(
        d["eigenvalues"][0])
    assert any("unstable" in w for w in d["warnings"])
