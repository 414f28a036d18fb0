"""Why do the paper's printed fast gains work in the paper and not here?  Try the likely
differences one at a time and report the spectral radius of the sampled closed loop at
the goal of case 1 and case 2 (flexarm.design.goal_spectral_radius): with the torque
applied at once, and the worst of at once, 1 ms and one sample late; above 1 is
unstable.

    python benchmarks/paper_gains_variants.py        # prints a Markdown table

Variants that change parameters, the reading of the printed matrices or the tip
kinematics of the slow law (ControllerParams.slow_kinematics); De Luca-Siciliano's
truncated closed-form dynamics would need another plant model and is not covered.
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from flexarm import ArmParams, FlexibleArm, LinkParams
from flexarm.cases import case_params
from flexarm.control import CompositeController
from flexarm.design import goal_spectral_radius
from flexarm.presets import PAPER_K1, PAPER_K2


def _damped(arm_prm: ArmParams, zeta: float) -> ArmParams:
    """Modal damping ratio zeta on every mode: D_ij = 2 zeta sqrt(k_ij m_i)."""
    arm = FlexibleArm(arm_prm)
    links = []
    for lk, mo in zip(arm_prm.links, arm.modes):
        d = tuple(2.0 * zeta * math.sqrt(k * lk.mass) for k in mo.k)
        links.append(replace(lk, damping=d))
    return replace(arm_prm, link1=links[0], link2=links[1])


def variants():
    """(name, arm parameters, controller parameters for case c) per variant."""
    base = ArmParams()
    matlab = dict(K1=tuple(tuple(-v for v in row) for row in PAPER_K2),   # on dz_f/dt_f
                  K2=tuple(tuple(-v for v in row) for row in PAPER_K1))   # on z_f
    yield "paper's K1, K2 as eqn 19 (u_f = K1 dz_f/dt_f + K2 z_f)", base, \
        lambda c: case_params(c, paper=True)
    yield "read as MATLAB's LQ: u_f = -(K1 z_f + K2 dz_f/dt_f)", base, \
        lambda c: case_params(c, paper=True, **matlab)
    yield "no fast control (paper's slow gains)", base, \
        lambda c: replace(case_params(c, paper=True), fast_control=False)
    for share in (0.0, 1.0):
        yield f"hub 2 inertia all on the {'stator' if share == 0 else 'rotor'} " \
              f"(J_h2_rotor = {share:g})", replace(base, J_h2_rotor=share), \
            lambda c: case_params(c, paper=True)
    yield "link 1's modal tip inertia from the present data (J_modes_1 computed)", \
        replace(base, J_modes_1=None), lambda c: case_params(c, paper=True)
    yield "10 % modal damping on every mode", _damped(base, 0.10), \
        lambda c: case_params(c, paper=True)
    yield "near continuous-time control (T_s = 0.5 ms)", base, \
        lambda c: replace(case_params(c, paper=True), T_s=5e-4)
    yield "z_s at delta = 0 as printed (z_s_at_state = false)", base, \
        lambda c: replace(case_params(c, paper=True), z_s_at_state=False)
    for kin, what in (("rigid", "rigid kinematics k(theta, 0) in the slow law"),
                      ("first_order", "first-order kinematics k(theta, 0) + J_delta delta")):
        yield what, base, lambda c, kin=kin: replace(case_params(c, paper=True),
                                                     slow_kinematics=kin)
        yield what + ", LQ reading", base, lambda c, kin=kin: replace(
            case_params(c, paper=True, **matlab), slow_kinematics=kin)
    rigid_lq = lambda c: replace(case_params(c, paper=True, **matlab),   # noqa: E731
                                 slow_kinematics="rigid")
    yield "rigid kinematics, LQ reading, 2 % modal damping", _damped(base, 0.02), rigid_lq
    yield "rigid kinematics, LQ reading, 10 % modal damping", _damped(base, 0.10), rigid_lq
    yield "rigid kinematics, LQ reading, T_s = 0.5 ms", base, \
        lambda c: replace(rigid_lq(c), T_s=5e-4)
    yield "designed gains with the default slow gains (reference)", base, \
        lambda c: case_params(c)


def main() -> int:
    print("| variant (paper's slow gains unless said) | case 1: at once / worst | "
          "case 2: at once / worst |")
    print("|---|---|---|")
    for name, arm_prm, ctrl_for in variants():
        arm = FlexibleArm(arm_prm)
        cells = []
        for c in (1, 2):
            rho = goal_spectral_radius(CompositeController(arm, ctrl_for(c)),
                                       h_int=min(1e-3, ctrl_for(c).T_s))
            cells.append(f"{rho[0]:.4f} / {rho.max():.4f}")
        print(f"| {name} | {cells[0]} | {cells[1]} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
