"""FMI-named values to the models of :mod:`flexarm`: the one conversion.

``values`` is a mapping from every variable name of an FMU's table
(:data:`flexarm_fmi.tables.PLANT_TABLE` or :data:`~flexarm_fmi.tables.CONTROLLER_TABLE`)
to its value, as the FMU holds it (e.g. ``"EI[1]"``, ``"k_e"``, ``"modes_per_link"``,
``"fast_gains"``).  The FMU adapters, the orchestrator's in-process reference, its
results and its animation all go through these functions, so a parameter means the
same everywhere:

- :func:`arm_params`, :func:`contact_params`, :func:`controller_params`: the parameter
  dataclasses (each checks its own fields and raises ValueError naming one);
- :func:`plant`, :func:`controller`: the models (:class:`flexarm.Plant`, the control
  law :class:`flexarm.control.CompositeController`, which designs its gains when
  ``fast_gains = 4``);
- :func:`plant_initial_state`: x(0) of the plant;
- :func:`output_indices`, :func:`recorded_configuration`: between the plant state (any
  ``modes_per_link``) and the FMU's outputs theta[1..2], delta[1..4] (the first two
  modes of each link);
- :func:`check_values`: every check the FMUs make at initialization on the values
  alone, without building a model (ranges, the dataclasses' own checks, the reach).
"""
from __future__ import annotations

from dataclasses import replace
from typing import Mapping

import numpy as np

from flexarm.closedloop import initial_plant_state
from flexarm.control import CompositeController, ControllerParams
from flexarm.gains import controller_for
from flexarm.model import FlexibleArm, with_damping_ratio
from flexarm import names
from flexarm.params import ArmParams, ContactParams
from flexarm.plant import Plant
from flexarm.statics import rigid_inverse_kinematics
from flexarm.trajectory import Trajectory

from . import tables

__all__ = ["arm_params", "contact_params", "trajectory", "controller_params", "plant",
           "controller", "plant_initial_state", "output_indices",
           "recorded_configuration", "check_reach", "check_values"]

Values = Mapping[str, object]


def _vec(values: Values, name: str, n: int):
    return tuple(float(values[f"{name}[{i}]"]) for i in range(1, n + 1))


def arm_params(values: Values) -> ArmParams:
    """ArmParams from the values of :data:`~flexarm_fmi.tables.ARM_VARS` (both FMUs;
    :func:`flexarm.names.arm_params`), and of the plant's ``modes_per_link`` and
    ``zeta_unmodelled`` where present (the controller's model has 2 modes per link):
    D[1..4] damp the first two modes of each link, ``zeta_unmodelled`` the others
    (:func:`flexarm.model.with_damping_ratio`)."""
    arm = names.arm_params(values, int(values.get("modes_per_link", 2)))
    return with_damping_ratio(arm, float(values.get("zeta_unmodelled", 0.0)), 3)


def contact_params(values: Values) -> ContactParams:
    """ContactParams (eqns 22-23) from the values of
    :data:`~flexarm_fmi.tables.CONTACT_VARS` (the plant's)."""
    return ContactParams(k_e=float(values["k_e"]), n=_vec(values, "n", 2),
                         p_o=_vec(values, "p_o", 2))


def trajectory(values: Values) -> Trajectory:
    """The set points p_d, f_d of the controller's values (quintics, eqns 27-31)."""
    return names.trajectory(values)


def controller_params(values: Values) -> ControllerParams:
    """ControllerParams from the values of the controller's table
    (:func:`flexarm.names.controller_params`); ``fast_gains`` by its code
    (:data:`~flexarm_fmi.tables.FAST_GAINS`), 0 taking K1[i,j], K2[i,j]."""
    src = tables.FAST_GAINS[int(values["fast_gains"])]
    K = {}
    if src == "custom":
        K = {name: tuple(tuple(float(values[f"{name}[{i},{j}]"]) for j in (1, 2, 3, 4))
                         for i in (1, 2)) for name in ("K1", "K2")}
    return names.controller_params(values, fast_gains="designed" if src == "custom"
                                   else src, **K)


def auto_designs(values: Values) -> list:
    """What a controller FMU with these values and fast_gains = 5 ("auto") designs its
    gains for: the names off the presets' design point (flexarm.gains.off_preset_point)
    when flexarm.gains.resolved designs, else [] (the presets: at their point, or fast
    control off)."""
    from flexarm.gains import off_preset_point, resolved

    prm = replace(controller_params(values), fast_gains="auto", K1=None, K2=None)
    arm_p = arm_params(values)
    if resolved(FlexibleArm(arm_p), prm).fast_gains != "quick":
        return []
    return off_preset_point(arm_p, prm)


def check_reach(arm: FlexibleArm, trajectory: Trajectory) -> None:
    """ValueError naming p_start or p_goal when it lies outside the undeformed arm's
    workspace (the controller would chase a point it cannot reach)."""
    for name in ("p_start", "p_goal"):
        p = getattr(trajectory, name)
        try:
            rigid_inverse_kinematics(arm, p)
        except ValueError as exc:
            raise ValueError(f"{name} = {list(p)}: {exc}") from None


def plant(values: Values) -> Plant:
    """The plant of the plant's values: the arm (eqn 5) on the plane (eqn 23)."""
    return Plant(FlexibleArm(arm_params(values)), contact_params(values))


def controller(values: Values) -> CompositeController:
    """The control law of the controller's values on its own model of the arm, after the
    reach check the controller FMU makes; designs K1, K2 when ``fast_gains = 4``."""
    arm, prm = FlexibleArm(arm_params(values)), controller_params(values)
    check_reach(arm, prm.trajectory)
    return controller_for(arm, prm)


#: the plant's values :func:`plant_initial_state` reads (besides the arm's)
INITIAL_STATE_VALUES = ("static_start", "p_start[1]", "p_start[2]", "theta_start[1]",
                        "theta_start[2]", "delta_start[1]", "delta_start[2]",
                        "delta_start[3]", "delta_start[4]")


def plant_initial_state(plant: Plant, values: Values) -> np.ndarray:
    """x(0) (2n,): the static equilibrium at p_start, or theta_start, delta_start at rest
    (modes beyond the second of each link at zero); it depends on ``plant.arm`` and on
    the values :data:`INITIAL_STATE_VALUES` only (not on the plane)."""
    if values["static_start"]:
        return initial_plant_state(plant, _vec(values, "p_start", 2))
    m = plant.arm.params.link1.n_modes
    d = np.zeros(2 * m)
    d[[0, 1, m, m + 1]] = _vec(values, "delta_start", 4)
    return np.concatenate([_vec(values, "theta_start", 2), d, np.zeros(plant.arm.n_q)])


def output_indices(n_modes: int) -> np.ndarray:
    """Indices in the plant state x (2 (2 + 2 n_modes),) of theta[1..2], delta[1..4],
    dtheta[1..2], ddelta[1..4] (the first two modes of each link) for ``n_modes`` modes
    per link."""
    n = 2 + 2 * n_modes
    q = [0, 1, 2, 3, 2 + n_modes, 3 + n_modes]
    return np.array(q + [n + i for i in q])


def recorded_configuration(theta, delta, n_modes: int) -> np.ndarray:
    """The configuration q = (theta, delta) (N, 2 + 2 n_modes) of the plant outputs
    theta (N, 2) [rad] and delta (N, 4) [m] (the first two modes of each link), the
    modes beyond the second, which are not outputs, at zero."""
    theta, delta = np.atleast_2d(theta), np.atleast_2d(delta)
    q = np.zeros((theta.shape[0], 2 + 2 * n_modes))
    q[:, output_indices(n_modes)[:6]] = np.column_stack([theta, delta])
    return q


def check_values(plant_values: Values, controller_values: Values) -> None:
    """The checks the FMUs make on their values at initialization, without building a
    plant or a control law: every parameter in its range
    (:func:`flexarm_fmi.tables.invalid_parameters`), the dataclasses' own checks (e.g. n
    a unit vector), and p_start, p_goal within the reach of the controller's arm.
    Raises ValueError with the messages."""
    msgs = [m for table, vals in ((tables.PLANT_TABLE, plant_values),
                                  (tables.CONTROLLER_TABLE, controller_values))
            for m in tables.invalid_parameters(table, vals)]
    if msgs:
        raise ValueError("; ".join(msgs))
    for to_model in (arm_params, contact_params):
        to_model(plant_values)
    check_reach(_Reach(arm_params(controller_values)),
                controller_params(controller_values).trajectory)


class _Reach:
    """The link lengths l_1, l_2 [m] of an ArmParams, all that the reach check reads."""

    def __init__(self, arm: ArmParams):
        self.l1, self.l2 = arm.link1.length, arm.link2.length
