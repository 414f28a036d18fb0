"""How much faster the compiled plant kernel integrates than the numpy reference path.

    python benchmarks/kernel_speedup.py [--rounds 5] [--steps 200]

Times ``Plant.advance(x, tau, 1e-3, steps)`` (RK4 at 1 ms, tau held) on the compiled
kernel (``use_kernel=True``) and on the numpy reference (``use_kernel=False``),
interleaved round by round so that a load on the machine hits both alike, from a moving
state near case 1's static start.  Prints the time per RK4 step of each and the ratio
numpy / compiled per round, and the ratio of the best times (timing noise only adds).
Not a test: the figures depend on the
machine (the README quotes them).
"""
from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from flexarm import FlexibleArm, Plant, static_equilibrium


def _time(plant: Plant, x, tau, steps: int) -> float:
    """Wall time [s] of one RK4 step of 1 ms, over ``steps`` steps in one call."""
    t0 = time.perf_counter()
    plant.advance(x, tau, 1e-3, steps)
    return (time.perf_counter() - t0) / steps


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--steps", type=int, default=200, help="RK4 steps per timed call")
    args = ap.parse_args(argv)

    fast = Plant()
    if fast.backend != "c":
        print("no compiled kernel (FLEXARM_KERNEL=python or no C compiler): nothing to compare")
        return 1
    ref = Plant(FlexibleArm(fast.arm.params, use_kernel=False), fast.contact,
                use_kernel=False)
    s = static_equilibrium(fast.arm, [0.55, -0.55])
    x = np.r_[s.theta, s.delta, 0.1, -0.2, np.zeros(fast.arm.n_delta)]
    tau = np.asarray(s.tau, dtype=float)
    _time(fast, x, tau, 10), _time(ref, x, tau, 10)             # warm up
    ratios, best_c, best_n = [], float("inf"), float("inf")
    print("| round | compiled [us/step] | numpy [us/step] | numpy / compiled |")
    print("|---|---|---|---|")
    for r in range(args.rounds):
        t_c = _time(fast, x, tau, args.steps * 20)               # same wall time order
        t_n = _time(ref, x, tau, args.steps)
        ratios.append(t_n / t_c)
        best_c, best_n = min(best_c, t_c), min(best_n, t_n)
        print(f"| {r + 1} | {t_c * 1e6:.2f} | {t_n * 1e6:.1f} | {t_n / t_c:.0f} |")
    print(f"median of the rounds, numpy / compiled: {statistics.median(ratios):.0f}")
    print(f"best times: compiled {best_c * 1e6:.2f} us, numpy {best_n * 1e6:.1f} us per "
          f"RK4 step; numpy / compiled {best_n / best_c:.0f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
