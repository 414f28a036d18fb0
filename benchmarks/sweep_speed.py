"""How a sweep scales: 16 runs of case 2, serial and on 2 dask workers, in one run.

    python benchmarks/sweep_speed.py [--workers 2] [--t-end 10] [--cold] [--batch N]
                                     [--phases]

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
slower) over the serial runs'; and the ceiling of the machine itself: a pure-Python loop
of about 1 s, two processes at once (the slower) over one alone twice.  ``--phases``:
before all that, the median per run of each part of a serial run's overhead (scenario,
validation, fmi2Reset, setting the values, each FMU's initialization, summary) beside
its loop, over the grid three times.  Not a test: times depend on the machine.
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
    ap.add_argument("--phases", action="store_true",
                    help="also the parts of a serial run's overhead")
    args = ap.parse_args(argv)
    plant, ctrl = (str(p) for p in ensure_fmus(default_fmu_dir(), quiet=True))
    with tempfile.TemporaryDirectory(prefix="flexarm-sweep-speed-") as base:
        return _measure(args, plant, ctrl, base)


def _phases(plant: str, ctrl: str, t_end: float) -> None:
    """Print the median per run of each part of a serial run (the steps of
    orchestrator.sweep.run_one, timed one by one) over the grid, three times."""
    import itertools
    import time

    from orchestrator.master import CoSimulation
    from orchestrator.results import summarize
    from orchestrator.scenarios import checked_values, scenario_with

    sim = CoSimulation(plant, ctrl, *scenario_with("case2", {}, True))
    parts: dict = {}

    def timed(name, fn, *a):
        t0 = time.perf_counter()
        out = fn(*a)
        parts.setdefault(name, []).append(time.perf_counter() - t0)
        return out

    try:
        combos = [dict(zip(GRID, v)) for v in itertools.product(*GRID.values())]
        for combo in combos * 3:
            ps, cs = timed("scenario", scenario_with, "case2", combo, True)
            pv, cv = timed("validation", checked_values, ps, cs)
            timed("fmi2Reset (both)", lambda: (sim.plant.reset(), sim.controller.reset()))
            timed("set values (both)", lambda: (sim.plant.set(ps), sim.controller.set(cs)))
            timed("initialize plant", sim.plant.initialize, 0.0)
            timed("initialize controller", sim.controller.initialize, 0.0)
            res = timed("loop", sim.run, t_end)
            timed("summary", summarize, res, pv, cv, "case2")
    finally:
        sim.free()
    loop = statistics.median(parts.pop("loop"))
    med = {k: statistics.median(v) for k, v in parts.items()}
    print(f"phases of a serial run (median of {len(combos) * 3}): loop {loop * 1e3:.1f} ms; "
          + ", ".join(f"{k} {v * 1e3:.2f} ms" for k, v in med.items())
          + f"; overhead in all {sum(med.values()) * 1e3:.2f} ms = "
            f"{sum(med.values()) / loop * 100:.1f} % of the loop")


def _spin(n: int = 12_000_000) -> float:
    """Wall time [s] of a pure-Python loop of n additions."""
    import time

    t0 = time.perf_counter()
    s = 0
    for i in range(n):
        s += i
    return time.perf_counter() - t0


def _measure(args, plant: str, ctrl: str, base: str) -> int:
    os.environ["FLEXARM_CACHE"] = base              # the workers inherit it
    if not args.cold:                               # designs and checks, untimed
        run_sweep("case2", GRID, plant, ctrl, 0.1, serial=True)
    if args.phases:
        _phases(plant, ctrl, args.t_end)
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
        alone = [_spin(), _spin()]
        two = list(ex.map(_spin, [12_000_000] * 2))
    print(f"the machine: a pure-Python loop, two processes at once / one alone twice: "
          f"{max(two) / sum(alone):.2f} ({two[0]:.2f} s, {two[1]:.2f} s at once; "
          f"{alone[0]:.2f} s, {alone[1]:.2f} s alone)")
    return 0


def _serial_runs(grid, plant: str, ctrl: str, t_end: float) -> float:
    """The runs' wall time [s] of a serial sweep over ``grid`` in this process."""
    timing: dict = {}
    run_sweep("case2", grid, plant, ctrl, t_end, serial=True, timing=timing)
    return timing["runs"]


if __name__ == "__main__":
    raise SystemExit(main())
