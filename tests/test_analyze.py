"""``l1hsv analyze``: the closed loop linearised at trim finds the poles that make the paper's
loops fail (the third bending mode made unstable by the printed pitch loop with 3 modes; the
altitude loop made unstable by an integrating filter)."""

import json
import math
from pathlib import Path
from types import MappingProxyType

import numpy as np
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
    """Measured: +0.07102 +- 223.8j, 35.61 Hz, dominated by xi3_dot (3 modes)."""
    a = analyze(Vehicle.paper(3))
    assert len(a.unstable) == 1
    p = a.unstable[0]
    assert p.eigenvalue.real == pytest.approx(0.071, abs=0.002)
    assert p.frequency_hz == pytest.approx(35.5, abs=0.3)
    assert p.dominant_state == "xi3_dot" and p.loop == "structure"


def test_an_integrating_altitude_filter_is_reported_unstable():
    """D(s) = 0.1/s in the altitude loop (C(0) = 1): a slow pair dominated by h turns unstable
    (measured: +0.0257 +- 0.1305j; with paper-corrected's other loops +0.0487 +- 0.1335j,
    docs/autopilot.md); with the printed 0.1/(s + 0.1) it is stable."""
    ap = load_autopilot()
    d = dict(ap.designs)
    d["altitude"] = d["altitude"].replace(D=([0.1], [1.0, 0.0]))
    a = analyze(autopilot=ap.replace(designs=MappingProxyType(d)))
    assert len(a.unstable) == 1
    p = a.unstable[0]
    assert p.dominant_state == "h" and p.loop == "altitude"
    assert 0.0 < p.eigenvalue.real < 0.1 and 0.1 < p.eigenvalue.imag < 0.2


def test_the_piecewise_law_is_analysed_with_its_estimates_held_and_says_so():
    """Its update is sampled, outside the continuous derivative: the poles are the baseline's
    (they were equal with no word said), and a warning says what was analysed."""
    pw, base = analyze(autopilot="paper-l1-piecewise"), analyze(autopilot="baseline")
    assert sorted(abs(p.eigenvalue) for p in pw.poles) == pytest.approx(
        sorted(abs(p.eigenvalue) for p in base.poles), rel=1e-9)
    assert any("piecewise" in w and "hold the estimates" in w for w in pw.warnings)
    assert not any("piecewise" in w for w in base.warnings + analyze().warnings)


def test_analyze_json(capsys):
    assert main(["analyze", "--modes", "3", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert {"eigenvalues", "unstable", "warnings"} <= set(d)
    assert d["unstable"] and d["unstable"][0]["loop"] == "structure"
    assert {"re", "im", "frequency_hz", "damping", "dominant_state", "loop"} == set(
        d["eigenvalues"][0])
    assert any("unstable" in w for w in d["warnings"])


def test_margins_of_a_textbook_loop():
    """L(s) = 1/(s (s + 1)): gain crossover 0.786 rad/s, phase margin 51.83 deg, no phase
    crossover (infinite gain margin), delay margin 1.151 s."""
    import numpy as np

    from l1hsv.sim.analysis import _margins

    # the closed loop the analysis sees, T = -L/(1 + L) = -1/(s^2 + s + 1)
    A = np.array([[0.0, 1.0], [-1.0, -1.0]])
    B = np.array([[0.0], [1.0]])
    C = np.array([[-1.0, 0.0]])
    m = _margins("textbook", A, B, C, 0.0)
    assert m.crossover_rad_s == pytest.approx(0.7862, rel=1e-3)
    assert m.phase_margin_deg == pytest.approx(51.83, abs=0.05)
    assert m.gain_margin_db == float("inf")
    assert m.delay_margin_s == pytest.approx(1.151, rel=1e-3)


def test_loop_margins_agree_with_python_control():
    """The paper's loops: the direct frequency-response margins equal python-control's
    stability_margins of the same loop transfer (measured: to 4 digits in every loop; pitch
    3.56 dB and 16.7 deg at 58.5 rad/s; the speed loop 0.36 deg at 3.16 rad/s, the
    prediction-error/sigma oscillation of its adaptive law)."""
    import control
    import numpy as np

    from l1hsv.autopilot.synthesis import synthesize
    from l1hsv.scenarios import BUILTIN
    from l1hsv.sim.analysis import loop_margins
    from l1hsv.sim.simulate import closed_loop_jacobian, pack
    from l1hsv.vehicle.linearize import linearize
    from l1hsv.vehicle.trim import trim

    sc = BUILTIN["altitude-step"]
    v, ap = Vehicle.paper(), load_autopilot()
    op = trim(v, speed_m_s=sc.start.speed_m_s, altitude_m=sc.start.altitude_m)
    pk = pack(v, ap, synthesize(ap, op, linearize(op)), op, sc)
    systems = {}
    ours = loop_margins(pk, ["pitch", "gamma", "velocity", "altitude"],
                        *closed_loop_jacobian(pk, with_aux=True), systems=systems)
    for loop, (A, B, C, D) in systems.items():
        L = -control.feedback(control.ss(A, B, C, D), 1)
        gm, pm, _, _, wcp, _ = control.stability_margins(L)
        assert ours[loop].phase_margin_deg == pytest.approx(pm, rel=1e-3), loop
        assert ours[loop].crossover_rad_s == pytest.approx(wcp, rel=1e-3), loop
        assert ours[loop].gain_margin_db == pytest.approx(20 * np.log10(gm), abs=0.01), loop
    a = analyze()
    assert set(a.loops) == {"pitch", "gamma", "velocity", "altitude"}
    p = a.loops["pitch"]
    assert p.gain_margin_db == pytest.approx(3.56, abs=0.05)
    assert p.phase_margin_deg == pytest.approx(16.7, abs=0.2)
    assert p.crossover_rad_s == pytest.approx(58.5, rel=0.01)
    assert a.loops["velocity"].crossover_rad_s == pytest.approx(3.16, rel=0.01)


def test_a_stable_loop_with_a_negative_phase_at_a_resonance_keeps_its_delay_margin():
    """The printed pitch loop with 2 modes is stable but crosses 0 dB three times: 58.3 rad/s
    with +16.8 deg, and twice at the second bending mode (81.2 rad/s, -11 and -41 deg). Its
    delay margin is the least (PM_i mod 360) / w_i, 5.0 ms (it was reported 0 s because the
    least |PM| is negative), and the loop closed through a delay (6th-order Pade) is stable
    just below it and unstable just above it."""
    import control

    from l1hsv.autopilot.synthesis import synthesize
    from l1hsv.scenarios import BUILTIN
    from l1hsv.sim.analysis import loop_margins
    from l1hsv.sim.simulate import closed_loop_jacobian, pack
    from l1hsv.vehicle.linearize import linearize
    from l1hsv.vehicle.trim import trim

    sc = BUILTIN["altitude-step"]
    v, ap = Vehicle.paper(2), load_autopilot()
    op = trim(v, speed_m_s=sc.start.speed_m_s, altitude_m=sc.start.altitude_m)
    pk = pack(v, ap, synthesize(ap, op, linearize(op)), op, sc)
    systems = {}
    m = loop_margins(pk, ["pitch"], *closed_loop_jacobian(pk, with_aux=True),
                     systems=systems)["pitch"]
    assert m.phase_margin_deg < 0 and m.delay_margin_s == pytest.approx(5.0e-3, rel=0.02)
    L = -control.feedback(control.ss(*systems["pitch"]), 1)

    def worst_pole(tau):
        delay = control.ss(control.tf(*control.pade(tau, 6)))
        p = control.poles(control.feedback(L * delay, 1))
        return max(p[np.abs(p) > 1e-6].real)

    assert worst_pole(0.9 * m.delay_margin_s) < 0 < worst_pole(1.1 * m.delay_margin_s)
    assert analyze(Vehicle.paper(2)).unstable == ()


@pytest.mark.parametrize("name, modes, loop", [("baseline", 3, "pitch"),
                                               ("paper-printed", 2, "gamma")])
def test_margins_at_a_lightly_damped_bending_mode_are_found(name, modes, loop):
    """A bending peak damped about 1e-4 is 0.02 rad/s wide at 224 rad/s, where the fixed grid
    had its points 0.65 rad/s apart: the baseline's pitch loop with 3 modes read 4.07 dB and
    40.8 deg at 40.2 rad/s (python-control: -1.71 dB, -14.4 deg at 224 rad/s), and the printed
    gamma loop with 2 modes a delay margin of 0.0973 s, 7 % beyond the 0.0908 s at which the
    loop closed through a delay goes unstable. Measured now: equal to python-control's
    stability_margins to 1e-9 (2e-8 at worst over the shipped autopilots with 1-5
    modes), and the delay margin between the delays (6th-order Pade) at
    which the loop is stable and unstable, 2 % either side."""
    import control

    from l1hsv.autopilot.synthesis import synthesize
    from l1hsv.scenarios import BUILTIN
    from l1hsv.sim.analysis import loop_margins
    from l1hsv.sim.simulate import closed_loop_jacobian, pack
    from l1hsv.vehicle.linearize import linearize
    from l1hsv.vehicle.trim import trim

    sc = BUILTIN["altitude-step"]
    v, ap = Vehicle.paper(modes), load_autopilot(name)
    op = trim(v, speed_m_s=sc.start.speed_m_s, altitude_m=sc.start.altitude_m)
    pk = pack(v, ap, synthesize(ap, op, linearize(op)), op, sc)
    systems = {}
    m = loop_margins(pk, [loop], *closed_loop_jacobian(pk, with_aux=True),
                     systems=systems)[loop]
    L = -control.feedback(control.ss(*systems[loop]), 1)
    gm, pm, _, _, wcp, _ = control.stability_margins(L)
    assert m.phase_margin_deg == pytest.approx(pm, rel=1e-6)
    assert m.crossover_rad_s == pytest.approx(wcp, rel=1e-6)
    assert m.gain_margin_db == pytest.approx(20 * np.log10(gm), rel=1e-6)
    if name == "baseline":
        assert m.crossover_rad_s == pytest.approx(224.08, rel=1e-4) and m.delay_margin_s == 0
        return

    def worst_pole(tau):
        delay = control.ss(control.tf(*control.pade(tau, 6)))
        p = control.poles(control.feedback(L * delay, 1))
        return max(p[np.abs(p) > 1e-6].real)

    assert m.delay_margin_s == pytest.approx(0.0908, rel=1e-3)
    assert worst_pole(0.98 * m.delay_margin_s) < 0 < worst_pole(1.02 * m.delay_margin_s)


def test_a_loop_of_infinite_gain_at_low_frequency_is_analysed():
    """MRAC with 2 modes: its loop gain is so high below 2e-4 rad/s that 1 + T was exactly 0
    (L infinite, NaN phases, a ValueError from inside the margins); 1 + T is now summed
    without the 1. The closed loop is unstable: every delay margin 0."""
    a = analyze(Vehicle.paper(2), "mrac")
    assert a.unstable and set(a.loops) == {"pitch", "gamma", "velocity", "altitude"}
    assert all(m.delay_margin_s == 0.0 for m in a.loops.values())
    assert all(math.isfinite(m.crossover_rad_s) for m in a.loops.values())


def test_a_filter_changed_in_a_file_of_ones_own(capsys):
    """The documented workflow (docs/autopilot.md, "Changing a filter"): the example file is
    paper-corrected with the third notch narrowed (zeta_pole 0.2 -> 0.1). At the nominal
    stiffness it is stable and gives the pitch loop phase back (measured 11.6 against 8.5 deg,
    3 modes); with EI 20 % low it no longer holds the third mode (measured +0.027 1/s)."""
    from pathlib import Path

    f = str(Path(__file__).parents[1] / "examples" / "autopilots" / "narrow_notch.toml")
    ap = load_autopilot(f)
    assert ap.structural_filter.on("q")[0].params == (("frequency_rad_s", 222.8),
                                                      ("zeta_zero", 0.0), ("zeta_pole", 0.1))
    assert ap.designs == load_autopilot("paper-corrected").designs
    assert main(["analyze", "--autopilot", f, "--modes", "3", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["unstable"] == []
    shipped = analyze(Vehicle.paper(3), "paper-corrected").loops["pitch"].phase_margin_deg
    assert d["loops"]["pitch"]["phase_margin_deg"] > shipped + 2.0
    assert main(["analyze", "--autopilot", f, "--modes", "3", "--ei-scale", "0.8",
                 "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert [u["dominant_state"] for u in d["unstable"]] == ["xi3_dot"]


@pytest.mark.parametrize("scale", ["0", "-1", "nan", "9"])
def test_a_bad_stiffness_scale_is_refused_by_name(scale, capsys):
    assert main(["analyze", "--ei-scale", scale]) == 2
    assert "--ei-scale" in capsys.readouterr().err


def test_a_design_file_the_package_does_not_ship_is_refused(tmp_path):
    from l1hsv.errors import ParameterError

    src = (Path(__file__).parents[1] / "examples" / "autopilots" / "narrow_notch.toml")
    f = tmp_path / "a.toml"
    f.write_text(src.read_text().replace("package:paper_corrected_l1.toml",
                                         "package:nothing.toml"))
    with pytest.raises(ParameterError) as exc:
        load_autopilot(f)
    assert exc.value.field == "designs.file" and "paper_corrected_l1.toml" in str(exc.value)


@pytest.mark.parametrize("name", ["paper-l1", "paper-l1-piecewise", "mrac", "baseline"])
def test_every_shipped_autopilot_names_every_state_of_its_closed_loop(name):
    """The analysis names each pole after the state that dominates it: every state of the
    linearised loop has a name, whatever the law (the piecewise law's one-state loops keep
    an unused, zero unmatched-estimate slot)."""
    a = analyze(autopilot=name)
    assert len(a.states) == len(set(a.states))
    assert all(p.dominant_state in a.states for p in a.poles)
    assert 2 * len(a.poles) >= len(a.states)      # one per conjugate pair at least


def test_the_delay_margin_is_the_least_over_every_gain_crossing():
    """The printed flight-path loop crosses 0 dB at 0.120 rad/s (15.9 deg: 2.32 s) and again
    near 12.3 rad/s (54 deg: 0.076 s): its delay margin is the second, the least delay that
    turns any crossing's phase to -180 deg (it was the smallest-PM crossing's alone, 30 times
    too long; and 0.0772 s with the crossing interpolated between grid points: the loop
    closed through a delay is unstable at 0.0770 s)."""
    import math

    m = analyze(autopilot="paper-printed").loops["gamma"]
    assert m.crossover_rad_s == pytest.approx(0.1196, rel=1e-3)
    assert math.radians(m.phase_margin_deg) / m.crossover_rad_s == pytest.approx(2.317, rel=1e-3)
    assert m.delay_margin_s == pytest.approx(0.07638, rel=1e-4)


def test_analyze_json_says_which_autopilot_where_and_which_stiffness(capsys):
    """The header's autopilot, trim point and EI factor were missing from --json (paper-l1 and
    paper-corrected both read controller "l1")."""
    assert main(["analyze", "--autopilot", "paper-corrected", "--ei-scale", "0.8",
                 "--speed", "2400", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["autopilot"] == "paper-corrected" and d["ei_scale"] == 0.8
    assert d["operating_point"]["speed_m_s"] == 2400.0
    assert d["operating_point"]["altitude_ft"] == pytest.approx(85000.0)
    assert len(d["eigenvalues"]) < d["n_states"]          # one of each complex pair


@pytest.mark.parametrize("kw, field", [
    ({"speed_m_s": "x"}, "speed_m_s"), ({"speed_m_s": [2380.0]}, "speed_m_s"),
    ({"altitude_m": "25908"}, "altitude_m"), ({"gamma_rad": None}, "gamma_rad"),
    ({"autopilot": 3}, "autopilot"), ({"vehicle": "paper"}, "vehicle"),
    ({"outer": ["gamma"]}, "outer"),
])
def test_analyze_checks_its_arguments_by_name(kw, field):
    """A string speed raised a ValueError, an autopilot of 3 an AttributeError, and "25908" was
    taken as an altitude (trim itself refuses it)."""
    import l1hsv
    from l1hsv.errors import ParameterError

    with pytest.raises(ParameterError) as e:
        l1hsv.analyze(**kw)
    assert e.value.field == field


def test_a_climb_or_dive_in_air_that_changes_is_said_to_be_no_equilibrium():
    """paper-corrected holding a 3 deg dive in the standard atmosphere diverged at 19.6 s while
    its margins read 1.59 dB / 8.4 deg here, with no word; in frozen air the point holds."""
    import math

    import l1hsv

    dive = l1hsv.analyze(autopilot="paper-corrected", gamma_rad=math.radians(-3.0),
                         outer="gamma")
    said = [w for w in dive.warnings if "no equilibrium" in w]
    assert len(said) == 1 and "2 % per s" in said[0], dive.warnings
    frozen = l1hsv.analyze(autopilot="paper-corrected", gamma_rad=math.radians(-3.0),
                           outer="gamma", atmosphere="frozen")
    assert not any("no equilibrium" in w for w in frozen.warnings)
