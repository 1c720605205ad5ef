"""Autopilot: the paper's cascaded L1 loops (this package holds their designs for now).

``l1_designs`` loads the four L1 loop designs of the paper (Section IV B-E) from
``data/paper_l1.toml``; ``cli`` provides ``l1hsv design-check``. The autopilot itself is built
in a later issue.
"""
