"""Spectral radius of the preset loops over the environments they are designed for.

    python benchmarks/robust_presets.py

For each scheme and each k_e of flexarm.design.K_E_SET: the worst spectral radius of
the sampled closed loop over the task's design points (flexarm.design.path_equilibria,
torque at once, 1 ms and one sample late) with the preset gains, and with the same slow
gains and no fast control.  Prints a markdown table (docs/controller.md quotes it).
"""
from __future__ import annotations

import numpy as np

from flexarm import ArmParams, FlexibleArm
from flexarm.cases import case_params
from flexarm.design import K_E_SET, robust_matrices, spectral_radius
from flexarm.presets import DESIGNED_GAINS


def main() -> int:
    arm = FlexibleArm(ArmParams())
    zero = np.zeros((2, arm.n_delta))
    print("| scheme | " + " | ".join(f"k_e = {k:g}" for k in K_E_SET) + " |")
    print("|---|" + "---|" * len(K_E_SET))
    for case in (1, 2):
        mats, tags = robust_matrices(arm, case_params(case))
        kes = np.array([ke for ke, _ in tags])
        for label, K in (("presets", DESIGNED_GAINS[case]), ("no fast control", (zero, zero))):
            rho = spectral_radius(mats, *K)
            cells = [f"{rho[kes == k].max():.4f}" for k in K_E_SET]
            print(f"| {case}, {label} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
