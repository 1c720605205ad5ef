"""The scenario: the trim point a run starts from, the run length, the outer-loop mode and the
command on each channel; the paper's three manoeuvres (:data:`BUILTIN`). Part of
:mod:`l1hsv.scenarios`."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np

from l1hsv.errors import ParameterError
from l1hsv.scenarios.signals import (
    CHANNELS,
    SIGNAL_TYPES,
    Hold,
    Step,
    _check_channel,
    _eval_right,
    _finite,
)
from l1hsv.units import FT
from l1hsv.vehicle.atmosphere import check_altitude
from l1hsv.vehicle.reference import PAPER_ALTITUDE_FT, PAPER_SPEED_M_S

OUTER_MODES = ("gamma", "altitude")

#: Why ``outer = "altitude"`` starts level: the altitude loop holds h about its trim value, and a
#: climbing trim is no equilibrium of h (h' = V sin gamma*): a 3 deg start with a 3000 ft step
#: climbed to 95,400 ft and fell to 82,700 ft, "moves against the command", status ok.
_CLIMBING_ALTITUDE = ("must be 0 with outer = 'altitude': the altitude loop holds h about its "
                      "trim, and a climbing or descending trim holds no altitude (command the "
                      "climb with outer = 'gamma', or start level)")


@dataclass(frozen=True)
class Start:
    """The trim point a run starts from (SI)."""

    speed_m_s: float
    altitude_m: float
    gamma_rad: float = 0.0

    def __post_init__(self):
        speed = _finite(self.speed_m_s, "start.speed_m_s")
        if speed <= 0.0:
            raise ParameterError("start.speed_m_s", f"must be > 0, got {speed}")
        object.__setattr__(self, "speed_m_s", speed)
        object.__setattr__(self, "altitude_m",
                           check_altitude(_finite(self.altitude_m, "start.altitude_m"),
                                          "start.altitude_m"))
        from l1hsv.vehicle.trim import GAMMA_LIMIT_RAD

        gamma = _finite(self.gamma_rad, "start.gamma_rad")
        if not abs(gamma) < GAMMA_LIMIT_RAD:      # trim's range: a start it can fly from
            raise ParameterError("start.gamma_rad", f"must be strictly between -30 and +30 deg "
                                                    f"(+-0.5236 rad), got {gamma:g} rad "
                                                    f"({math.degrees(gamma):g} deg)")
        object.__setattr__(self, "gamma_rad", gamma)

    def value(self, channel: str) -> float:
        """The trim value of ``channel`` (SI)."""
        return {"gamma": self.gamma_rad, "speed": self.speed_m_s,
                "altitude": self.altitude_m}[_check_channel(channel, "channel")]


#: A time beyond any run [s]: a command that moves only after a scenario's own end still
#: moves (a run longer than the scenario flies it).
_EVER_S = 1e12


@dataclass(frozen=True)
class Scenario:
    """A manoeuvre: start point, run length, outer-loop mode, primary channel, commands.

    ``commands`` maps channel -> signal; channels left out are filled with :class:`Hold`. A
    channel that ``outer`` does not track (altitude under ``outer="gamma"``, gamma under
    ``outer="altitude"``) must hold; ``primary`` must be a tracked channel. Its default (None):
    the one channel commanded to move (away from its trim value, at any time: a step to the trim
    value holds), else the outer loop's channel, as in a scenario file
    (the default had been "gamma" here, and a scenario commanding a speed step alone logged the
    flight-path loop's reference and had no metrics: "the 'gamma' command never moves"). The
    computed value is the field's: ``dataclasses.replace`` with other commands keeps it unless
    given ``primary=None`` again.
    """

    name: str
    start: Start
    commands: Mapping = field(default_factory=dict)
    outer: str = "gamma"
    primary: str | None = None
    t_final_s: float = 400.0
    description: str = field(default="", compare=False)

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name.strip():
            raise ParameterError("name", f"must be a non-empty string, got {self.name!r}")
        if not isinstance(self.start, Start):
            raise ParameterError("start", f"must be a Start, got {self.start!r}")
        t_final = _finite(self.t_final_s, "t_final_s")
        if t_final <= 0.0:
            raise ParameterError("t_final_s", f"must be > 0 s, got {t_final}")
        object.__setattr__(self, "t_final_s", t_final)
        if self.outer not in OUTER_MODES:
            raise ParameterError("outer", f"must be one of {OUTER_MODES}, got {self.outer!r}")
        if self.primary is not None:
            _check_channel(self.primary, "primary")
        if not isinstance(self.commands, Mapping):
            raise ParameterError("commands", "must be a mapping channel -> signal")
        commands = {}
        for channel, signal in self.commands.items():
            _check_channel(channel, f"commands.{channel}")
            if not isinstance(signal, SIGNAL_TYPES):
                raise ParameterError(f"commands.{channel}", f"not a signal: {signal!r}")
            commands[channel] = signal
        for channel in CHANNELS:
            commands.setdefault(channel, Hold())
        untracked = "altitude" if self.outer == "gamma" else "gamma"
        if not isinstance(commands[untracked], Hold):
            raise ParameterError(f"commands.{untracked}",
                                 f"outer = {self.outer!r} does not track {untracked}; it must "
                                 f"hold (use outer = {untracked!r} to command it)")
        object.__setattr__(self, "commands", MappingProxyType(commands))
        # a channel whose command leaves its trim value, at any time (a step to the trim value
        # holds: it had made gamma the primary beside a speed step, and the run had no metrics;
        # a step after the scenario's own end moves in a longer run)
        moving = [ch for ch, sig in commands.items() if not isinstance(sig, Hold) and np.any(
            sig.breakpoints(self.initial_value(ch), _EVER_S)[1] != self.initial_value(ch))]
        if self.primary is None:
            object.__setattr__(self, "primary", moving[0] if len(moving) == 1 else self.outer)
        elif moving and self.primary not in moving:
            # the metrics measure the primary's command change: a held primary beside a moving
            # channel had read "no command change inside the run", no metrics, nothing said
            raise ParameterError("primary", f"{self.primary!r} holds while {moving} moves: the "
                                            f"metrics measure the primary channel's command "
                                            f"change (a held channel's peak deviation is given "
                                            f"beside them); name a moving channel or leave "
                                            f"primary out")
        if self.outer == "altitude" and self.start.gamma_rad != 0.0:
            raise ParameterError("start.gamma_rad", f"{_CLIMBING_ALTITUDE}; got "
                                                    f"{self.start.gamma_rad:g} rad")
        if self.primary == untracked:
            raise ParameterError("primary", f"{self.primary!r} is not tracked with outer = "
                                            f"{self.outer!r}")

    def initial_value(self, channel: str) -> float:
        """The trim value of ``channel`` (SI)."""
        return self.start.value(channel)

    def breakpoints(self, channel: str) -> tuple[np.ndarray, np.ndarray]:
        """``(t, v)``: 1-D float arrays (s, SI) covering ``[0, t_final_s]``, non-decreasing in
        ``t``; a jump is two points at one time and the value there is the later one."""
        _check_channel(channel, "channel")
        t, v = self.commands[channel].breakpoints(self.initial_value(channel), self.t_final_s)
        return np.ascontiguousarray(t, dtype=np.float64), np.ascontiguousarray(v, dtype=np.float64)

    def command(self, channel: str, t) -> np.ndarray:
        """The command on ``channel`` at times ``t`` (the later value at a jump)."""
        tb, vb = self.breakpoints(channel)
        try:
            times = np.atleast_1d(np.asarray(t, dtype=float)).ravel()
        except (TypeError, ValueError):
            raise ParameterError("t", f"must be a time or times in s, got {t!r:.60}") from None
        if not np.all(np.isfinite(times)):       # NaN had given the final value
            raise ParameterError("t", f"must be finite times in s, got {t!r:.60}")
        return np.array([_eval_right(tb, vb, float(x)) for x in times])

    def event_time_s(self, channel: str | None = None) -> float:
        """First time the command on ``channel`` (default ``primary``) leaves its trim value,
        NaN if it never does."""
        channel = self.primary if channel is None else channel
        tb, vb = self.breakpoints(channel)
        v0 = self.initial_value(channel)
        moved = np.flatnonzero(vb != v0)
        if moved.size == 0:
            return math.nan
        i = int(moved[0])
        return float(tb[i]) if i == 0 or tb[i] == tb[i - 1] else float(tb[i - 1])


def lengthened(scenario, t_final_s: float):
    """``scenario`` run for ``t_final_s`` if that is longer than its own ``t_final_s`` (the
    commands go on as the scenario defines them: its breakpoints stop at its own length, so a
    step after it, a ramp through it, are flown and measured only on the longer scenario); the
    scenario itself otherwise. A scenario object of one's own that is not a dataclass cannot be
    extended: :class:`ParameterError` naming ``t_final``."""
    import dataclasses

    if not t_final_s > scenario.t_final_s:
        return scenario
    if not dataclasses.is_dataclass(scenario):
        raise ParameterError("t_final", f"{t_final_s:g} s is longer than the scenario's "
                                        f"t_final_s = {scenario.t_final_s:g} s, and this "
                                        f"scenario object cannot be extended to it")
    return dataclasses.replace(scenario, t_final_s=float(t_final_s))


def _paper_start(speed_m_s: float) -> Start:
    return Start(speed_m_s=speed_m_s, altitude_m=PAPER_ALTITUDE_FT * FT, gamma_rad=0.0)


#: The paper's three manoeuvres (Section V), 400 s each.
BUILTIN: Mapping[str, Scenario] = MappingProxyType({
    "gamma-step": Scenario("gamma-step", _paper_start(PAPER_SPEED_M_S),
                           {"gamma": Step(50.0, math.radians(3.0))},
                           outer="gamma", primary="gamma",
                           description="Flight-path angle step 0 -> 3 deg at 50 s (Fig. 2)"),
    "speed-step": Scenario("speed-step", _paper_start(2400.0), {"speed": Step(50.0, 2500.0)},
                           outer="gamma", primary="speed",
                           description="Speed step 2400 -> 2500 m/s at 50 s (Fig. 3)"),
    "altitude-step": Scenario("altitude-step", _paper_start(PAPER_SPEED_M_S),
                              {"altitude": Step(50.0, 88000.0 * FT)},
                              outer="altitude", primary="altitude",
                              description="Altitude step 85,000 -> 88,000 ft at 50 s (Fig. 4)"),
})

