"""Unit constants (SI inside; these convert at the edges, e.g. ``altitude_ft * FT``).

Kept free of heavy imports: the figure worker process (:mod:`l1hsv._figure_worker`) imports it.
"""

from __future__ import annotations

FT = 0.3048  #: m per international foot, exact
