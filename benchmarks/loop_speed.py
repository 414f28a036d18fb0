"""How far the co-simulation loop is from its floor: case 1 and case 2, measured in one run.

    python benchmarks/loop_speed.py [--repeat N] [--t-end T] [--fmi 2|3]

For each case, interleaved, best of N (timing noise only ever adds time):

- kernel alone: the plant's T s of RK4 at 1 ms in one call of the compiled kernel
  (Plant.advance), with the static torque held: the floor of any loop;
- co-simulation: orchestrator.master.CoSimulation.run (fmpy, controller first, every
  output recorded every 5 ms), as ``python -m orchestrator run`` does;
- lean master: the same FMU instances (fmi2Reset in between) stepped through the
  FMUs' own C functions as directly as the master calls them (the binary's
  fmi2DoStep, fmi2GetReal, fmi2SetReal without argument conversion, no recording, no
  bookkeeping); its final plant outputs are checked equal, bit for bit, to the
  co-simulation's;
- in-process: flexarm.closedloop.simulate_closed_loop on the same models.

Prints each time and the ratios co-simulation / kernel alone, lean master / kernel
alone and co-simulation / in-process.  Not a test: times depend on the machine.
"""
from __future__ import annotations

import argparse
import ctypes
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from orchestrator.cli import default_fmu_dir, ensure_fmus  # noqa: E402
from orchestrator.master import (Connection, CoSimulation, RealBlock,  # noqa: E402
                                 wired_outputs)
from orchestrator.reference import inprocess_models, run_inprocess  # noqa: E402
from orchestrator.scenarios import checked_values, scenario  # noqa: E402


def lean_run(sim: CoSimulation, t_end: float) -> np.ndarray:
    """The co-simulation's loop on the binaries' functions, as the master calls them
    (orchestrator.master's RealBlock and the instances' step_function: the C functions
    called without argument conversion), without recording or the master's
    bookkeeping; returns the plant outputs at t_end (in the order of the plant's output
    names)."""
    h, n_sub = sim.h_plant, sim.n_sub
    p_out = RealBlock(sim.plant, wired_outputs(sim.plant, sim.controller))
    c_out = RealBlock(sim.controller, wired_outputs(sim.controller, sim.plant))
    put_c, put_p = Connection(p_out, sim.controller).put, Connection(c_out, sim.plant).put
    y_p, y_c = np.zeros(len(p_out.names)), np.zeros(len(c_out.names))
    a_p, a_c = ctypes.c_void_p(y_p.ctypes.data), ctypes.c_void_p(y_c.ctypes.data)
    t, T_s, h_p = ctypes.c_double(), ctypes.c_double(n_sub * h), ctypes.c_double(h)
    get_p, get_c = p_out.get, c_out.get
    step_p, step_c = sim.plant.step_function(), sim.controller.step_function()
    n_samples = int(round(t_end / (n_sub * h)))
    for k in range(n_samples):
        i0 = k * n_sub
        t.value = i0 * h
        if get_p(a_p) or put_c(a_p) or step_c(t, T_s, 1) or get_c(a_c) or put_p(a_c):
            raise RuntimeError(f"an FMI call failed at t = {i0 * h}")
        for i in range(i0, i0 + n_sub):
            t.value = i * h
            if step_p(t, h_p, 1):
                raise RuntimeError(f"the plant's doStep failed at t = {i * h}")
    get_p(a_p)
    return y_p[[p_out.names.index(x) for x in sim.plant.names("output")]]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--t-end", type=float, default=10.0)
    ap.add_argument("--fmi", choices=("2", "3"), default="2", help="the FMUs' edition")
    args = ap.parse_args(argv)
    plant_fmu, ctrl_fmu = ensure_fmus(default_fmu_dir(), quiet=True, fmi=args.fmi)
    T = args.t_end
    print(f"FMI {args.fmi}.0, {T:g} s simulated, controller 5 ms, plant 1 ms; best of "
          f"{args.repeat}, interleaved")
    print(f"{'':8s}{'kernel alone':>14s}{'co-simulation':>15s}{'lean master':>13s}"
          f"{'in-process':>12s}   co-sim/kernel  lean/kernel  co-sim/in-process")
    for case in ("case1", "case2"):
        pset, cset = scenario(case)
        pv, cv = checked_values(pset, cset)
        plant, ctrl, x0 = inprocess_models(pv, cv)
        tau = plant.arm.terms(x0[:plant.arm.n_q], np.zeros(plant.arm.n_q)).g[:2]
        sim = CoSimulation(str(plant_fmu), str(ctrl_fmu), pset, cset, h_plant=1e-3)
        times = {k: [] for k in ("kernel", "cosim", "lean", "inproc")}
        try:
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                plant.advance(x0, tau, 1e-3, int(round(T / 1e-3)))
                times["kernel"].append(time.perf_counter() - t0)
                sim.reset(pset, cset)
                res = sim.run(T)
                if res.error:
                    raise RuntimeError(res.error)
                times["cosim"].append(res.wall_time)
                sim.reset(pset, cset)
                t0 = time.perf_counter()
                final = lean_run(sim, T)
                times["lean"].append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                run_inprocess(plant, ctrl, x0, T, 1e-3)
                times["inproc"].append(time.perf_counter() - t0)
            last = np.array([res[f"plant.{x}"][-1] for x in sim.plant.names("output")])
            if not np.array_equal(final, last):
                raise RuntimeError("the lean master's final plant outputs differ from the "
                                   "co-simulation's")
        finally:
            sim.free()
        b = {k: min(v) for k, v in times.items()}
        print(f"{case:8s}{b['kernel'] * 1e3:11.1f} ms{b['cosim'] * 1e3:12.1f} ms"
              f"{b['lean'] * 1e3:10.1f} ms{b['inproc'] * 1e3:9.1f} ms"
              f"   {b['cosim'] / b['kernel']:13.2f}  {b['lean'] / b['kernel']:11.2f}"
              f"  {b['cosim'] / b['inproc']:17.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
