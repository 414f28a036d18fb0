"""The quick design before and after version 2, interleaved in one process, BLAS on one
thread (as flexarm.design runs it); the cache; the designed gains on undamped third
modes; and 20-s runs with designed gains on a plant with three undamped modes per link.

    python benchmarks/design_speed.py [--cases NAME,...] [--no-before] [--parts] [--run]

Per change (told to the controller): the wall time of the quick design with
flexarm.design.QUICK_BEFORE (L-BFGS-B, 4 x 250 evaluations, each delay linearized on
its own) and with QUICK (BFGS, 3 x 60 iterations, shared linearization, batched
objective, the undamped 3-mode points, the objective on each loop's acting part and on
flexarm.design.design_threads() threads; ``--parts``: also on whole loops on one
thread, as until then, and on acting parts on one thread); the worst radius of each
over the quick design's own points (39 in scheme 1, 57 in scheme 2: the same set for both); the worst
radius with one undamped mode more per link in the plant over the task's nine path
points on k_e_nominal, the torque at once / 1 ms late / one sample late
(flexarm.design.unmodelled_matrices), for both and for the presets; and the time of
flexarm.gains.fast_gains with an empty and then a filled cache.  ``--run``: 20-s runs in
process (flexarm.closedloop.simulate_closed_loop) of the plant with three undamped modes
per link and the controller with designed gains (fast_gains = "auto"), the torque at
once: settled (docs/robustness.md's criterion), tip error, largest |u_f| over 6-10 s
and over 16-20 s.  Not a test: times depend on the machine and its load.
"""
from __future__ import annotations

import argparse
import tempfile
import time
from dataclasses import replace

import numpy as np

from flexarm import ArmParams, FlexibleArm, Plant
from flexarm.cases import case_params
from flexarm.closedloop import simulate_closed_loop
from flexarm.design import quick_design, robust_matrices, spectral_radius, unmodelled_matrices
from flexarm.design.optimize import QUICK, QUICK_BEFORE, one_blas_thread
from flexarm.gains import controller_for, fast_gains
from flexarm.params import ContactParams
from flexarm.plant import substeps
from flexarm.presets import DESIGNED_GAINS
from flexarm.trajectory import Trajectory


def _links(ap: ArmParams, **kw) -> ArmParams:
    return replace(ap, link1=replace(ap.link1, **kw), link2=replace(ap.link2, **kw))


#: name -> (arm parameters, controller parameters), each a change told to the controller
CASES = {
    "s1_m_p=0.3": (replace(ArmParams(), m_p=0.3), case_params(1)),
    "s1_k_P=50": (ArmParams(), case_params(1, k_P=50.0)),
    "s1_EI=20": (_links(ArmParams(), EI=20.0), case_params(1)),
    "s1_T_s=0.01": (ArmParams(), case_params(1, T_s=0.01)),
    "s1_goal": (ArmParams(), case_params(1, trajectory=replace(
        Trajectory(), p_goal=(0.55, -0.415), f_goal=(6.43, 0.0)))),   # issue 21's case
    "s2_m_p=0.3": (replace(ArmParams(), m_p=0.3), case_params(2)),
    "s2_EI=5": (_links(ArmParams(), EI=5.0), case_params(2)),
}


def third_modes(arm_params, prm, K1, K2):
    """Worst radius over the path on k_e_nominal with one undamped mode more per link,
    the torque at once, 1 ms late, one sample late: [3]."""
    nsub = substeps(prm.T_s, 1e-3)
    mats, tags = unmodelled_matrices(FlexibleArm(arm_params), prm, (prm.k_e_nominal,),
                                     (0, 1, nsub))
    rho = spectral_radius(mats, K1, K2)
    return [float(max(r for r, t in zip(rho, tags) if t[1].delay == d)) for d in (0, 1, nsub)]


#: --parts: the quick design as before the acting parts and threads (whole loops, one
#: thread: bit for bit DESIGN_VERSION 3 until then), with the acting parts on one
#: thread, and as QUICK runs it (acting parts, design_threads())
PARTS = (("whole loops, 1 thread", QUICK._replace(reduced=False, chunk=0), 1),
         ("acting parts, 1 thread", QUICK, 1))


@one_blas_thread
def compare(name, before: bool, iterations=(), parts=False):
    ap, prm = CASES[name]
    arm = FlexibleArm(ap)
    rows = []
    fewer = tuple((f"{n} iterations", QUICK._replace(iterations=n), None) for n in iterations)
    for label, st, threads in ((("before", QUICK_BEFORE, 1),) if before else ()) \
            + (PARTS if parts else ()) + (("after", QUICK, None),) + fewer:
        t0 = time.perf_counter()
        K1, K2, rho = quick_design(arm, prm, settings=st, threads=threads)
        dt = time.perf_counter() - t0
        rows.append((label, dt, K1, K2))
    # the same point set for both: the quick design's own (without the 3-mode points)
    mats, _ = robust_matrices(arm, prm, quick=True)
    for label, dt, K1, K2 in rows:
        tm = " / ".join(f"{v:.4f}" for v in third_modes(ap, prm, K1, K2))
        print(f"| {name} | {label} | {dt:.1f} s | {spectral_radius(mats, K1, K2).max():.5f} "
              f"| {tm} |", flush=True)
    K1, K2 = (np.array(k) for k in DESIGNED_GAINS[prm.scheme])
    if prm.T_s == 0.005:
        tm = " / ".join(f"{v:.4f}" for v in third_modes(ap, prm, K1, K2))
        print(f"| {name} | presets | | {spectral_radius(mats, K1, K2).max():.5f} | {tm} |",
              flush=True)


def cached(name):
    ap, prm = CASES[name]
    arm = FlexibleArm(ap)
    with tempfile.TemporaryDirectory() as d:
        out = []
        for _ in range(2):
            t0 = time.perf_counter()
            fast_gains(arm, replace(prm, fast_gains="auto"), cache_dir=d)
            out.append(time.perf_counter() - t0)
    print(f"{name}: fast_gains, empty cache {out[0]:.1f} s, filled cache {out[1] * 1e3:.1f} ms")


def run20(name, t_end=20.0):
    ap, prm = CASES[name]
    three = _links(ap, n_modes=3, damping=(0.0,) * 3)
    plant = Plant(FlexibleArm(three), ContactParams(k_e=prm.k_e_nominal))
    with tempfile.TemporaryDirectory() as d:
        ctrl = controller_for(FlexibleArm(ap), replace(prm, fast_gains="auto"), cache_dir=d)
    r = simulate_closed_loop(plant, ctrl, t_end)
    ss = r.steady_state(plant.contact)
    uf = np.abs(r.u_f).max(axis=1)
    mid = (r.t >= 6.0) & (r.t <= 10.0)
    end = r.t >= t_end - 4.0
    print(f"{name}: 20 s, 3 undamped modes per link, designed gains: error {r.error}; "
          f"settled {ss.settled if ss else None}; tip error {ss.position_error * 1e3:.3f} mm, "
          f"force error {ss.force_error:.2e} N; max |u_f| 6-10 s {uf[mid].max():.3f} N m, "
          f"{t_end - 4:g}-{t_end:g} s {uf[end].max():.3f} N m", flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default=",".join(CASES))
    ap.add_argument("--no-before", action="store_true", help="skip QUICK_BEFORE")
    ap.add_argument("--run", action="store_true", help="the 20-s runs (s1_goal, s1_k_P=50)")
    ap.add_argument("--parts", action="store_true",
                    help="also the design on whole loops and on one thread (the speed-up "
                         "of the acting parts and of the threads)")
    ap.add_argument("--iterations", default="", metavar="N,...",
                    help="also the design with N BFGS iterations a stage (QUICK has "
                         f"{QUICK.iterations}): what fewer cost in quality")
    args = ap.parse_args(argv)
    names = [n for n in args.cases.split(",") if n]
    for n in names:
        if n not in CASES:
            ap.error(f"unknown case {n!r} (cases: {', '.join(CASES)})")
    print("| change | design | time | worst radius, quick points | third modes undamped: "
          "at once / 1 ms / one sample late |")
    print("|---|---|---|---|---|")
    for n in names:
        compare(n, not args.no_before,
                tuple(int(v) for v in args.iterations.split(",") if v.strip()), args.parts)
    cached(names[0])
    if args.run:
        for n in ("s1_goal", "s1_k_P=50"):
            run20(n)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
