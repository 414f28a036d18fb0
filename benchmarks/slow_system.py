"""The slow system alone: spectral radius of eqn 13 with the slow law, per contact stiffness.

    python benchmarks/slow_system.py [--grid] [--search]

Tikhonov's theorem, on which the composite design rests (section 3), asks the slow
system (the equivalent rigid arm of eqn 13 under the slow law, eqns 20-21 or 27-31, with
eqn 7) to be stable by itself; u_f then only has to damp the fast one.  For each set of
slow gains this prints the largest modulus of the sampled slow loop's eigenvalues
(flexarm.design.slow_system_eigenvalues) at the goal of case 1 (the tip on the plane at
eqn 25, pressing 5 N) for each k_e of flexarm.design.K_E_SET, and in free space at the
path's start.  Above 1 the slow loop is unstable and the fast action has to stabilize
it.  Prints a markdown table (docs/design.md quotes it).

``--grid`` also scans scheme 1's slow gains (k_P 100-300, k_D 4-12, k_I 5-20, k_F 0-1,
192 sets; worst over k_e = 20, 100, 500; about 10 s) and prints the ten best;
``--search`` runs Nelder-Mead on the four gains (log scale, worst over K_E_SET) from the
preset and from three stiffer starts (about a minute each).
"""
from __future__ import annotations

import argparse
import itertools

import numpy as np

from flexarm import ArmParams, ContactParams, FlexibleArm
from flexarm.cases import case_params
from flexarm.design import K_E_SET, DesignPoint, goal_point, slow_system_eigenvalues
from flexarm.presets import PAPER_SLOW

#: (label, scheme, slow gains): the paper's, the presets before and the present presets
GAINS = (
    ("scheme 1, paper (k_P 100, k_D 4, k_F 100, k_I 500)", 1, PAPER_SLOW[1]),
    ("scheme 1, previous preset (k_P 150, k_D 4, k_F 0, k_I 15)", 1,
     dict(k_P=150.0, k_D=4.0, k_F=0.0, k_I=15.0)),
    ("scheme 1, previous preset (k_P 300, k_D 6, k_F 1, k_I 15)", 1, dict(k_D=6.0)),
    ("scheme 1, preset (k_P 300, k_D 8, k_F 1, k_I 15)", 1, {}),
    ("scheme 2, paper (k_P 100, k_D 22, k_A 0.7813, k_V 13.75)", 2, PAPER_SLOW[2]),
    ("scheme 2, previous preset (k_P 200, k_D 22, k_A 0.7, k_V 5)", 2, dict(k_V=5.0)),
    ("scheme 2, preset (k_P 200, k_D 22, k_A 0.7, k_V 7)", 2, {}),
)


def worst(arm, prm, k_e=None) -> float:
    pt = (DesignPoint((0.55, -0.55), (0.0, 0.0), False) if k_e is None
          else goal_point(ContactParams(k_e=k_e), prm.trajectory))
    return float(abs(slow_system_eigenvalues(arm, prm, pt, 50.0 if k_e is None else k_e)).max())


def scheme1_worst(arm, gains, k_e_set) -> float:
    prm = case_params(1, **gains)
    return max(worst(arm, prm, k) for k in k_e_set)


def grid(arm) -> None:
    rows = []
    for k_P, k_D, k_I, k_F in itertools.product((100.0, 150.0, 200.0, 300.0),
                                                (4.0, 6.0, 8.0, 12.0),
                                                (5.0, 10.0, 15.0, 20.0), (0.0, 0.5, 1.0)):
        g = dict(k_P=k_P, k_D=k_D, k_I=k_I, k_F=k_F)
        rows.append((scheme1_worst(arm, g, (20.0, 100.0, 500.0)), g))
    rows.sort(key=lambda r: r[0])
    print(f"\nscheme 1, the ten best of {len(rows)} slow-gain sets (worst over k_e = 20, "
          "100, 500):")
    for r, g in rows[:10]:
        print(f"  {r:.5f}  " + ", ".join(f"{k} {v:g}" for k, v in g.items()))


def search(arm) -> None:
    from scipy.optimize import minimize
    names = ("k_P", "k_D", "k_I", "k_F")

    def f(v):
        try:
            return scheme1_worst(arm, dict(zip(names, np.exp(v))), K_E_SET)
        except (RuntimeError, ValueError, np.linalg.LinAlgError):
            return 2.0
    print("\nscheme 1, Nelder-Mead on (k_P, k_D, k_I, k_F), worst over K_E_SET:")
    for x0 in ((300, 6, 15, 1), (1000, 20, 50, 3), (600, 10, 30, 2), (300, 15, 40, 5)):
        r = minimize(f, np.log(x0), method="Nelder-Mead",
                     options=dict(maxfev=300, xatol=1e-3, fatol=1e-6))
        print(f"  from {x0}: {r.fun:.5f} at " + ", ".join(
            f"{k} {v:.4g}" for k, v in zip(names, np.exp(r.x))), flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grid", action="store_true", help="scan scheme 1's slow gains")
    ap.add_argument("--search", action="store_true", help="Nelder-Mead on scheme 1's")
    args = ap.parse_args(argv)
    arm = FlexibleArm(ArmParams())
    print("| slow gains | " + " | ".join(f"k_e = {k:g}" for k in K_E_SET) + " | free space |")
    print("|---|" + "---|" * (len(K_E_SET) + 1))
    for label, scheme, gains in GAINS:
        prm = case_params(scheme, **gains)
        cells = [worst(arm, prm, k) for k in K_E_SET] + [worst(arm, prm)]
        print(f"| {label} | " + " | ".join(f"**{c:.4f}**" if c > 1 else f"{c:.4f}"
                                           for c in cells) + " |", flush=True)
    if args.grid:
        grid(arm)
    if args.search:
        search(arm)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
