"""The paper's cascaded autopilot as a compiled part of the closed loop.

``config`` loads and validates a configuration (the four L1 designs of ``l1_designs`` plus
every choice the paper leaves open; the shipped ``paper-printed`` (also ``paper-l1``),
``paper-corrected``, ``paper-l1-piecewise``, ``mrac`` and ``baseline``: ``config.SHIPPED``);
``synthesis`` computes each loop's nominal feedback and scaling from the trim linearisation;
``cascade`` owns the packed data, the state layout and the compiled kernel that the engine
composes with the plant (docs/autopilot.md).
"""
