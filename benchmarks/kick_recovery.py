"""Recovery from large disturbances at the start of case 1 and case 2, per bound on u_f.

    python benchmarks/kick_recovery.py [--shares 0.15,0.25,0.35,0.5,1]

In process (flexarm.closedloop.simulate_closed_loop, 10 s, the new torque one 1 ms plant
step late as under a master that steps the FMUs in parallel, plant k_e = 50 N/m).  The
starts: the zero first sample of a master that starts every connector at 0 (fmpy's
simulate_ssp; case 1 only: scheme 2's slow law is singular at theta_2 = 0) and the
torque held at the limit for 5, 5, 10, 20 ms with signs (-,-), (+,-), (-,-), (+,+);
each for tau_max (20, 20), (20, 10), (10, 10), (30, 30), (20, 8) N m.  A run settles
as in the envelope (flexarm.closedloop.steady_state): over its last second |f - f_d| <
1 % of f_d and the tip within 1 mm of eqn 25's equilibrium.
Prints a markdown table (docs/robustness.md quotes it).
"""
from __future__ import annotations

import argparse

import numpy as np

from flexarm import ArmParams, ContactParams, FlexibleArm, Plant
from flexarm.cases import case_params
from flexarm.closedloop import simulate_closed_loop
from flexarm.control import CompositeController

TAU_MAX = ((20.0, 20.0), (20.0, 10.0), (10.0, 10.0), (30.0, 30.0), (20.0, 8.0))
PULSES = (((-1, -1), 1), ((1, -1), 1), ((-1, -1), 2), ((1, 1), 4))


def settles(plant, prm, start) -> bool:
    m = plant.arm.n_delta
    zero = np.zeros(2)
    kw = (dict(first_inputs=(zero, zero, np.zeros(m), np.zeros(m), zero)) if start == "zero"
          else dict(tau_pulse=(np.multiply(start[0], prm.tau_max), start[1])))
    r = simulate_closed_loop(plant, CompositeController(plant.arm, prm), 10.0, delay=1, **kw)
    s = r.steady_state(plant.contact)
    return s is not None and s.settled


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shares", default="0.15,0.25,0.35,0.5,1",
                    help="values of u_f_share to compare")
    args = ap.parse_args(argv)
    shares = [float(v) for v in args.shares.split(",")]
    arm = FlexibleArm(ArmParams())
    plant = Plant(arm, ContactParams(k_e=50.0))
    print("| u_f_share | case 1 settles | case 2 settles |\n|---|---|---|")
    for share in shares:
        cells = []
        for case in (1, 2):
            starts = (["zero"] if case == 1 else []) + list(PULSES)
            ok = sum(settles(plant, case_params(case, tau_max=tm, u_f_share=share), s)
                     for tm in TAU_MAX for s in starts)
            cells.append(f"{ok} of {len(TAU_MAX) * len(starts)}")
        print(f"| {share:g} | " + " | ".join(cells) + " |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
