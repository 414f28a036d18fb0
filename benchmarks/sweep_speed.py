"""How a sweep scales: 16 runs of case 2, serial and on 2 dask workers, in one run.

    python benchmarks/sweep_speed.py [--workers 2] [--t-end 10] [--cold] [--batch N]

The grid is plant.k_e = 20, 30, 50, 100 x controller.k_P = 50, 100, 150, 200 (three of
the k_P are off the presets' point: the controller FMU designs its fast gains and checks
itself for them, and keeps both in $FLEXARM_CACHE).  Both modes start from the same
cache, a fresh folder filled by an untimed serial pass (``--cold``: each mode starts
from an empty one, so the designs are part of the runs).  Prints, for serial and
parallel: the start (the cluster, and the first load of each worker's FMU pair), the
runs' wall time, and per run the median of (run's wall time - its co-simulation loop),
the overhead of reset, re-initialization, validation and summary, as a fraction of the
loop; then the ratio parallel / serial of the runs' wall time, without and with the
start, for one run per dask task and for the sweep's batches (``--batch``, default:
:func:`orchestrator.sweep.batch_size`, four tasks per worker); and the machine's own
ceiling for it: two plain processes, each running half the
grid serially at the same time as the other (no dask), their runs' wall time (the
slower) over the serial runs'.  Not a test: times depend on the machine.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from orchestrator.cli import default_fmu_dir, ensure_fmus  # noqa: E402
from orchestrator.sweep import run_sweep  # noqa: E402

GRID = {"plant.k_e": ["20", "30", "50", "100"], "controller.k_P": ["50", "100", "150", "200"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--t-end", type=float, default=10.0)
    ap.add_argument("--cold", action="store_true",
                    help="each mode starts from an empty design cache")
    ap.add_argument("--batch", type=int, default=None,
                    help="runs per dask task of the batched mode (default: the sweep's)")
    args = ap.parse_args(argv)
    plant, ctrl = (str(p) for p in ensure_fmus(default_fmu_dir(), quiet=True))
    with tempfile.TemporaryDirectory(prefix="flexarm-sweep-speed-") as base:
        return _measure(args, plant, ctrl, base)


def _measure(args, plant: str, ctrl: str, base: str) -> int:
    os.environ["FLEXARM_CACHE"] = base              # the workers inherit it
    if not args.cold:                               # designs and checks, untimed
        run_sweep("case2", GRID, plant, ctrl, 0.1, serial=True)
    result = {}
    for mode, batch in (("serial", None), ("1 a task", 1), ("batched", args.batch)):
        if args.cold:
            os.environ["FLEXARM_CACHE"] = os.path.join(base, mode.replace(" ", "_"))
        timing: dict = {}
        rows = run_sweep("case2", GRID, plant, ctrl, args.t_end, serial=mode == "serial",
                         workers=args.workers, timing=timing, batch=batch)
        bad = [r for r in rows if r["error"]]
        if bad:
            raise SystemExit(f"{len(bad)} runs failed: {bad[0]['error']}")
        over = [(r["wall_time"] - r["loop_time"]) / r["loop_time"] for r in rows]
        loop = statistics.median(r["loop_time"] for r in rows)
        result[mode] = timing
        label = f"{mode} ({timing['batch']} runs a task)" if "batch" in timing else mode
        print(f"{label:8s}: start {timing['startup']:6.2f} s, {len(rows)} runs "
              f"{timing['runs']:6.2f} s; per run: loop {loop * 1e3:5.0f} ms, overhead "
              f"median {statistics.median(over) * 100:4.0f} %, first {over[0] * 100:4.0f} %,"
              f" largest {max(over) * 100:4.0f} % of the loop")
    s = result["serial"]
    for mode in ("1 a task", "batched"):
        p = result[mode]
        print(f"{args.workers} workers / serial, {mode} ({p['batch']} runs a task): runs "
              f"{p['runs'] / s['runs']:.2f}, with the start "
              f"{(p['runs'] + p['startup']) / (s['runs'] + s['startup']):.2f}")
    halves = [{"plant.k_e": GRID["plant.k_e"][i::2], "controller.k_P": GRID["controller.k_P"]}
              for i in (0, 1)]
    import concurrent.futures
    import multiprocessing
    with concurrent.futures.ProcessPoolExecutor(
            2, mp_context=multiprocessing.get_context("spawn")) as ex:
        both = list(ex.map(_serial_runs, halves, [plant] * 2, [ctrl] * 2,
                           [args.t_end] * 2))
    print(f"ceiling, two processes with 8 runs each at once / serial: runs "
          f"{max(both) / s['runs']:.2f} ({both[0]:.2f} s, {both[1]:.2f} s)")
    return 0


def _serial_runs(grid, plant: str, ctrl: str, t_end: float) -> float:
    """The runs' wall time [s] of a serial sweep over ``grid`` in this process."""
    timing: dict = {}
    run_sweep("case2", grid, plant, ctrl, t_end, serial=True, timing=timing)
    return timing["runs"]


if __name__ == "__main__":
    raise SystemExit(main())
