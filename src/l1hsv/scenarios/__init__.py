"""Scenarios: the trim point a run starts from and the command signal on each channel.

A :class:`Scenario` names the start (a trim point), the run length, which outer loop closes the
flight path (``outer``: ``"gamma"`` tracks the gamma command; ``"altitude"`` lets the altitude
loop generate the gamma command; the speed loop holds speed in both), the channel the manoeuvre
moves (``primary``) and one command signal per channel (``"gamma"`` [rad], ``"speed"`` [m/s],
``"altitude"`` [m]). Channels left out hold their trim value.

Signals (SI values, absolute unless stated):

- :class:`Hold`: the trim value.
- :class:`Step` ``(t_s, to)``: the trim value, then ``to`` from ``t_s`` on.
- :class:`Ramp` ``(t_start_s, t_end_s, to)``: linear from the trim value to ``to``.
- :class:`Doublet` ``(t_s, amplitude, width_s)``: ``+amplitude`` for ``width_s``, then
  ``-amplitude`` for ``width_s``, then the trim value (amplitude relative to the trim value).
- :class:`Sum` ``(terms)``: the trim value plus the sum of each term's deviation from it.
- :class:`Series` ``(time_s, value)``: a tabulated time series (from CSV, :meth:`Series.from_csv`),
  held at its end values outside its time span.

Each channel compiles to piecewise-linear breakpoints (:meth:`Scenario.breakpoints`) covering
``[0, t_final_s]`` that the compiled loop interpolates. A jump is two breakpoints at the same time;
**the value at a duplicated time is the later one** (the value after the jump), as for
``numpy.searchsorted(..., side="right")``.

:func:`load_scenario` reads the built-in names (:data:`BUILTIN`, the paper's Section V manoeuvres)
or a TOML file with the units in the keys; ``docs/scenarios.md`` gives the format.
"""

from l1hsv.scenarios.files import load_scenario, scenario_from_dict
from l1hsv.scenarios.scenario import BUILTIN, OUTER_MODES, Scenario, Start
from l1hsv.scenarios.signals import (
    CHANNEL_UNIT,
    CHANNELS,
    SIGNAL_TYPES,
    UNITS,
    Doublet,
    Hold,
    Ramp,
    Series,
    Step,
    Sum,
)

__all__ = ["BUILTIN", "CHANNELS", "CHANNEL_UNIT", "OUTER_MODES", "SIGNAL_TYPES", "UNITS",
           "Doublet", "Hold", "Ramp", "Scenario", "Series", "Start", "Step", "Sum",
           "load_scenario", "scenario_from_dict"]
