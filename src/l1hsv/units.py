"""Unit constants (SI inside; these convert at the edges, e.g. ``altitude_ft * FT``).

The one home of the project's unit constants; free of heavy imports.
"""

from __future__ import annotations

FT = 0.3048  #: m per international foot, exact
KM = 1000.0  #: m per km
DEG = 3.141592653589793 / 180.0  #: rad per degree (math.radians(1))
