"""The controller's self-checks at initialization (what the controller FMU publishes as
rho_goal and rho_slow, and the cause it names when a check fails)."""
from __future__ import annotations

from dataclasses import replace
from typing import NamedTuple, Optional

import numpy as np

from ..cases import case_params
from ..control import CompositeController, ControllerParams
from ..params import ArmParams
from ..plant import substeps
from ..presets import DESIGNED_GAINS, PRESET_CHECKS, SLOW
from .linearize import loop_matrices, slow_system_eigenvalues
from .optimize import spectral_radius
from .points import K_E_SET, goal_point, nominal_plant, task_validity

__all__ = ["goal_spectral_radius", "slow_goal_radius", "instability_cause", "SelfChecks",
           "self_checks", "task_check", "at_preset_point"]


class SelfChecks(NamedTuple):
    """What the controller checks about its loop at initialization: ``rho_goal`` (3,)
    (:func:`goal_spectral_radius`), ``rho_slow`` (n,) on the planes ``k_e`` (n,) [N/m]
    (:func:`slow_goal_radius`)."""
    rho_goal: np.ndarray
    rho_slow: np.ndarray
    k_e: np.ndarray


def at_preset_point(arm_params: ArmParams, prm: ControllerParams) -> Optional[int]:
    """The scheme whose preset point this is (the default arm and the case study's
    parameters, hence the designed gains of :data:`flexarm.presets.DESIGNED_GAINS`), or
    None."""
    if prm.scheme in PRESET_CHECKS and arm_params == ArmParams() \
            and prm == case_params(prm.scheme):
        return prm.scheme
    return None


def task_check(arm, prm: ControllerParams, stored: bool = True) -> Optional[str]:
    """:func:`task_validity` of the task on the plane the controller assumes
    (:func:`nominal_plant`); at a preset point the stored result unless ``stored`` is
    false."""
    scheme = at_preset_point(arm.params, prm) if stored else None
    if scheme is not None:
        return PRESET_CHECKS[scheme]["validity"]
    return task_validity(nominal_plant(arm, prm), prm.trajectory)


def self_checks(ctrl: CompositeController, h_int: float = 1e-3,
                stored: bool = True) -> SelfChecks:
    """rho_goal and rho_slow of ``ctrl``; at a preset point (:func:`at_preset_point`,
    the preset gains, h_int = 1 ms) the values stored in
    :data:`flexarm.presets.PRESET_CHECKS` (about 60 ms saved) unless ``stored`` is
    false; tests/test_design.py holds the two equal."""
    scheme = at_preset_point(ctrl.arm.params, ctrl.params) \
        if stored and h_int == 1e-3 else None
    if scheme is not None:
        K1, K2 = DESIGNED_GAINS[scheme]
        if np.array_equal(ctrl.K1, K1) and np.array_equal(ctrl.K2, K2):
            c = PRESET_CHECKS[scheme]
            return SelfChecks(np.array(c["rho_goal"]), np.array(c["rho_slow"]),
                              np.array(c["k_e"]))
    rho_s, kes = slow_goal_radius(ctrl, h_int=h_int)
    return SelfChecks(goal_spectral_radius(ctrl, h_int), rho_s, kes)


def goal_spectral_radius(ctrl: CompositeController, h_int: float = 1e-3) -> np.ndarray:
    """Spectral radius of the sampled closed loop of ``ctrl`` (its own arm model and
    gains, u_f off when ``fast_control`` is false) at the goal equilibrium, with the new
    torque applied at once, one plant step late and one whole sample late: (3,).

    The controller needs no model of the environment; for this check it assumes
    :func:`flexarm.design.nominal_plant` (eqn 25: the tip rests at p_goal + f_goal /
    k_e_nominal); with f_goal = 0 the goal is a point in free space.  The plant takes
    the RK4 steps of :func:`flexarm.closedloop.sample_steps` (T_s, h_int [s]) per
    sample."""
    prm = ctrl.params
    nsub = substeps(prm.T_s, h_int)
    plant = nominal_plant(ctrl.arm, prm)
    pt = goal_point(plant.contact, prm.trajectory)
    m = ctrl.arm.n_delta
    K1, K2 = (ctrl.K1, ctrl.K2) if prm.fast_control else (np.zeros((2, m)), np.zeros((2, m)))
    return np.array([spectral_radius([loop_matrices(plant, prm, pt._replace(delay=d), h_int)],
                                     K1, K2)[0] for d in (0, 1, nsub)])


def slow_goal_radius(ctrl: CompositeController, k_e_set=(min(K_E_SET), max(K_E_SET)),
                     h_int: float = 1e-3):
    """The slow system alone (:func:`flexarm.design.slow_system_eigenvalues`) at the
    goal of ``ctrl``'s task, on the plane it assumes (:func:`flexarm.design.nominal_plant`)
    with k_e_nominal and each stiffness of ``k_e_set`` [N/m] (default the extremes of
    K_E_SET, 20 and 500: the force integral is slowest on the softest plane and least
    damped on the stiffest; in free space when f_goal = 0).  A plane on which the goal's
    equilibrium lies beyond the arm's reach (a large f_goal on a soft plane) is left
    out, as in :func:`flexarm.design.robust_matrices`, except k_e_nominal's.  Returns
    (rho, k_e): the spectral radius on each plane evaluated (n,) and their stiffnesses
    (n,) [N/m]."""
    prm = ctrl.params
    kes = list(dict.fromkeys([float(prm.k_e_nominal)] + [float(k) for k in k_e_set]))
    if not np.any(prm.trajectory.f_goal):
        kes = kes[:1]
    rho, done = [], []
    for ke in kes:
        plane = nominal_plant(ctrl.arm, replace(prm, k_e_nominal=ke)).contact
        pt = goal_point(plane, prm.trajectory)
        try:
            lam = slow_system_eigenvalues(ctrl.arm, prm, pt, ke, h_int, contact=plane)
        except (RuntimeError, ValueError):
            if ke == prm.k_e_nominal:
                raise
            continue                    # the tip would rest beyond the arm's reach
        rho.append(float(np.abs(lam).max()))
        done.append(ke)
    return np.array(rho), np.array(done)


def instability_cause(prm: ControllerParams) -> str:
    """Why a loop with controller parameters ``prm`` may be unstable, and what to do."""
    if not prm.fast_control:
        return ("fast control is off: the slow law alone is unstable on this arm (the first "
                "flexible modes are inside its band); turn fast_control on")
    if prm.fast_gains == "paper":
        return ("the paper's printed K1, K2 do not stabilize this model (docs/controller.md); "
                "use fast_gains = 1 (designed)")
    if prm.fast_gains == "lq" or prm.K1 is not None:
        return ("these fast gains (LQ on eqn 15 or given K1, K2) do not stabilize the sampled "
                "loop; design gains with fast_gains = 4 or flexarm design --quick")
    preset = SLOW[prm.scheme]
    changed = [f"{k} = {getattr(prm, k):g} (preset {v:g})" for k, v in preset.items()
               if getattr(prm, k) != v]
    if changed:
        return (f"the designed K1, K2 are for scheme {prm.scheme}'s preset slow gains, not "
                f"for {', '.join(changed)}; design gains for these with fast_gains = 4 or "
                f"flexarm design --quick --scheme {prm.scheme} " + " ".join(
                    f"--set controller.{k}={getattr(prm, k):g}" for k in preset
                    if getattr(prm, k) != preset[k]))
    return ("the designed K1, K2 do not cover this task, arm or environment (goal, payload, "
            "k_e_nominal, T_s); design gains for it with fast_gains = 4 or flexarm "
            "design --quick")
