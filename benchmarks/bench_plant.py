"""Time the plant: one state derivative and 1 s of simulation with RK4 at 1 ms.

    python benchmarks/bench_plant.py [--repeat N]

Prints the median of N repeats. Not a test: numbers depend on the machine.
"""
from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from flexarm import FlexibleArm, Plant, static_equilibrium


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
    ref = Plant(FlexibleArm(plant.arm.params, use_kernel=False), plant.contact,
                use_kernel=False)
    s = static_equilibrium(plant.arm, [0.55, -0.55])
    x = np.r_[s.theta, s.delta, 0.1, -0.2, np.zeros(plant.arm.n_delta)]
    tau = s.tau
    print(f"backend: {plant.backend}")
    t_d = _median_time(lambda: ref.derivative(x, tau), 2000, args.repeat)
    print(f"state derivative, numpy reference        : {t_d * 1e6:9.2f} us")
    if plant.backend == "c":
        # 10,000 RK4 steps in one call: 40,000 derivatives, no Python in the loop
        t_c = _median_time(lambda: plant.advance(x, tau, 1e-4, 10_000), 1, args.repeat)
        print(f"state derivative, compiled kernel        : {t_c / 4e4 * 1e6:9.2f} us")
    for name, p in (("compiled", plant), ("numpy", ref)):
        if name == "compiled" and plant.backend != "c":
            continue
        t_1 = _median_time(lambda: p.advance(x, tau, 1e-3, 1000), 1, args.repeat)
        t_s = _median_time(lambda: p.simulate(x, tau, 1.0, 1e-3), 1, args.repeat)
        print(f"1 s, RK4 at 1 ms, {name:8s} one call     : {t_1 * 1e3:9.2f} ms  "
              f"(real-time factor {1.0 / t_1:.0f})")
        print(f"1 s, RK4 at 1 ms, {name:8s} 1000 calls   : {t_s * 1e3:9.2f} ms  "
              f"(real-time factor {1.0 / t_s:.0f})")


if __name__ == "__main__":
    main()
