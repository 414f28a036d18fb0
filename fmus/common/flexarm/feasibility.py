"""Values that pass their ranges but cannot work (or may not), found from the parameters
before a run: each check returns ``(errors, warnings)``, lists of one-line messages that
name the parameter.  The FMUs call them at initialization (an error: fmi2Error; a
warning: logged), the orchestrator before it starts anything.

- :func:`contact_step`: the contact mode against the plant's RK4 step h_int;
- :func:`path_demand`: t_move, t_force against the path and the torque limit;
- :func:`static_torque`: tau_max against the torque that holds the arm at the start
  and at the goal (:mod:`flexarm.statics`, eqn 7 with the contact force).
"""
from __future__ import annotations

import math
from typing import List, Sequence, Tuple

import numpy as np

from .closedloop import contact_equilibrium
from .control import ControllerParams
from .model import FlexibleArm
from .params import ContactParams
from .plant import Plant
from .statics import rigid_inverse_kinematics, static_equilibrium

__all__ = ["RK4_LIMIT", "RK4_ACCURATE", "contact_mode", "contact_step", "path_demand",
           "static_torque"]

Messages = Tuple[List[str], List[str]]

#: h omega above which RK4 is refused: its stability limit on the imaginary axis is
#: 2 sqrt(2) = 2.83; the plant keeps the same margin for its modes (FlexArmPlant)
RK4_LIMIT = 2.5
#: h omega above which a warning says the mode is poorly resolved (fewer than 2 pi
#: steps per period; RK4's amplitude error per step ~ (h omega)^6 / 144)
RK4_ACCURATE = 1.0


def contact_mode(arm: FlexibleArm, contact: ContactParams, q) -> Tuple[float, float]:
    """(omega_max [rad/s], m_eff [kg]) in contact at configuration q (n,): the largest
    frequency of the arm linearized about q with the plane's stiffness,
    B(q) q'' + (diag(0, 0, K) + k_e J^T n n^T J) q = 0 (eqns 5, 23), and the effective
    mass of the tip along the normal, m_eff = 1 / (n^T J B^-1 J^T n); for a stiff plane
    omega_max -> sqrt(k_e / m_eff)."""
    q = np.asarray(q, float)
    B, J = arm.mass_matrix(q), arm.jacobian(q)
    Jn = np.asarray(contact.n, float) @ J
    m_eff = 1.0 / float(Jn @ np.linalg.solve(B, Jn))
    S = np.diag(np.r_[0.0, 0.0, arm.K]) + contact.k_e * np.outer(Jn, Jn)
    lam = np.linalg.eigvals(np.linalg.solve(B, S)).real
    return math.sqrt(max(float(lam.max()), 0.0)), m_eff


def contact_step(arm: FlexibleArm, contact: ContactParams, h_int: float,
                 configurations: Sequence) -> Messages:
    """The contact mode (:func:`contact_mode`) at each configuration q (n,) against the
    plant's RK4 step ``h_int`` [s]: an error above :data:`RK4_LIMIT` (RK4 is unstable:
    the run diverges on touching the plane), a warning above :data:`RK4_ACCURATE`."""
    if contact.k_e == 0.0:
        return [], []
    omega, m_eff = max(contact_mode(arm, contact, q) for q in configurations)
    x = h_int * omega
    k_max = (RK4_LIMIT / h_int) ** 2 * m_eff
    what = (f"k_e = {contact.k_e:g} N/m on the tip's effective mass m_eff = {m_eff:.3g} kg "
            f"(along n) is a contact mode of {omega:.4g} rad/s (sqrt(k_e / m_eff) = "
            f"{math.sqrt(contact.k_e / m_eff):.4g}); with h_int = {h_int:g} s, h_int omega = "
            f"{x:.3g}")
    if x > RK4_LIMIT:
        return [f"{what}, above RK4's stability limit ({RK4_LIMIT}, of 2.83): the plant "
                f"diverges on touching the plane; k_e up to about {k_max:.3g} N/m, or h_int "
                f"<= {RK4_LIMIT / omega:.3g} s"], []
    if x > RK4_ACCURATE:
        return [], [f"{what}: RK4 resolves the contact mode with fewer than 2 pi steps per "
                    f"period (inaccurate; h_int <= {RK4_ACCURATE / omega:.3g} s resolves it)"]
    return [], []


def _start_goal(arm: FlexibleArm, prm: ControllerParams):
    """((name, p, f) ...) of the path's start (no force) and goal (eqn 25 on the plane the
    controller assumes: flexarm.design.nominal_plant)."""
    from .design.points import goal_point, nominal_plant

    tr = prm.trajectory
    pt = goal_point(nominal_plant(arm, prm).contact, tr)
    return (("p_start", np.asarray(tr.p_start, float), np.zeros(2)),
            ("p_goal", np.asarray(pt.p, float), np.asarray(pt.f, float)))


def static_torque(arm: FlexibleArm, prm: ControllerParams) -> Messages:
    """tau_max against the joint torques that hold the arm at rest at the path's start
    (flexarm.statics.static_equilibrium) and at the goal pressing f (eqn 25, the plane
    the controller assumes): tau = g_theta + J_theta^T f (eqn 7).  An error per joint
    whose limit is below either: the arm cannot be held there."""
    errors = []
    for name, p, f in _start_goal(arm, prm):
        try:
            if np.any(f):
                plant = Plant(arm, ContactParams(k_e=0.0))
                q = contact_equilibrium(plant, p, f)[:arm.n_q]
            else:
                s = static_equilibrium(arm, p)
                q = np.r_[s.theta, s.delta]
        except ValueError:
            continue                   # no equilibrium: the task check names it
        t = arm.terms(q, np.zeros(arm.n_q))
        tau = t.g[:2] + t.J[:, :2].T @ f
        for i in (0, 1):
            if abs(tau[i]) > prm.tau_max[i]:
                where = "at rest at the start" if name == "p_start" else \
                    f"at the goal pressing f = {np.round(f, 3).tolist()} N"
                errors.append(f"tau_max[{i + 1}] = {prm.tau_max[i]:g} N.m is below the "
                              f"static torque {abs(tau[i]):.4g} N.m of joint {i + 1} that "
                              f"holds the arm {where} (tip at {np.round(p, 4).tolist()} "
                              "m): the arm cannot get there")
    return errors, []


def path_demand(arm: FlexibleArm, prm: ControllerParams, n: int = 101) -> Messages:
    """t_move and t_force against the path (quintics, section 6) and tau_max: an error
    for t_move = 0 with p_goal != p_start (p_d jumps: no arm follows a step); a warning
    when the torque the rigid-equivalent arm needs to follow p_d and f_d,
    tau = B_tt theta'' + c_t + g_t + J_t^T f_d (eqns 7, 14, rigid inverse kinematics at
    ``n`` points of the path), exceeds tau_max (the joints saturate and p_d is followed
    late), with the t_move that keeps it within; a warning for t_force = 0 with
    f_goal != 0 (f_d jumps)."""
    tr = prm.trajectory
    dp = np.asarray(tr.p_goal, float) - np.asarray(tr.p_start, float)
    errors, warnings = [], []
    if tr.t_force == 0.0 and np.any(tr.f_goal):
        warnings.append(f"t_force = 0 s with f_goal = {list(tr.f_goal)} N: f_d jumps at "
                        "t = 0 (a step of the force set point); t_force > 0 ramps it")
    if not np.any(dp):
        return errors, warnings
    if tr.t_move == 0.0:
        errors.append(f"t_move = 0 s with p_goal - p_start = {np.round(dp, 4).tolist()} m: "
                      "p_d jumps at t = 0, a step no arm can follow; give t_move > 0 s")
        return errors, warnings
    r = np.linspace(0.0, 1.0, n)
    s = r ** 3 * (10 - 15 * r + 6 * r ** 2)
    try:
        th = np.array([rigid_inverse_kinematics(arm, tr.p_start + si * dp) for si in s])
    except ValueError:
        return errors, warnings        # beyond the reach: the reach check names it
    th_r = np.gradient(th, r, axis=0)                 # d theta / dr, r = t / t_move
    th_rr = np.gradient(th_r, r, axis=0)
    dyn = np.empty((n, 2))
    g_t, J_t = np.empty((n, 2)), np.empty((n, 2, 2))
    for k in range(n):
        t = arm.rigid_terms(th[k], th_r[k])           # c_t quadratic in the rates
        dyn[k] = t.B_tt @ th_rr[k] + t.c_t            # times 1 / t_move^2
        g_t[k], J_t[k] = t.g_t, t.J_t
    lim = np.asarray(prm.tau_max)

    def demand(T):
        """tau (n, 2) [N m] along the path of duration T [s]."""
        f_d = np.array([tr.f_d(rk * T)[0] for rk in r])
        return dyn / T ** 2 + g_t + np.einsum("kji,kj->ki", J_t, f_d)

    tau = demand(tr.t_move)
    room = lim - np.abs(g_t + np.einsum("kji,j->ki", J_t, np.asarray(tr.f_goal))).max(axis=0)
    if np.any(np.abs(tau) > lim) and np.all(room > 0):   # else static_torque says it
        k, i = np.unravel_index(np.argmax(np.abs(tau) / lim), tau.shape)
        lo, hi = tr.t_move, tr.t_move
        while np.any(np.abs(demand(hi)) > lim) and hi < 1e4:
            lo, hi = hi, 2.0 * hi
        for _ in range(30):                           # the shortest t_move within tau_max
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if np.any(np.abs(demand(mid)) > lim) else (lo, mid)
        warnings.append(f"t_move = {tr.t_move:g} s: following p_d needs |tau[{i + 1}]| up to "
                        f"{abs(tau[k, i]):.3g} N.m (at t = {r[k] * tr.t_move:.3g} s), above "
                        f"tau_max[{i + 1}] = {lim[i]:g} N.m: the joints saturate and p_d is "
                        f"followed late; t_move >= {hi:.3g} s keeps within tau_max")
    return errors, warnings
