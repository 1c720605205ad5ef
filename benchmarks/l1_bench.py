"""Timing of the L1 library (not a test): compile time apart from run time.

    python benchmarks/l1_bench.py
"""

import time

import numpy as np

from l1hsv.autopilot.l1_designs import paper_l1_designs
from l1hsv.l1 import design_check, l1_deriv_into, l1_norm, l1_step


def timed(label, fn, repeat=3):
    t0 = time.perf_counter()
    fn()
    first = time.perf_counter() - t0
    best = min(_once(fn) for _ in range(repeat))
    print(f"{label:40s} first {first * 1e3:9.2f} ms   warm {best * 1e3:9.3f} ms")


def _once(fn):
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def main():
    designs = paper_l1_designs()
    pitch = designs["pitch"]
    timed("l1_norm 1/(s+1)", lambda: l1_norm(([[-1.0]], [[1.0]], [[1.0]], [[0.0]])))
    for name, d in designs.items():
        timed(f"design_check {name}", lambda d=d: design_check(d))
    p = pitch.pack()
    x = pitch.initial_state([0.01, 0.0])
    out = np.empty_like(x)
    xm = np.array([0.012, 0.001])

    def derivs():
        for _ in range(100_000):
            l1_deriv_into(x, xm, 0.0, p, out)

    timed("100k l1_deriv_into (pitch)", derivs, repeat=2)
    timed("1 l1_step (pitch)", lambda: l1_step(x, xm, 0.0, p, 1e-4))


if __name__ == "__main__":
    main()
