"""The slow system alone: spectral radius of eqn 13 with the slow law, per contact stiffness.

    python benchmarks/slow_system.py

Tikhonov's theorem, on which the composite design rests (section 3), asks the slow
system (the equivalent rigid arm of eqn 13 under the slow law, eqns 20-21 or 27-31, with
eqn 7) to be stable by itself; u_f then only has to damp the fast one.  For each set of
slow gains this prints the largest modulus of the sampled slow loop's eigenvalues
(flexarm.design.slow_system_eigenvalues) at the goal of case 1 (the tip on the plane at
eqn 25, pressing 5 N) for each k_e of flexarm.design.K_E_SET, and in free space at the
path's start.  Above 1 the slow loop is unstable and the fast action has to stabilize
it.  Prints a markdown table (docs/controller.md quotes it).
"""
from __future__ import annotations

from flexarm import ArmParams, FlexibleArm
from flexarm.design import K_E_SET, DesignPoint, slow_system_eigenvalues
from flexarm.presets import PAPER_SLOW, case_params

#: (label, scheme, slow gains): the paper's, the presets before and the present presets
GAINS = (
    ("scheme 1, paper (k_P 100, k_D 4, k_F 100, k_I 500)", 1, PAPER_SLOW[1]),
    ("scheme 1, previous preset (k_P 150, k_D 4, k_F 0, k_I 15)", 1,
     dict(k_P=150.0, k_D=4.0, k_F=0.0, k_I=15.0)),
    ("scheme 1, preset (k_P 300, k_D 6, k_F 1, k_I 15)", 1, {}),
    ("scheme 2, paper (k_P 100, k_D 22, k_A 0.7813, k_V 13.75)", 2, PAPER_SLOW[2]),
    ("scheme 2, preset (k_P 200, k_D 22, k_A 0.7, k_V 5)", 2, {}),
)


def worst(arm, prm, k_e=None) -> float:
    pt = (DesignPoint((0.55, -0.55), (0.0, 0.0), False) if k_e is None
          else DesignPoint((0.55 + 5.0 / k_e, -0.35), (5.0, 0.0)))
    return float(abs(slow_system_eigenvalues(arm, prm, pt, 50.0 if k_e is None else k_e)).max())


def main() -> int:
    arm = FlexibleArm(ArmParams())
    print("| slow gains | " + " | ".join(f"k_e = {k:g}" for k in K_E_SET) + " | free space |")
    print("|---|" + "---|" * (len(K_E_SET) + 1))
    for label, scheme, gains in GAINS:
        prm = case_params(scheme, **gains)
        cells = [worst(arm, prm, k) for k in K_E_SET] + [worst(arm, prm)]
        print(f"| {label} | " + " | ".join(f"**{c:.4f}**" if c > 1 else f"{c:.4f}"
                                           for c in cells) + " |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
