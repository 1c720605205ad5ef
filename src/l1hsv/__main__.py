"""``python -m l1hsv``: the command line, as the ``l1hsv`` console script."""

from l1hsv.cli import run

run()
