"""Recovery of the settled arm from a pulse of external force at the tip, both schemes.

    python benchmarks/disturbance.py [--forces 1,2,5] [--t 6] [--dt 0.05] [--t-end 10]

In process (flexarm.closedloop.simulate_closed_loop with ``disturbance``: the plant's
input f_ext, the same bits as the FMUs under the orchestrator's master,
tests/test_disturbance.py), the case presets on the default plane (k_e = 50 N/m,
normal x).  Each pulse acts from t for dt on the arm settled at eqn 25's equilibrium:
along -y / +y (tangential, along the plane) and +x / -x (into / away from the plane).
Per scheme: the largest |f - f_inf| [N] and |p - p_inf| [mm] from the pulse on, and the
recovery time [s] from the end of the pulse until the run is settled for good (force
within 1 %, tip within 1 mm: flexarm.closedloop.settled, recovery); "lost" when the run
stops (a link beyond 0.3 of its length, as the plant FMU stops).  Prints a markdown
table (docs/robustness.md quotes it).
"""
from __future__ import annotations

import argparse

from flexarm import ArmParams, ContactParams, FlexibleArm, Plant
from flexarm.cases import case_params
from flexarm.closedloop import TipForce, equilibrium_eqn25, recovery, simulate_closed_loop
from flexarm.control import CompositeController

DIRECTIONS = (("-y", (0.0, -1.0)), ("+y", (0.0, 1.0)), ("+x", (1.0, 0.0)), ("-x", (-1.0, 0.0)))


def cell(plant, ctrl, pulse: TipForce, t_end: float) -> str:
    r = simulate_closed_loop(plant, ctrl, t_end, disturbance=[pulse])
    p_inf, f_inf = equilibrium_eqn25(plant.contact, r.p_d[-1], r.f_d[-1])
    rec = recovery(r.t, r.f, r.p, p_inf, f_inf, pulse.t, pulse.t_end)
    if r.error:
        return f"{rec.peak_force:.3f} / {rec.peak_position * 1e3:.1f} / **lost** at " \
               f"{r.error.split(':')[0].removeprefix('t = ')}"
    back = "not by the end" if rec.time is None else f"{rec.time:.3f}"
    return f"{rec.peak_force:.3f} / {rec.peak_position * 1e3:.1f} / {back}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--forces", default="1,2,5", help="pulse magnitudes [N]")
    ap.add_argument("--t", type=float, default=6.0, help="start of the pulse [s]")
    ap.add_argument("--dt", type=float, default=0.05, help="duration of the pulse [s]")
    ap.add_argument("--t-end", type=float, default=10.0, help="length of each run [s]")
    args = ap.parse_args(argv)
    arm = FlexibleArm(ArmParams())
    plant = Plant(arm, ContactParams())
    ctrls = [CompositeController(arm, case_params(case)) for case in (1, 2)]
    print(f"pulses of {args.dt * 1e3:g} ms from t = {args.t:g} s; per scheme: peak |f - f_inf| "
          "[N] / peak |p - p_inf| [mm] / settled again after [s]\n")
    print("| pulse f_ext [N] | scheme 1 (case 1) | scheme 2 (case 2) |\n|---|---|---|")
    for F in (float(v) for v in args.forces.split(",")):
        for name, (ux, uy) in DIRECTIONS:
            pulse = TipForce(args.t, (F * ux, F * uy), args.dt)
            cells = [cell(plant, c, pulse, args.t_end) for c in ctrls]
            print(f"| {F:g} along {name} | " + " | ".join(cells) + " |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
