"""Where the tip error under a payload mismatch comes from (envelope row "10 % mismatch
m_p"): plant m_p = 0.11 kg, controller 0.1 kg, k_e = 50 N/m, 10-s runs in process.

    python benchmarks/mismatch_tip.py

For each case, at 10 s: the true tip error from eqn 25's point, the tip the controller
computes with its own model, k(theta, delta) with its mode shapes (its regulation error
as it sees it), and the difference of the two (the kinematic error of its mode shapes).
Prints a markdown table (docs/robustness.md quotes it).
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from flexarm import ArmParams, ContactParams, FlexibleArm, Plant
from flexarm.cases import case_params
from flexarm.closedloop import simulate_closed_loop
from flexarm.control import CompositeController


def main() -> int:
    plant_arm, ctrl_arm = FlexibleArm(replace(ArmParams(), m_p=0.11)), FlexibleArm(ArmParams())
    plant = Plant(plant_arm, ContactParams(k_e=50.0))
    goal = np.array([0.65, -0.35])
    print("| case | true tip error y [mm] | as the controller sees it [mm] | its k(theta, delta) "
          "error [mm] |\n|---|---|---|---|")
    for case in (1, 2):
        r = simulate_closed_loop(plant, CompositeController(ctrl_arm, case_params(case)), 10.0)
        x = r.x[-1]
        n = plant_arm.n_q
        p_true = plant.outputs(x)[0]
        p_hat = ctrl_arm.terms(x[:n], np.zeros(n)).p
        print(f"| {case} | {1e3 * (p_true - goal)[1]:.2f} | {1e3 * (p_hat - goal)[1]:.2f} | "
              f"{1e3 * (p_hat - p_true)[1]:.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
