"""``python -m l1hsv.cli``: the console entry point."""

from l1hsv.cli import run

run()
