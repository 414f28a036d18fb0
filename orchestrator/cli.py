"""Command line: ``python -m orchestrator [run|compare|bench] ...``.

    python -m orchestrator                      # run case 1, print where the outputs are
    python -m orchestrator run case2 --set plant.k_e=100 --t-end 8 --out out/stiff
    python -m orchestrator run case1 --no-fast-control
    python -m orchestrator compare case1        # FMUs vs in-process vs high accuracy
    python -m orchestrator bench                # wall time, real-time factors
    python -m orchestrator export-ssp case1     # dist/flexarm_case1.ssp (SSP 1.0)
    python -m orchestrator fmu-env              # environment for C/C++ FMI hosts
    python -m orchestrator build --out DIR      # both FMUs into DIR (flexarm build)
    python -m orchestrator params [plant|controller|arm] [--calculated]   # names, units
    python -m orchestrator design --quick --set arm.m_p=0.3 --out gains.json
    python -m orchestrator sweep case1 --grid plant.k_e=20,50,100 --grid controller.k_F=10,30

Errors (unknown parameter, bad value, failing FMU) end with one line on stderr and a
non-zero exit status: 2 for a run that could not start, 1 for one that stopped early
(its results up to that point are written), 130 for Ctrl-C (what was computed is
written, marked ``"completed": false``).  Output folders are written whole or not at all
(:mod:`orchestrator.outputs`).
"""
from __future__ import annotations

import argparse
import contextlib
import os
import sys
import time
from pathlib import Path
from typing import List, Optional

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
FMU_NAMES = ("FlexArmPlant.fmu", "CompositeController.fmu")


def _checkout() -> bool:
    """Whether this package runs from a source checkout (not an installed copy)."""
    return (ROOT / "build_fmus.py").exists() and (ROOT / "fmus" / "fmi").is_dir()


def default_fmu_dir() -> Path:
    """$FLEXARM_FMU_DIR; else the checkout's dist/; else a cache folder of this version
    and sources ($FLEXARM_CACHE or ~/.cache/flexarm, then fmus/<version>-<digest>)."""
    env = os.environ.get("FLEXARM_FMU_DIR")
    if env:
        return Path(env)
    if _checkout():
        return ROOT / "dist"
    import flexarm
    from flexarm_fmi.build import source_digest
    cache = Path(os.environ.get("FLEXARM_CACHE", Path.home() / ".cache" / "flexarm"))
    return cache / "fmus" / f"{flexarm.__version__}-{source_digest()[:12]}"


def ensure_fmus(fmu_dir: Path, quiet: bool = False, fmi="2") -> tuple[Path, Path]:
    """The two FMUs in fmu_dir (FMI 3.0: in fmu_dir/fmi3), (re)built from the sources
    this package runs from when missing or older than them."""
    from flexarm_fmi.build import build_fmus, source_files

    fmu_dir = Path(fmu_dir) / ("fmi3" if str(fmi) == "3" else "")
    paths = tuple(fmu_dir / n for n in FMU_NAMES)
    newest = max(p.stat().st_mtime for p in source_files())
    if all(p.exists() and p.stat().st_mtime >= newest for p in paths):
        return paths
    if not quiet:
        print(f"building the FMUs into {fmu_dir} ...", file=sys.stderr)
    build_fmus(fmu_dir, fmi=int(fmi))
    return paths


class _Progress:
    """The run's progress for :class:`~orchestrator.outputs.Ticker` (``line()``) and the
    master's callback (``__call__(fraction)``, true when Ctrl-C asks the run to stop)."""

    def __init__(self, t_end: float, interrupt=None):
        self.t_end, self.frac, self.interrupt = t_end, 0.0, interrupt

    def __call__(self, frac: float) -> bool:
        self.frac = frac
        return self.interrupt is not None and self.interrupt.pressed

    def line(self) -> str:
        return f"t = {self.frac * self.t_end:.4g} of {self.t_end:g} s simulated " \
               f"({100 * self.frac:.0f} %)"


def _gains_file(path) -> tuple:
    """(controller parameters fast_gains = 0, K1[i,j], K2[i,j]; the file's content) of a
    gains file written by ``flexarm design --out FILE``."""
    import json
    try:
        data = json.loads(Path(path).read_text())
        K1, K2 = np.array(data["K1"], float), np.array(data["K2"], float)
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"--gains {path}: not a gains file of flexarm design --out "
                         f"({exc})") from None
    if K1.shape != (2, 4) or K2.shape != (2, 4):
        raise ValueError(f"--gains {path}: K1 and K2 must be 2 x 4 (the FMU has 2 modes "
                         "per link)")
    out = {"fast_gains": 0}
    for name, K in (("K1", K1), ("K2", K2)):
        out.update({f"{name}[{i + 1},{j + 1}]": float(K[i, j]) for i in range(2)
                    for j in range(4)})
    return out, data


def _feasible(args, pv: dict, cv: dict, gains=None) -> None:
    """Values that pass their ranges but cannot work, before anything runs
    (:mod:`flexarm.feasibility`, as the FMUs check them at initialization, and a gains
    file against the run: :func:`flexarm.gains.gains_file_mismatch`): ValueError with
    one line for what cannot work, a warning line on stderr for what may not."""
    from flexarm import FlexibleArm, feasibility
    from flexarm.design import at_preset_point
    from flexarm.gains import gains_file_mismatch
    from flexarm.statics import rigid_inverse_kinematics
    from flexarm_fmi import convert

    errors, warnings = [], []
    if gains is not None:
        e, w = gains_file_mismatch(gains, cv)
        errors += [f"--gains {args.gains}: {'; '.join(e)}: refused (design gains for this "
                   "run with flexarm design ... --out FILE)"] if e else []
        warnings += [f"--gains {args.gains}: {m}" for m in w]
    plant = convert.plant(pv)
    arm_c, prm = FlexibleArm(convert.arm_params(cv)), convert.controller_params(cv)
    q0 = convert.plant_initial_state(plant, pv)[:plant.arm.n_q]
    try:                                    # the goal, undeformed (the FMUs: the start)
        q_goal = np.r_[rigid_inverse_kinematics(plant.arm, prm.trajectory.p_goal),
                       np.zeros(plant.arm.n_q - 2)]
        qs = [q0, q_goal]
    except ValueError:
        qs = [q0]
    for e, w in [feasibility.contact_step(plant.arm, plant.contact, float(pv["h_int"]), qs)] \
            + ([] if at_preset_point(arm_c.params, prm) else
               [feasibility.static_torque(arm_c, prm), feasibility.path_demand(arm_c, prm)]):
        errors += e
        warnings += w
    if errors:                               # one line: what cannot work
        raise ValueError("; ".join(errors))
    for w in warnings:
        print(f"warning: {w}", file=sys.stderr)


def _case(args, fast_control=True):
    """(plant parameters, controller parameters, plant values, controller values) of
    the case with the --set overrides, every value checked as the FMUs check it
    (:func:`~orchestrator.scenarios.checked_values`; no model is built).  When the
    controller is off the point its preset fast gains were designed for, a note says
    that it designs its gains (the controller FMU's own default, fast_gains = 5)."""
    from .scenarios import checked_values, model_mismatch, parse_overrides, scenario

    plant_set, ctrl_set = scenario(args.case, fast_control)
    over_p, over_c = parse_overrides(args.set)
    gains = None
    plant_set.update(over_p)
    ctrl_set.update(over_c)
    if getattr(args, "gains", None):
        if "fast_gains" in over_c:
            raise ValueError("--gains and --set controller.fast_gains exclude each other")
        gains_set, gains = _gains_file(args.gains)
        ctrl_set.update(gains_set)
    pv, cv = checked_values(plant_set, ctrl_set)                   # validates first
    _feasible(args, pv, cv, gains)
    differ = model_mismatch(plant_set, ctrl_set)
    if differ:
        print(f"note: {', '.join(differ)} set on one FMU only: the controller's model of "
              "the arm now differs from the plant (arm.NAME=VALUE sets both)",
              file=sys.stderr)
    if cv["fast_gains"] == 5 and cv["fast_control"]:
        from flexarm.gains import off_preset_point
        from flexarm_fmi.convert import arm_params, controller_params
        off = off_preset_point(arm_params(cv), controller_params(cv))
        if off:
            print(f"note: the preset fast gains are designed for the case's parameters "
                  f"({', '.join(off)} differ): the controller designs K1, K2 for these "
                  "(fast_gains = 5, its default; a few seconds, then cached); --set "
                  "controller.fast_gains=1 keeps the presets", file=sys.stderr)
    if ("k_e" in over_p) != ("k_e_nominal" in over_c) and \
            float(pv["k_e"]) != float(cv["k_e_nominal"]):
        print(f"note: the plant's k_e = {pv['k_e']:g} N/m, the controller assumes "
              f"k_e_nominal = {cv['k_e_nominal']:g} N/m for its checks and designs "
              "(env.k_e=VALUE sets both)", file=sys.stderr)
    starts = [f"p_start[{i}]" for i in (1, 2) if pv[f"p_start[{i}]"] != cv[f"p_start[{i}]"]]
    if starts and pv["static_start"]:
        print(f"note: {', '.join(starts)} differ on the plant (where the arm starts) and the "
              "controller (where p_d starts): set both", file=sys.stderr)
    return plant_set, ctrl_set, pv, cv


#: the controller FMU's fast gains and stability figures, published at initialization
_GAINS = tuple(f"{K}[{i},{j}]" for K in ("K1", "K2") for i in (1, 2) for j in (1, 2, 3, 4))
_PUBLISHED = _GAINS + ("rho_goal", "rho_slow")


def _record_columns(disturbed: bool = False) -> int:
    """Columns of a run's record: time and every output of both FMUs (and the plant's
    f_ext[1..2] when a disturbance is applied)."""
    from flexarm_fmi.tables import CONTROLLER_TABLE, PLANT_TABLE
    return 1 + sum(v.causality == "output" for t in (PLANT_TABLE, CONTROLLER_TABLE)
                   for v in t) + (2 if disturbed else 0)


def _prepare(args, fast_control=True):
    """:func:`_case` with the record's size checked against the available memory (one
    line, before anything is made or run)."""
    from .outputs import check_memory

    plant_set, ctrl_set, pv, cv = _case(args, fast_control)
    interval = getattr(args, "output_interval", None) or float(cv["T_s"])
    check_memory(args.t_end, interval,
                 _record_columns(bool(getattr(args, "disturbance", ()))))
    return plant_set, ctrl_set, pv, cv


def _cosim(args, fast_control=True, published=None, interrupt=None, prepared=None):
    """Run the case through the FMUs; returns (result, plant values, controller values
    with the fast gains the controller FMU used as K1[i,j], K2[i,j], fast_gains = 0).
    The record's size is checked against the available memory before anything runs;
    progress goes to stderr (the design at initialization, the run) when it takes more
    than 2 s.  ``published`` (a dict) receives what the controller FMU published at
    initialization (K1, K2, rho_goal, rho_slow) and the parameters given to it
    (``ctrl_set``).  ``interrupt`` (:class:`~orchestrator.outputs.Interrupt`): Ctrl-C
    stops the run at the next sample (the result is ``interrupted``); one during the
    initialization raises :class:`~orchestrator.outputs.Interrupted`.  ``prepared``:
    what :func:`_prepare` returned, if it was called already."""
    from .master import CoSimulation
    from .outputs import Interrupted, Ticker
    from .values import SimulationError

    plant_set, ctrl_set, pv, cv = prepared or _prepare(args, fast_control)
    plant_fmu, ctrl_fmu = ensure_fmus(Path(args.fmu_dir), fmi=args.fmi)
    fg = int(cv["fast_gains"])
    if fg == 5:                              # the FMU's own rule
        from flexarm_fmi.convert import auto_designs
        fg = 4 if auto_designs(cv) else 1
    what = ("designing the fast gains K1, K2 for these parameters (or reading them from "
            "the design cache)" if fg == 4 and fast_control else "initializing the FMUs")
    try:
        with Ticker(f"{args.case}: {what}"):
            sim = CoSimulation(str(plant_fmu), str(ctrl_fmu), plant_set, ctrl_set,
                               h_plant=args.h_plant)
    except (KeyboardInterrupt, SimulationError) as exc:
        if interrupt is not None and interrupt.pressed or isinstance(exc, KeyboardInterrupt):
            raise Interrupted(f"interrupted while {what}: nothing was simulated") from None
        raise
    try:
        got = sim.controller.get(_PUBLISHED)
        if published is not None:
            published.update(got, ctrl_set=ctrl_set)
        cv = dict(cv, **sim.controller.get(("rho_robust", "robust_task")))  # at init
        used = dict(cv, **{k: got[k] for k in _GAINS}, fast_gains=0)
        # bench and compare time the bare loop: no callback there
        bar = _Progress(args.t_end, interrupt) if interrupt is not None else None
        with contextlib.ExitStack() as stack:
            if bar is not None:
                stack.enter_context(Ticker(args.case, bar.line))
                stack.enter_context(interrupt.soft())
            res = sim.run(args.t_end,
                          output_interval=getattr(args, "output_interval", None),
                          progress=bar, disturbance=getattr(args, "disturbance", ()))
    finally:
        sim.free()
    if interrupt is not None and interrupt.pressed and not res.interrupted:
        # the interrupt reached an FMU's Python slave, whose call then failed
        at = res.failed_at if res.failed_at is not None else float(res.time[-1])
        res.error, res.interrupted, res.diverged = f"interrupted at t = {at:.6g} s", \
            True, False
    return res, pv, cv, used


def _write_run(args, res, pv, cv, published, folder, run_id):
    """results.csv, results_units.json, summary.json, the figures and (--animate)
    arm.gif into ``folder``; returns (summary, files written).  A Ctrl-C while they are
    written keeps the files finished so far, summary.json then says so."""
    from .outputs import Ticker
    from .results import controller_record, plot_case, summarize, write_csv, write_summary

    fast = not args.no_fast_control
    over = [item.partition("=")[0].partition(".")[2] for item in args.set
            if item.startswith(("controller.", "arm."))]
    record = controller_record(published["ctrl_set"], cv, published, over, args.gains)
    summary = summarize(res, pv, cv, args.case, record, run_id)
    files = []
    doing = {"now": "results.csv"}
    try:
        with Ticker(f"{args.case}: writing", lambda: doing["now"]):
            csv_path = write_csv(res, folder / "results.csv")
            files += [csv_path, csv_path.with_name("results_units.json"),
                      write_summary(summary, folder / "summary.json")]
            doing["now"] = "the figures"
            files += plot_case(res, folder, args.case, fast, args.set, run_id)
        if args.animate:
            from .animation import animate_arm
            title = args.case + ("" if fast else ", no fast control")
            if args.set:
                from .results import figure_caption
                title += "\n" + figure_caption(args.set, 60)
            if res.error:
                how = "interrupted" if res.interrupted else \
                    "diverged" if res.diverged else "failed"
                title += f", {how} at t = {res.failed_at:.3f} s"
            frame = {"i": 0, "n": 1}

            def progress(i, n):
                frame.update(i=i + 1, n=n)
            doing["now"] = "arm.gif"
            with Ticker(f"{args.case}: drawing arm.gif",
                        lambda: f"frame {frame['i']} of {frame['n']}"):
                files.append(animate_arm(res, pv, folder / "arm.gif", title=title,
                                         progress=progress, comment=f"flexarm run {run_id}"))
    except KeyboardInterrupt:
        for f in folder.iterdir():                       # a file half written goes
            if f not in files:
                f.unlink()
        summary.update(completed=False, interrupted=True,
                       error=(summary["error"] + "; " if summary["error"] else "")
                       + f"interrupted while writing {doing['now']}")
        write_summary(summary, folder / "summary.json")        # small: always there
        if folder / "summary.json" not in files:
            files.append(folder / "summary.json")
    return summary, files


def _check_disturbances(args) -> None:
    """--disturbance items that the run cannot apply, refused before anything is built:
    times off the plant step, a start at or after the run's end."""
    for d in args.disturbance:
        d.steps(args.h_plant)
        if d.t >= args.t_end:
            raise ValueError(f"--disturbance {d.spec()}: it starts at or after the run's end "
                             f"(--t-end {args.t_end:g} s)")


def cmd_run(args) -> int:
    from .outputs import Interrupt, OutputFolder, new_run_id

    out_text = args.out or f"out/{args.case}{'_no_fast' if args.no_fast_control else ''}"
    run_id = new_run_id()
    published: dict = {}
    folder = OutputFolder(out_text)
    folder.check()                                       # before anything runs
    _check_disturbances(args)
    prepared = _prepare(args, not args.no_fast_control)
    with Interrupt() as intr, folder:
        res, pv, cv, _ = _cosim(args, not args.no_fast_control, published, intr, prepared)
        for m in dict.fromkeys(m for m in res.log if "[WARNING]" in m):  # e.g. rho_goal > 1
            name, _, text = m.partition(" [WARNING] ")
            print(f"warning: {name}: {text}", file=sys.stderr)
        summary, files = _write_run(args, res, pv, cv, published, folder.path, run_id)
        folder.commit()
    out = Path(out_text)
    ss = summary["steady_state_last_1s"]
    eq = summary["equilibrium_eqn25"]
    print(f"{args.case}: {res.time[-1]:.3f} s simulated in {res.wall_time:.2f} s "
          f"(real-time factor {summary['real_time_factor']:.0f}); final f = "
          f"{np.round(summary['final']['f'], 4).tolist()} N, p = "
          f"{np.round(summary['final']['p'], 5).tolist()} m; eqn 25: "
          + (f"{np.round(eq['p_inf'], 5).tolist()} m" if eq
             else "none (k_e = 0: the plane exerts no force)")
          + (f"; max errors in the last second: force {ss['max_force_error']:.2e} N, "
             f"position {ss['max_position_error']:.2e} m" if ss else ""))
    for d, r in zip(args.disturbance, summary["disturbance"]):
        if r["peak_force_deviation"] is not None:
            back = (f"{r['recovered_after']:.3f} s after it" if r["recovered_after"]
                    is not None else "not by the end")
            print(f"{d.spec()}: peak deviation from eqn 25 {r['peak_force_deviation']:.3g} N, "
                  f"{r['peak_position_deviation'] * 1e3:.3g} mm; settled again {back}")
    print(f"outputs in {out}/: " + ", ".join(f.name for f in files))
    if summary["interrupted"]:
        print(f"error: {args.case} {summary['error']} (Ctrl-C); what was computed is in "
              f"{out}/, summary.json says \"completed\": false", file=sys.stderr)
        return 130
    if res.error:
        print(f"error: {args.case} {res.error}", file=sys.stderr)
        return 1
    return 0


def cmd_compare(args) -> int:
    from .reference import inprocess_models, run_high_accuracy, run_inprocess

    _check_disturbances(args)
    res, pv, _, used = _cosim(args)
    plant, ctrl, x0 = inprocess_models(pv, used)        # the FMU's gains: no new design
    h_int = float(pv["h_int"])
    if abs(h_int - args.h_plant) > 1e-15:
        print("note: the in-process loop uses the plant's h_int; the co-simulation "
              f"steps the plant at {args.h_plant} s", file=sys.stderr)
    ref = run_inprocess(plant, ctrl, x0, args.t_end, h_int, args.disturbance)
    acc = run_high_accuracy(plant, ctrl, x0, args.t_end, disturbance=args.disturbance,
                            h_int=args.h_plant)
    # the co-simulation records at T_s (the master's default output interval), like ref
    f_co, p_co = res.vector("plant.f", 2), res.vector("plant.p", 2)
    n = min(len(f_co), len(ref.f), len(acc.f))
    if not np.allclose(res.time[:n], ref.t[:n], atol=1e-12):
        raise RuntimeError("co-simulation and reference are not on the same time grid")
    rows = [("FMU co-simulation vs in-process", f_co[:n] - ref.f[:n], p_co[:n] - ref.p[:n]),
            ("in-process (RK4) vs high accuracy", ref.f[:n] - acc.f[:n], ref.p[:n] - acc.p[:n]),
            ("FMU co-simulation vs high accuracy", f_co[:n] - acc.f[:n], p_co[:n] - acc.p[:n])]
    print(f"{args.case}, {ref.t[n - 1]:.3f} s, largest deviations at the {n} samples:")
    for name, df, dp in rows:
        print(f"  {name:36s} force {np.abs(df).max():.3e} N   tip {np.abs(dp).max():.3e} m")
    for r in (res, ref, acc):
        if r.error:
            print(f"error: {r.error}", file=sys.stderr)
            return 1
    return 0


def cmd_bench(args) -> int:
    """Wall time of case 1 three ways, each the best of --repeat runs (timing noise on a
    shared machine only ever adds time)."""
    from .reference import inprocess_models, run_high_accuracy, run_inprocess

    args.case = "case1"
    t_co, t_in, t_acc = [], [], []
    for _ in range(args.repeat):
        res, pv, _, used = _cosim(args)
        t_co.append(res.wall_time)
        plant, ctrl, x0 = inprocess_models(pv, used)
        t0 = time.perf_counter()
        run_inprocess(plant, ctrl, x0, args.t_end, float(pv["h_int"]))
        t_in.append(time.perf_counter() - t0)
    t0 = time.perf_counter()
    run_high_accuracy(plant, ctrl, x0, args.t_end)
    t_acc.append(time.perf_counter() - t0)
    T, co, inp, acc = args.t_end, min(t_co), min(t_in), min(t_acc)
    print(f"case 1, {T:g} s simulated (controller 5 ms, plant 1 ms), best of {args.repeat}:")
    print(f"  {'FMU co-simulation (fmpy)':28s} {co:8.3f} s   real-time factor {T / co:7.1f}")
    print(f"  {'in-process, RK4 1 ms':28s} {inp:8.3f} s   real-time factor {T / inp:7.1f}")
    print(f"  {'high accuracy (DOP853 1e-10)':28s} {acc:8.3f} s   real-time factor "
          f"{T / acc:7.1f}")
    print(f"  co-simulation / in-process: {co / inp:.2f}")
    return 0


def cmd_export_ssp(args) -> int:
    from .ssp import export_ssp

    from .outputs import check_out_file

    # default: beside the FMUs in a checkout (dist/), else in the current folder (never
    # into the installed package's cache of FMUs)
    default = Path(args.fmu_dir) if _checkout() else Path.cwd()
    out = Path(args.out or default / f"flexarm_{args.case}.ssp")
    check_out_file(out)                                  # before anything is built
    plant_set, ctrl_set, _, cv = _case(args, not args.no_fast_control)
    plant_fmu, ctrl_fmu = ensure_fmus(Path(args.fmu_dir), fmi=args.fmi)
    export_ssp(out, plant_fmu, ctrl_fmu, plant_set, ctrl_set, name=f"flexarm_{args.case}",
               h_plant=args.h_plant, T_s=float(cv["T_s"]), stop_time=args.t_end)
    print(out)
    return 0


def cmd_sweep(args) -> int:
    import json

    from .outputs import Interrupt, OutputFolder, Ticker, check_memory, new_run_id
    from .results import _versions, figure_caption
    from .scenarios import parse_overrides
    from .sweep import (SweepInterrupted, need_dask, parse_grid, plot_sweep, run_sweep,
                        write_table, write_units)

    grid = parse_grid(args.grid)
    if not grid:
        raise ValueError("give at least one --grid FMU.NAME=v1,v2,...")
    if args.serial and args.batch is not None:
        raise ValueError("--batch sets the runs per dask task; --serial runs them one "
                         "after another without dask: give one of the two")
    parse_overrides(args.set)                                # names and values, checked
    fixed = dict(item.split("=", 1) for item in args.set)
    if not args.serial:
        need_dask()
    from flexarm_fmi.tables import CONTROLLER_TABLE
    T_s = [float(v) for v in [fixed.get("controller.T_s")] + grid.get("controller.T_s", [])
           if v is not None] or [next(v.start for v in CONTROLLER_TABLE if v.name == "T_s")]
    check_memory(args.t_end, min(T_s), _record_columns(),    # one run per worker at once
                 copies=2 * (1 if args.serial or args.scheduler else args.workers))
    out = args.out or f"out/sweep_{args.case}"
    folder = OutputFolder(out)
    folder.check()                                       # before anything runs
    run_id = new_run_id()
    total = int(np.prod([len(v) for v in grid.values()]))
    state = {"now": f"connecting to {args.scheduler}" if args.scheduler else
             "serial" if args.serial else f"starting {args.workers} local workers"}

    def progress(done, n):
        state["now"] = f"{done} of {n} runs done"

    timing: dict = {}
    with Interrupt() as intr, folder:
        plant_fmu, ctrl_fmu = ensure_fmus(Path(args.fmu_dir), fmi=args.fmi)
        interrupted = False
        try:
            with Ticker(f"sweep {args.case}", lambda: state["now"]):
                rows = run_sweep(args.case, grid, str(plant_fmu), str(ctrl_fmu), args.t_end,
                                 not args.no_fast_control, args.scheduler, args.workers,
                                 args.serial, timing, progress, fixed, args.connect_timeout,
                                 stop=lambda: intr.pressed, batch=args.batch)
        except SweepInterrupted as exc:
            rows, interrupted = exc.rows, True
        path = folder.path
        extra = {"case": args.case, "t_end": args.t_end, "set": args.set,
                 "fast_control": not args.no_fast_control}
        files = [write_table(rows, path / "sweep.csv"),
                 write_units(path / "sweep.units.json", grid, extra)]
        summary = {"run_id": run_id, "command": "sweep", **extra, "grid": grid,
                   "runs": len(rows), "runs_total": total,
                   "completed": not interrupted, "interrupted": interrupted,
                   "versions": _versions()}
        (path / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        files.append(path / "summary.json")
        if rows:
            title = (f"{args.case}{' without u_f' if args.no_fast_control else ''}: "
                     "within 5 % / 2 mm over the last second (o) / not (x)")
            if args.set:
                title += "\n" + figure_caption(args.set, 70)
            files.append(plot_sweep(rows, grid, path / "sweep.png", title, run_id))
        folder.commit()
    shown = [str(Path(out) / f.name) for f in files]
    if interrupted:
        print(f"error: sweep {args.case} interrupted (Ctrl-C) after {len(rows)} of {total} "
              f"runs{'' if args.serial else ' (of the dask tasks that had finished)'}; they "
              f"are in {out}/, summary.json says \"completed\": false", file=sys.stderr)
        return 130
    n_ok = sum(bool(r["within_5pct_2mm"]) for r in rows)
    n_settled = sum(bool(r["settled"]) for r in rows)
    n_err = sum(bool(r["error"]) for r in rows)
    how = "serial" if args.serial else f"dask, cluster ready in {timing['startup']:.1f} s"
    print(f"{len(rows)} runs in {timing['runs']:.2f} s ({how}): {n_settled} settled, "
          f"{n_ok} within 5 % / 2 mm, {len(rows) - n_ok} not ({n_err} stopped with an "
          "error)")
    print(f"outputs: {', '.join(shown)}")
    return 0


def fmu_environment() -> dict:
    """The environment variables that point the FMUs' native layer at this Python
    (FLEXARM_LIBPYTHON is None when this Python has no shared libpython)."""
    from flexarm_fmi.build import python_environment

    env = python_environment()
    return {"FLEXARM_LIBPYTHON": env["libpython"] or None,
            "FLEXARM_PYTHONHOME": env["home"], "FLEXARM_PYTHONPATH": env["pythonpath"]}


def cmd_fmu_env(args) -> int:
    env = fmu_environment()
    if env["FLEXARM_LIBPYTHON"] is None:
        print("error: this Python has no shared libpython (built without "
              "--enable-shared); a C host cannot embed it", file=sys.stderr)
        return 1
    print("# A C/C++ FMI host needs nothing: the FMUs record the Python they were built")
    print("# with.  To run FMUs built elsewhere with this Python, export:")
    for k, v in env.items():
        print(f"export {k}={v}")
    return 0


SELF_CONTAINED_HELP = ("the FMUs also carry numpy and scipy for this Python (about 60 MB "
                       "each): they run where the build environment is not")


def build_into(out, fmus_dir=None, prog: str = "error", self_contained: bool = False,
               fmi: str = "2") -> int:
    """Both FMUs into the folder ``out`` (made if missing; refused, before anything is
    built, when it is a file or cannot be written), from the slave scripts in
    ``fmus_dir`` (default: flexarm_fmi.build's); prints their paths.  ``fmi``: "2" (into
    ``out``), "3" (into ``out``/fmi3) or "both".  Exit status 0, or 2 with one line on
    stderr.  ``flexarm build`` and ``build_fmus.py`` both run this."""
    from flexarm_fmi.build import BuildError, build_fmus

    out = Path(out)
    try:
        if out.exists() and not out.is_dir():
            raise BuildError(f"--out {out}: is a file, not a folder")
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise BuildError(f"--out {out}: cannot be made ({exc.strerror})") from None
        if not os.access(out, os.W_OK | os.X_OK):
            raise BuildError(f"--out {out}: cannot be written")
        editions = {"2": (2,), "3": (3,), "both": (2, 3)}[str(fmi)]
        paths = [p for e in editions
                 for p in build_fmus(out / "fmi3" if e == 3 else out, fmus_dir,
                                     self_contained=self_contained, fmi=e)]
    except BuildError as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return 2
    for f in paths:
        print(f)
    return 0


def cmd_build(args) -> int:
    return build_into(args.out, self_contained=args.self_contained)


def cmd_design(args) -> int:
    """``flexarm design ...``: :func:`flexarm.design.cli.main` (its own options)."""
    from flexarm.design.cli import main as design_main

    return design_main(args.design_argv, prog=f"{_program()} design")


def cmd_params(args) -> int:
    """Every FMU parameter with unit, default, range and description (``arm``: the
    physical parameters both FMUs share); ``--calculated``: every calculated parameter,
    output and input instead, with unit and description."""
    from flexarm.names import PAIRS
    from flexarm_fmi.tables import ARM_VARS, CONTROLLER_TABLE, PLANT_TABLE
    from flexarm_fmi.variables import range_text

    fmus = {"plant": ("FlexArmPlant", PLANT_TABLE), "controller": ("CompositeController",
                                                                    CONTROLLER_TABLE)}
    if args.calculated:                      # the arm's (k, f_n, epsilon, m, d): the plant's
        for fmu, (model, table) in fmus.items():
            if {"arm": "plant"}.get(args.fmu, args.fmu) not in (None, fmu):
                continue
            print(f"{fmu} ({model}): calculated at initialization, outputs and inputs "
                  "(read them from the FMU; not settable):")
            print(f"  {'name':<20} {'unit':<10} {'kind':<20} description")
            for v in table:
                if v.causality != "parameter":
                    print(f"  {v.name:<20} {v.unit or '':<10} {v.causality:<20} "
                          f"{v.description}")
            print()
        return 0
    shown = {"arm": (("arm", "both FMUs", ARM_VARS),)}.get(args.fmu) or tuple(
        (fmu, model, table) for fmu, (model, table) in fmus.items()
        if args.fmu in (None, fmu))
    for fmu, model, table in shown:
        print(f"{fmu} parameters ({model}; set with --set {fmu}.NAME=VALUE"
              + ("" if fmu == "arm" else "; arm.NAME sets a physical parameter on both")
              + "):")
        print(f"  {'name':<20} {'unit':<10} {'default':<12} {'range':<22} description")
        for v in table:
            if v.causality != "parameter":
                continue
            start = str(v.start).lower() if v.type == "Boolean" else repr(v.start)
            print(f"  {v.name:<20} {(v.unit or '') if v.type == 'Real' else '':<10} "
                  f"{start:<12} {range_text(v):<22} {v.description}")
        print()
    if args.fmu is None:
        for both, pair in PAIRS.items():
            print(f"--set {both}=VALUE sets " + " and ".join(
                f"{fmu} {n}" for fmu, n in pair.items()) + " together")
        print("calculated parameters and outputs (k[i], f_n[i], epsilon, rho_goal, "
              "rho_slow, ...): --calculated")
    return 0


class _Parser(argparse.ArgumentParser):
    """Usage errors as one line and exit status 2."""

    def error(self, message):
        self.exit(2, f"error: {message} (see {self.prog} --help)\n")


def _positive(kind):
    def conv(text):
        try:
            x = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not (x > 0 and np.isfinite(x)):
            raise argparse.ArgumentTypeError(f"{text!r} must be positive")
        return x
    conv.__name__ = kind.__name__
    return conv


def _tip_force(text):
    from flexarm.closedloop import TipForce
    try:
        return TipForce.parse(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _program() -> str:
    """How the user called us: ``flexarm`` (the installed command) or ``python -m
    orchestrator``."""
    name = os.path.basename(sys.argv[0]) if sys.argv and sys.argv[0] else ""
    return "flexarm" if name.startswith("flexarm") else "python -m orchestrator"


def build_parser() -> argparse.ArgumentParser:
    import flexarm
    ap = _Parser(prog=_program(),
                 description="Co-simulation of the paper's case studies with the flexarm "
                 "FMUs.")
    ap.add_argument("--version", action="version",
                    version=f"flexarm {flexarm.__version__} (Python "
                            f"{sys.version.split()[0]})")
    sub = ap.add_subparsers(dest="command", parser_class=_Parser)

    def disturbance(p):
        p.add_argument("--disturbance", action="append", default=[], type=_tip_force,
                       metavar="pulse:t=T,dt=DT,fx=FX,fy=FY|step:t=T,fx=FX,fy=FY",
                       help="external force on the tip [N, base frame] from t [s], for "
                       "dt [s] or for good (the plant's input f_ext; times multiples of "
                       "the plant step); repeatable")

    def common(p, case=True):
        if case:
            p.add_argument("case", nargs="?", default="case1", choices=("case1", "case2"))
        p.add_argument("--set", action="append", default=[], metavar="FMU.NAME=VALUE",
                       help="override a parameter, e.g. plant.k_e=100 controller.k_P=50")
        p.add_argument("--t-end", type=_positive(float), default=10.0,
                       help="simulated time [s]")
        p.add_argument("--h-plant", type=_positive(float), default=1e-3,
                       help="plant step [s]; divides the controller's T_s")
        p.add_argument("--fmu-dir", default=None, help="folder of the FMUs (default: "
                       "$FLEXARM_FMU_DIR, the checkout's dist/, or a cache folder)")
        p.add_argument("--fmi", choices=("2", "3"), default="2",
                       help="FMI edition of the FMUs (3: those in FMU_DIR/fmi3)")

    p = sub.add_parser("run", help="run a case study through the FMUs")
    common(p)
    p.add_argument("--no-fast-control", action="store_true", help="slow control only")
    p.add_argument("--out", help="output folder (default out/CASE)")
    p.add_argument("--gains", metavar="FILE",
                   help="fast gains from python -m flexarm.design --out FILE")
    p.add_argument("--animate", action="store_true",
                   help="also write arm.gif: the arm, the plane, the tip trace, the force")
    p.add_argument("--output-interval", type=_positive(float), default=None,
                   help="recording interval [s], a multiple of the plant step (default "
                   "the controller's T_s)")
    disturbance(p)
    p.set_defaults(func=cmd_run)
    p = sub.add_parser("compare", help="co-simulation vs in-process vs high accuracy")
    common(p)
    disturbance(p)
    p.set_defaults(func=cmd_compare)
    p = sub.add_parser("bench", help="time case 1 three ways")
    common(p, case=False)
    p.add_argument("--repeat", type=_positive(int), default=3,
                   help="runs of each; the best is reported")
    p.set_defaults(func=cmd_bench)
    p = sub.add_parser("export-ssp", help="write an SSP 1.0 archive of a case")
    common(p)
    p.add_argument("--no-fast-control", action="store_true", help="slow control only")
    p.add_argument("--out", help="output file (default dist/flexarm_CASE.ssp)")
    p.set_defaults(func=cmd_export_ssp)
    p = sub.add_parser("sweep", help="parameter sweep on dask (processes)")
    common(p)
    p.add_argument("--grid", action="append", default=[], metavar="FMU.NAME=v1,v2,...",
                   help="values of one parameter; every combination is run")
    p.add_argument("--scheduler", help="address of an existing dask.distributed scheduler")
    p.add_argument("--connect-timeout", type=_positive(float), default=5.0, metavar="S",
                   help="seconds to wait for --scheduler to answer (default 5)")
    p.add_argument("--workers", type=_positive(int), default=2,
                   help="local worker processes")
    p.add_argument("--serial", action="store_true", help="no dask: one run after another")
    p.add_argument("--batch", type=_positive(int), default=None, metavar="N",
                   help="runs per dask task (default: the runs spread as four tasks per "
                   "worker; 1: one task a run, the finest progress and Ctrl-C)")
    p.add_argument("--no-fast-control", action="store_true", help="slow control only")
    p.add_argument("--out", help="output folder (default out/sweep_CASE)")
    p.set_defaults(func=cmd_sweep)
    p = sub.add_parser("params", help="list every FMU parameter: unit, default, range")
    p.add_argument("fmu", nargs="?", choices=("plant", "controller", "arm"))
    p.add_argument("--calculated", action="store_true",
                   help="the calculated parameters (k[i], f_n[i], epsilon, rho_goal, "
                   "rho_slow, ...), outputs and inputs, with units")
    p.set_defaults(func=cmd_params, t_end=1.0)
    p = sub.add_parser("design", add_help=False,
                       help="design the fast gains (python -m flexarm.design; the names of "
                       "--set: arm.EI[1]=20, controller.k_P=50)")
    p.set_defaults(func=cmd_design)
    p = sub.add_parser("fmu-env", help="print the environment a C/C++ host needs")
    p.set_defaults(func=cmd_fmu_env, t_end=1.0)
    p = sub.add_parser("build", help="build both FMUs into a folder of your choice")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="where FlexArmPlant.fmu and CompositeController.fmu go")
    p.add_argument("--self-contained", action="store_true", help=SELF_CONTAINED_HELP)
    p.set_defaults(func=cmd_build)
    return ap


def main(argv: Optional[List[str]] = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    ap = build_parser()
    if argv[:1] == ["design"]:                # its options are the design command's
        return cmd_design(argparse.Namespace(design_argv=argv[1:]))
    args = ap.parse_args(argv or ["run", "case1"])
    from .values import SimulationError
    if hasattr(args, "fmu_dir") and args.fmu_dir is None:
        args.fmu_dir = str(default_fmu_dir())
    from .outputs import Interrupted
    try:
        return args.func(args)
    except (SimulationError, ValueError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except Interrupted as exc:
        print(f"error: {exc} (Ctrl-C); no output was written", file=sys.stderr)
        return 130
    except KeyboardInterrupt:
        print("error: interrupted (Ctrl-C); no output was written", file=sys.stderr)
        return 130
    except BrokenPipeError:              # the reader went away (`flexarm params | head`)
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())        # no second error at exit's flush
        return 141                                   # as a shell reports SIGPIPE
