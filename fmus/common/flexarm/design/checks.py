"""The controller's self-checks at initialization (what the controller FMU publishes as
rho_goal, rho_slow, rho_robust and robust_task, and the cause it names when a check
fails)."""
from __future__ import annotations

from dataclasses import replace
from typing import Dict, List, NamedTuple, Optional

import numpy as np

from ..cases import case_params
from ..control import CompositeController, ControllerParams
from ..params import ArmParams
from ..plant import substeps
from ..presets import DESIGNED_GAINS, PRESET_CHECKS, ROBUST_TASK_TAIL, SLOW
from .linearize import loop_matrices, slow_system_eigenvalues
from .optimize import spectral_radius
from .points import K_E_SET, goal_point, nominal_plant, path_equilibria, task_validity

__all__ = ["goal_spectral_radius", "slow_goal_radius", "instability_cause", "SelfChecks",
           "self_checks", "task_check", "at_preset_point", "MODEL_ERROR", "CORNERS",
           "UNCERTAINTY_SET", "ROBUST_AT_PRESETS", "perturbed_arm", "draw_model_errors", "model_error_radius",
           "robust_radius", "ROBUST_TASK_TAIL", "ROBUST_TASK_AT_PRESETS", "MODEL_ITSELF",
           "LostRun", "robust_task",
           "checks_for"]

#: The model error the controller is declared to tolerate: each arm parameter of the
#: plant may differ from the controller's model by an independent factor in
#: 1 +- bound (ArmParams / LinkParams field names; ``link1.rho`` is link 1's density).
#: Masses, inertias, densities, EI, hub values, payload 10 %, lengths 2 %.
MODEL_ERROR: Dict[str, float] = {
    "link1.rho": 0.1, "link2.rho": 0.1, "link1.EI": 0.1, "link2.EI": 0.1,
    "link1.length": 0.02, "link2.length": 0.02, "m_h1": 0.1, "m_h2": 0.1, "J_h1": 0.1,
    "J_h2": 0.1, "J_h2_rotor": 0.1, "m_p": 0.1, "J_p": 0.1, "J_modes_1": 0.1}

#: Corners of the MODEL_ERROR box that hurt the presets before the robust design
#: (issue 21): factors per parameter (others 1).
CORNERS: Dict[str, Dict[str, float]] = {
    "rho_1 -10 %, rho_2 +10 %": {"link1.rho": 0.9, "link2.rho": 1.1},
    "everything -10 %": {k: 1.0 - b for k, b in MODEL_ERROR.items()},
    "everything +10 %": {k: 1.0 + b for k, b in MODEL_ERROR.items()},
}

#: The small fixed set of perturbed plants over which the controller computes its
#: robustness margin rho_robust (:func:`robust_radius`): the link densities 10 % apart
#: both ways, which move link 1's first mode in contact (the mode that goes unstable
#: under a wrong model, docs/robustness.md) the most of the CORNERS; everything -10 %
#: or +10 % scales masses and stiffnesses together and moves it little.
UNCERTAINTY_SET: Dict[str, Dict[str, float]] = {
    "rho_1 -10 %, rho_2 +10 %": CORNERS["rho_1 -10 %, rho_2 +10 %"],
    "rho_1 +10 %, rho_2 -10 %": {"link1.rho": 1.1, "link2.rho": 0.9},
}


#: rho_robust (:func:`robust_radius`) at each scheme's preset point with the presets'
#: gains (DESIGNED_GAINS), stored as PRESET_CHECKS stores the other checks (about 0.15 s
#: saved at every default initialization); tests/test_robust.py recomputes them.
ROBUST_AT_PRESETS = {1: 0.9967575213455099, 2: 0.9906702205056378}

#: how :func:`robust_task` names the controller's own, unperturbed model
MODEL_ITSELF = "the model itself"


class LostRun(NamedTuple):
    """A run of :func:`robust_task` that did not go through: on ``plant``
    (:data:`MODEL_ITSELF` or a key of :data:`UNCERTAINTY_SET`), stopped by ``why`` (the
    run's error, or why it could not start); printed as "plant: why"."""
    plant: str
    why: str

    def __str__(self) -> str:
        return f"{self.plant}: {self.why}"


#: :func:`robust_task` at each scheme's preset point with the presets' gains: every run
#: of the task on UNCERTAINTY_SET's plants goes through (tests/test_robust.py recomputes)
ROBUST_TASK_AT_PRESETS: Dict[int, Optional[LostRun]] = {1: None, 2: None}


def perturbed_arm(params: ArmParams, factors: Dict[str, float]) -> ArmParams:
    """``params`` with each field named in ``factors`` (a key of :data:`MODEL_ERROR`)
    multiplied by its factor [-]; J_modes_1 = None stays None."""
    top = {k: v for k, v in factors.items() if "." not in k}
    out = replace(params, **{k: getattr(params, k) * v for k, v in top.items()
                             if getattr(params, k) is not None})
    for link in ("link1", "link2"):
        sub = {k.split(".", 1)[1]: v for k, v in factors.items() if k.startswith(link + ".")}
        if sub:
            lp = getattr(out, link)
            out = replace(out, **{link: replace(lp, **{k: getattr(lp, k) * v
                                                       for k, v in sub.items()})})
    return out


def draw_model_errors(n: int, seed: int = 21) -> List[Dict[str, float]]:
    """``n`` plants' factors, every parameter of :data:`MODEL_ERROR` independently
    uniform in 1 +- its bound, from numpy's default generator with ``seed``."""
    rng = np.random.default_rng(seed)
    return [{k: float(1.0 + b * rng.uniform(-1.0, 1.0)) for k, b in MODEL_ERROR.items()}
            for _ in range(n)]


def model_error_radius(ctrl: CompositeController, plant_params: ArmParams,
                       k_e: Optional[float] = None, delays=(0,), h_int: float = 1e-3):
    """Spectral radius of the sampled loop of ``ctrl`` (its own arm model, gains and
    task) on a plant with the arm ``plant_params``, linearized at the task's start
    (the goal's force at the path's start, eqn 25) and at its goal, on the plane the
    controller assumes (:func:`nominal_plant`; ``k_e`` [N/m] replaces k_e_nominal),
    worst over ``delays`` (plant steps): (2,), start and goal."""
    from ..model import FlexibleArm
    from ..plant import Plant
    prm = ctrl.params
    nominal = nominal_plant(ctrl.arm, prm if k_e is None else replace(prm, k_e_nominal=k_e))
    plant = Plant(FlexibleArm(plant_params), nominal.contact)
    tr = prm.trajectory
    pts = path_equilibria(tr.p_start, tr.p_goal, tr.f_goal, plant.contact, delays=(0,))
    m = ctrl.arm.n_delta
    K1, K2 = (ctrl.K1, ctrl.K2) if prm.fast_control else (np.zeros((2, m)),) * 2
    return np.array([max(spectral_radius([loop_matrices(plant, prm, pt._replace(delay=d),
                                                        h_int, ctrl_arm=ctrl.arm)],
                                         K1, K2)[0] for d in delays)
                     for pt in (pts[0], pts[4])])


def robust_radius(ctrl: CompositeController, h_int: float = 1e-3,
                  stored: bool = True) -> float:
    """rho_robust: the worst :func:`model_error_radius` (start and goal, the torque at
    once) over :data:`UNCERTAINTY_SET`, the controller's arm perturbed by each set of
    factors: the margin the controller declares against a wrong model of +-10 %
    (:data:`MODEL_ERROR`); above 1 some plant inside the set is unstable.  At a preset
    point with the preset gains (:func:`at_preset_point`, h_int = 1 ms) the value of
    :data:`ROBUST_AT_PRESETS` unless ``stored`` is false (tests/test_robust.py holds the
    two equal)."""
    scheme = _stored_point(ctrl, h_int) if stored else None
    if scheme is not None:
        return ROBUST_AT_PRESETS[scheme]
    return float(max(model_error_radius(ctrl, perturbed_arm(ctrl.arm.params, f),
                                        h_int=h_int).max()
                     for f in UNCERTAINTY_SET.values()))


def robust_task(ctrl: CompositeController, h_int: float = 1e-3,
                 stored: bool = True) -> Optional[LostRun]:
    """The task run in process (:func:`flexarm.closedloop.simulate_closed_loop`) on the
    controller's own model and then on each plant of :data:`UNCERTAINTY_SET` (its arm
    perturbed), on the plane it assumes (:func:`nominal_plant`), from each plant's own
    static start, for max(t_move, t_force) + :data:`ROBUST_TASK_TAIL` s, plant steps of
    ``h_int`` [s]: None when every run goes through, else the first that did not
    (:class:`LostRun`: its plant and what stopped it, e.g. ``"rho_1 -10 %, rho_2 +10 %:
    t = 4.055 s: ..."``); a run that cannot start (no static equilibrium, a singular
    step) is one that did not.  What :func:`robust_radius` cannot see: a loop
    stable at every equilibrium of the path (linearized) can still be lost during the
    motion.  About 0.02-0.05 s a plant with the compiled loop.  At a preset point with
    the preset gains :data:`ROBUST_TASK_AT_PRESETS` unless ``stored`` is false."""
    from ..closedloop import simulate_closed_loop
    from ..model import FlexibleArm

    scheme = _stored_point(ctrl, h_int) if stored else None
    if scheme is not None:
        return ROBUST_TASK_AT_PRESETS[scheme]
    tr = ctrl.params.trajectory
    t_end = max(tr.t_move, tr.t_force) + ROBUST_TASK_TAIL
    for name, factors in {MODEL_ITSELF: {}, **UNCERTAINTY_SET}.items():
        try:
            plant = nominal_plant(FlexibleArm(perturbed_arm(ctrl.arm.params, factors)),
                                  ctrl.params)
            error = simulate_closed_loop(plant, ctrl, t_end, h_int=h_int).error
        except (ValueError, RuntimeError, ArithmeticError, np.linalg.LinAlgError) as exc:
            error = f"the run could not start: {exc}"
        if error is not None:
            return LostRun(name, error)
    return None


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


def _stored_point(ctrl: CompositeController, h_int: float) -> Optional[int]:
    """The scheme whose stored checks (PRESET_CHECKS, ROBUST_AT_PRESETS,
    ROBUST_TASK_AT_PRESETS) are ``ctrl``'s: at its preset point (:func:`at_preset_point`)
    with the preset gains (DESIGNED_GAINS), linearized and run with h_int = 1 ms; else
    None."""
    scheme = at_preset_point(ctrl.arm.params, ctrl.params) if h_int == 1e-3 else None
    if scheme is not None and all(np.array_equal(a, b) for a, b in
                                  zip((ctrl.K1, ctrl.K2), DESIGNED_GAINS[scheme])):
        return scheme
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
    scheme = _stored_point(ctrl, h_int) if stored else None
    if scheme is not None:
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


def checks_for(ctrl: CompositeController, cache_dir=None, h_int: float = 1e-3):
    """(:func:`self_checks`, :func:`robust_radius`, :func:`robust_task`) of ``ctrl``,
    kept in the folder ``cache_dir`` (None: no cache) by
    :func:`flexarm.design.cache.checks_key`: a second initialization with the same
    controller (another run, a sweep's next point on another worker) computes nothing.
    Where the stored values apply (:func:`_stored_point`) those, nothing kept."""
    from . import cache

    stored = _stored_point(ctrl, h_int) is not None
    key = None if cache_dir is None or stored else cache.checks_key(
        ctrl.arm.params, ctrl.params, ctrl.K1, ctrl.K2, h_int)
    hit = None if key is None else cache.load_checks(cache_dir, key)
    if hit is not None:
        lost = hit["robust_task"]
        return (SelfChecks(hit["rho_goal"], hit["rho_slow"], hit["k_e"]), hit["rho_robust"],
                None if lost is None else LostRun(*lost))
    checks, rho_r = self_checks(ctrl, h_int), robust_radius(ctrl, h_int)
    task = robust_task(ctrl, h_int)
    if key is not None:
        cache.store_checks(cache_dir, key, *checks, rho_r, task)
    return checks, rho_r, task
