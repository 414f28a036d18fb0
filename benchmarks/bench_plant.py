"""Time the plant: one state derivative and 1 s of simulation with RK4 at 1 ms.

    python benchmarks/bench_plant.py [--repeat N]

Prints the median of N repeats. Not a test: numbers depend on the machine.
"""
from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from flexarm import Plant, static_equilibrium


def _median_time(fn, number: int, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        times.append((time.perf_counter() - t0) / number)
    return statistics.median(times)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)

    plant = Plant()
    s = static_equilibrium(plant.arm, [0.55, -0.55])
    x = np.r_[s.theta, s.delta, 0.1, -0.2, np.zeros(plant.arm.n_delta)]
    tau = s.tau
    t_d = _median_time(lambda: plant.derivative(x, tau), 2000, args.repeat)
    t_1s = _median_time(lambda: plant.simulate(x, tau, 1.0, 1e-3), 1, args.repeat)
    print(f"state derivative            : {t_d * 1e6:8.2f} us")
    print(f"1 s simulated, RK4 at 1 ms   : {t_1s * 1e3:8.2f} ms  "
          f"(real-time factor {1.0 / t_1s:.1f})")


if __name__ == "__main__":
    main()
