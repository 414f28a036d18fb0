"""Spillover into unmodelled modes: the spectral radius with a 3-mode plant and the
2-mode controller, per damping ratio of the third modes, plane and delay.

    python benchmarks/spillover.py [--zeta 0,0.01,0.02] [--k-e 20,50,500]

The plant has three clamped-mass modes per link, the third damped at ``zeta``
(flexarm.model.with_damping_ratio, first_mode = 3); the controller (each scheme's
presets, flexarm.cases.case_params) models two and measures the first two of each link
(flexarm.design.loop_matrices with ctrl_arm).  For each plane k_e the worst radius of
the sampled loop over the task's nine path points (flexarm.design.path_equilibria) with
the torque applied at once, one 1 ms plant step late and one whole sample late.  Prints
a markdown table (docs/robustness.md quotes it); about a minute.
"""
from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np

from flexarm import ArmParams, FlexibleArm
from flexarm.design import loop_matrices, nominal_plant, path_equilibria, spectral_radius
from flexarm.model import with_damping_ratio

from flexarm.cases import case_params


def worst(case: int, zeta: float, k_e: float) -> list[float]:
    """Worst radius over the path's points per delay (at once, 1 ms, one sample)."""
    prm = case_params(case)
    ap = ArmParams()
    three = replace(ap, link1=replace(ap.link1, n_modes=3, damping=(0.0,) * 3),
                    link2=replace(ap.link2, n_modes=3, damping=(0.0,) * 3))
    plant = nominal_plant(FlexibleArm(with_damping_ratio(three, zeta, first_mode=3)),
                          replace(prm, k_e_nominal=k_e))
    ctrl_arm = FlexibleArm(ap)
    K1, K2 = (np.array(k) for k in ctrl_arm_gains(prm, ctrl_arm))
    tr = prm.trajectory
    steps = int(round(prm.T_s / 1e-3))
    out = []
    for delay in (0, 1, steps):
        pts = path_equilibria(tr.p_start, tr.p_goal, tr.f_goal, plant.contact,
                              delays=(delay,))
        mats = [loop_matrices(plant, prm, pt, ctrl_arm=ctrl_arm) for pt in pts]
        out.append(float(spectral_radius(mats, K1, K2).max()))
    return out


def ctrl_arm_gains(prm, arm):
    """The K1, K2 the controller uses with these parameters."""
    from flexarm.control import CompositeController
    c = CompositeController(arm, prm)
    return c.K1, c.K2


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--zeta", default="0,0.01,0.02")
    ap.add_argument("--k-e", default="20,50,500")
    args = ap.parse_args(argv)
    zetas = [float(v) for v in args.zeta.split(",")]
    kes = [float(v) for v in args.k_e.split(",")]
    head = [f"scheme {c}, k_e = {k:g}" for c in (1, 2) for k in kes]
    print("| zeta_unmodelled | " + " | ".join(head) + " |")
    print("|---|" + "---|" * len(head))
    for z in zetas:
        cells = []
        for c in (1, 2):
            for k in kes:
                r = worst(c, z, k)
                cells.append(" / ".join(f"**{v:.4f}**" if v > 1 else f"{v:.4f}" for v in r))
        print(f"| {z * 100:g} % | " + " | ".join(cells) + " |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
