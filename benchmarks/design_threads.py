"""The quick design with BLAS limited to one thread (as flexarm.design runs it) and with
BLAS's own threads, interleaved in one process: run it on a loaded machine, where
threads that wait on each other cost the most.

    python benchmarks/design_threads.py [--repeat N]

Prints the wall time of each design (m_p = 0.3 kg, scheme 1) and the medians.
Not a test: times depend on the machine and its load.
"""
from __future__ import annotations

import argparse
import statistics
import time
from dataclasses import replace

from flexarm import ArmParams, FlexibleArm
from flexarm.cases import case_params
from flexarm.design import quick_design


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args(argv)
    arm = FlexibleArm(replace(ArmParams(), m_p=0.3))
    prm = case_params(1, fast_gains="quick")
    times = {"one BLAS thread": [], "BLAS threads as configured": []}
    for _ in range(args.repeat):
        for label, fn in (("one BLAS thread", quick_design),
                          ("BLAS threads as configured", quick_design.__wrapped__)):
            t0 = time.perf_counter()
            fn(arm, prm)
            times[label].append(time.perf_counter() - t0)
            print(f"{label:28s} {times[label][-1]:6.1f} s", flush=True)
    for label, t in times.items():
        print(f"median, {label:28s} {statistics.median(t):6.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
