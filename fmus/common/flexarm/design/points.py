"""Design points: the equilibria of a task at which the sampled loop is linearized, the
environments they are taken in, and whether a task's equilibria exist in the model."""
from __future__ import annotations

from dataclasses import replace
from typing import NamedTuple

import numpy as np

from ..closedloop import contact_equilibrium, equilibrium_eqn25
from ..control import ControllerParams
from ..params import ContactParams
from ..plant import Plant
from ..statics import static_equilibrium

__all__ = ["DesignPoint", "K_E_SET", "path_equilibria", "goal_point", "nominal_plant",
           "ending_at", "task_validity", "BEYOND_REACH"]

#: environment stiffnesses [N/m] the preset fast gains are designed over: the envelope's
#: range (parallel control needs no model of the environment, so one K1, K2 must hold
#: for all of them)
K_E_SET = (20.0, 50.0, 100.0, 200.0, 500.0)

#: how :func:`task_validity`'s reason ends when an equilibrium of the task does not exist
BEYOND_REACH = "does not exist: beyond the arm's reach"


class DesignPoint(NamedTuple):
    """An equilibrium of the task: tip p (2,) [m], force f (2,) [N]; ``contact`` False
    for a point in free space (the plane removed, f = 0); ``delay`` plant steps by which
    each new tau reaches the plant (0: a controller-first master; 1: a master that steps
    all FMUs in parallel and then exchanges values, as OSP libcosim does); ``gain``
    scales u_f (a gain margin: u_f weakened by a saturating actuator, or changed by a
    model mismatch)."""
    p: tuple
    f: tuple
    contact: bool = True
    delay: int = 0
    gain: float = 1.0


def path_equilibria(p_start=(0.55, -0.55), p_goal=(0.55, -0.35), f_goal=(5.0, 0.0),
                    contact: ContactParams = ContactParams(), delays=(0, 1, 5)) -> list:
    """Design points that cover the paper's task (section 6): the final force at five
    points of the path (eqn 25), low forces at the start (the tip touches the plane with
    f = 0 at t = 0), and two points in free space near the start (contact may be lost,
    e.g. from the paper's printed initial state, whose tip is 6 mm off the plane); each
    for every delay in ``delays`` (plant steps of 1 ms; see :class:`DesignPoint`)."""
    n = np.asarray(contact.n, float)
    po = np.asarray(contact.p_o, float)
    fn = float(n @ np.asarray(f_goal, float))

    def on_plane(s, force):
        p_d = (1 - s) * np.asarray(p_start, float) + s * np.asarray(p_goal, float)
        p = p_d - n * float(n @ (p_d - po)) + n * (force / contact.k_e)
        return DesignPoint(tuple(p), tuple(n * force), True)

    pts = [on_plane(s, fn) for s in (0.0, 0.25, 0.5, 0.75, 1.0)]
    pts += [on_plane(0.0, fn * a) for a in (0.1, 0.4)]
    p0 = np.asarray(p_start, float)
    pts += [DesignPoint(tuple(p0 - n * d), (0.0, 0.0), False) for d in (0.01, 0.05)]
    return [pt._replace(delay=dl) for dl in delays for pt in pts]


def nominal_plant(arm, prm: ControllerParams) -> Plant:
    """The plant a controller assumes for its own design and self-check: its arm model
    and the plane through p_goal normal to f_goal with stiffness k_e_nominal (free
    space when f_goal = 0)."""
    tr = prm.trajectory
    f = np.asarray(tr.f_goal, float)
    fn = float(np.linalg.norm(f))
    if fn == 0.0:
        return Plant(arm, ContactParams(k_e=0.0))
    return Plant(arm, ContactParams(k_e=prm.k_e_nominal, n=tuple(f / fn), p_o=tuple(tr.p_goal)))


def goal_point(contact: ContactParams, trajectory) -> DesignPoint:
    """The design point of a task's goal on the plane ``contact``: eqn 25's equilibrium
    for the trajectory's p_goal, f_goal (:func:`flexarm.closedloop.equilibrium_eqn25`),
    or p_goal in free space when the plane exerts no force (k_e = 0)."""
    eq = equilibrium_eqn25(contact, trajectory.p_goal, trajectory.f_goal)
    if eq is None:
        return DesignPoint(tuple(map(float, trajectory.p_goal)), (0.0, 0.0), False)
    return DesignPoint(tuple(map(float, eq[0])), tuple(map(float, eq[1])))


def ending_at(prm: ControllerParams, contact: ContactParams, point: DesignPoint):
    """prm's trajectory set to end at the equilibrium ``point``: in contact, p_d is the
    point of the undeformed plane ``contact`` below p (eqn 25) and f_d = f (eqn 26); in
    free space p_d = p and f_d = 0."""
    p = np.asarray(point.p, float)
    if point.contact:
        nv = np.asarray(contact.n, float)
        p = p - nv * float(nv @ (p - np.asarray(contact.p_o, float)))
    return replace(prm.trajectory, p_goal=tuple(p), f_goal=tuple(map(float, point.f)))


def task_validity(plant: Plant, trajectory) -> str | None:
    """None when the task's quasi-static path stays inside the plant model, else why not.

    The path is that of :func:`path_equilibria`: the tip at rest on the plant's plane
    (eqn 25) pressing the goal force at five points from ``trajectory.p_start`` to
    ``p_goal`` (in free space, f_goal = 0 or k_e = 0: resting at those points).  Each
    such static equilibrium must exist (within the arm's reach) and keep every link
    tip deflection below the plant's validity bound (:meth:`Plant.invalid_state`,
    0.3 of the link length); no controller can hold a task whose own equilibria lie
    outside, so such a task is a limit of the model, not of the control.  Returns a
    one-line reason naming the first point that fails, or None.
    """
    tr = trajectory
    free = plant.contact.k_e == 0.0 or not np.any(tr.f_goal)
    fractions = (0.0, 0.25, 0.5, 0.75, 1.0)       # those of path_equilibria's pts[:5]
    if free:
        a, b = np.asarray(tr.p_start, float), np.asarray(tr.p_goal, float)
        points = [((1 - s) * a + s * b, np.zeros(2)) for s in fractions]
    else:
        points = [(np.asarray(pt.p), np.asarray(pt.f)) for pt in path_equilibria(
            tr.p_start, tr.p_goal, tr.f_goal, plant.contact, delays=(0,))[:5]]
    for s, (p, f) in zip(fractions, points):
        where = (f"the task's static equilibrium at {s:.0%} of the path (tip at "
                 f"({p[0]:.4g}, {p[1]:.4g}) m pressing {np.linalg.norm(f):.4g} N)")
        try:
            if free:
                st = static_equilibrium(plant.arm, p)
                x = np.concatenate([st.theta, st.delta, np.zeros(plant.arm.n_q)])
            else:
                x = contact_equilibrium(plant, p, f)
        except ValueError:
            return f"{where} {BEYOND_REACH}"
        why = plant.invalid_state(x)
        if why is not None:
            return f"{where} is outside the plant model: {why}"
    return None
