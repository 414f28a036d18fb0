"""Linearization of the sampled closed loop at design points (the matrices the gains
are optimized over), and of the sampled slow system alone.

At an in-contact equilibrium the loop over one sample is

    X_{k+1} = (A0 + B_u [K1 K2] C) X_k

where A0 is the loop without u_f, B_u the effect of a torque held over one sample and
C the derivative of [dz_f/dt_f; z_f] with respect to X.  Because z_s is evaluated at the
measured state, u_f vanishes at every equilibrium, so A0, B_u, C do not depend on the
gains and the loop matrix is affine in them.  The tangential components of the force
integral (scheme 1) and of p_c (scheme 2) are exactly neutral (f stays normal to the
plane, so f_d - f has no tangential part): they are removed before eigenvalues are
taken (:meth:`flexarm.closedloop.SampledLoop.reduction`).
"""
from __future__ import annotations

import ctypes
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np

from ..closedloop import SampledLoop, central_jacobian, newton_fixed_point, sample_steps
from ..contact import contact_force
from ..control import CompositeController, ControllerParams, ControllerState
from ..model import FlexibleArm
from ..params import ContactParams
from ..plant import Plant, substeps
from ..statics import rigid_inverse_kinematics
from .points import K_E_SET, DesignPoint, ending_at, nominal_plant, path_equilibria

__all__ = ["LoopMatrices", "loop_matrices", "robust_matrices", "unmodelled_matrices",
           "slow_system_eigenvalues", "RigidEquivalent", "GAIN_MARGIN", "QUICK_PATH_START"]

#: gain margin the fast gains are designed for, per scheme: each design point also with
#: u_f scaled by these factors.  Scheme 1: none (over K_E_SET no design with a margin
#: was found stable: 0.8-1.25 reached 1.0005, docs/controller.md)
GAIN_MARGIN = {1: (), 2: (0.7, 1.4)}

#: whether the quick design also holds the path's start (at the goal's force) on the
#: k_e other than k_e_nominal, per scheme (it always holds the goal there).  Measured in
#: the envelope (docs/controller.md, "Designs that keep up with the user"): scheme 2
#: with EI = 5 on k_e = 500 diverges along the path without it; scheme 1 with it settles
#: in 30 of 42 envelope runs, against 34 without (its radius at the task's points rises)
QUICK_PATH_START = {1: False, 2: True}


class LoopMatrices(NamedTuple):
    """A0 (N, N), B_u (N, 2), C (2m, N) of the reduced sampled loop at one equilibrium;
    X_star the fixed point (full coordinates of :class:`SampledLoop`)."""
    A0: np.ndarray
    B_u: np.ndarray
    C: np.ndarray
    X_star: np.ndarray


def loop_matrices(plant: Plant, prm: ControllerParams, point: DesignPoint,
                  h_int: float = 1e-3, ctrl_arm=None, shared=None) -> LoopMatrices:
    """A0, B_u, C of the sampled loop at a design point; the controller's arm model is
    ``ctrl_arm`` (default the plant's; it may have fewer modes per link).  The plant
    takes the RK4 steps of :func:`flexarm.closedloop.sample_steps` (T_s, h_int) per
    sample.

    ``shared``: an optional dict, the same for the points of one plant and controller:
    what does not depend on the delay (the undelayed fixed point and C, which does not
    depend on the previous torque) is computed at the first delay of an equilibrium and
    reused at the others; the matrices are the same as without it.

    The controller's trajectory is set to end at that equilibrium: in contact, p_d is
    the point of the undeformed plane below p (eqn 25) and f_d = f (eqn 26); in free
    space (the plane removed) p_d = p and f_d = 0.
    """
    p_eq, f_eq = point.p, point.f
    if not point.contact:
        plant = Plant(plant.arm, replace(plant.contact, k_e=0.0))
    ctrl_arm = plant.arm if ctrl_arm is None else ctrl_arm
    m = ctrl_arm.n_delta
    zero = tuple((0.0,) * m for _ in range(2))
    ctrl = CompositeController(ctrl_arm, replace(prm, fast_control=True, K1=zero, K2=zero,
                                                 trajectory=ending_at(prm, plant.contact,
                                                                      point)))
    L = SampledLoop(plant, ctrl, h_int=h_int, delay=point.delay)
    key = (point.p, point.f, point.contact)
    memo = None if shared is None else shared.get(key)
    if memo is None:
        X = L.case_fixed_point(p_eq, f_eq)    # with a delay, the torque is appended
    elif L.delay:                             # as case_fixed_point appends the torque
        x, cs = L.unpack(memo[0])
        X = np.concatenate([memo[0], L._control(cs, x)[0].tau])
    else:
        X = memo[0]
    T, keep = L.reduction()
    A = T @ L.jacobian(X) @ T.T
    nx = plant.n_x
    x, cs = L.unpack(X)
    tau = L._control(cs, x)[0].tau
    eps = 1e-6
    B = np.zeros((X.size, 2))
    for j in range(2):
        e = np.zeros(2)
        e[j] = eps
        B[:nx, j] = (L.advance(x, tau, tau + e) - L.advance(x, tau, tau - e)) / (2 * eps)
    if L.delay:
        B[nx + L.n_ctrl:] = np.eye(2)         # the new torque is next sample's tau_prev

    def fast_vars(Xr):
        xx, cc = L.unpack(T.T @ Xr)
        return np.concatenate(ctrl.fast_variables(cc, *L.measure(xx), plant.outputs(xx)[2]))

    if memo is None:
        Xr = T @ X
        C = np.column_stack([(fast_vars(Xr + eps * e) - fast_vars(Xr - eps * e)) / (2 * eps)
                             for e in np.eye(X.size)])
        n0 = X.size - (2 if L.delay else 0)   # fast_vars ignores the previous torque
        if shared is not None:
            shared[key] = (X[:n0], C[:, :n0])
    else:
        C = np.hstack([memo[1], np.zeros((memo[1].shape[0], X.size - memo[0].size))])
    return LoopMatrices(A[np.ix_(keep, keep)], point.gain * B[keep], C[:, keep], X)


def robust_matrices(arm, prm: ControllerParams, k_e_set=K_E_SET, h_int: float = 1e-3,
                    quick: bool = False, gains=None, progress=None, shared: bool = True):
    """Loop matrices and design points over a set of environments and a gain margin:
    for each k_e in ``k_e_set`` the :func:`nominal_plant` with that stiffness and the
    task's :func:`path_equilibria` (torque at once, 1 ms and one sample late), each
    also with u_f scaled by every factor in ``gains`` (default: the scheme's
    :data:`GAIN_MARGIN`).  ``quick`` keeps the whole path only for ``prm.k_e_nominal``
    and for the other k_e the goal (and the path's start with the goal's force, where
    :data:`QUICK_PATH_START`), and the other gains only at the goal on k_e_nominal.
    Points without an equilibrium (beyond the arm's reach) are left out, except for
    k_e_nominal.  ``shared``: each equilibrium's fixed point and C are computed once for
    its three delays (``loop_matrices``' ``shared``; the same matrices, a third of the
    work for those parts).  Returns (mats, [(k_e, DesignPoint)])."""
    nsub = substeps(prm.T_s, h_int)
    gains = GAIN_MARGIN[prm.scheme] if gains is None else tuple(gains)
    tr = prm.trajectory
    kes = list(dict.fromkeys([float(prm.k_e_nominal)] + [float(k) for k in k_e_set]))
    if not np.any(tr.f_goal):
        kes = kes[:1]                       # a goal in free space: no environment
    mats, tags = [], []

    def at(pt, ref):          # pt is the equilibrium ref (in contact) with any delay
        return pt.contact and np.allclose(pt.f, ref.f) and np.allclose(pt.p, ref.p)

    for ke in kes:
        plant = nominal_plant(arm, replace(prm, k_e_nominal=ke))
        pts = path_equilibria(tr.p_start, tr.p_goal, tr.f_goal, plant.contact,
                              delays=(0, 1, nsub))   # pts[4]: the goal, pts[0]: the start
        n0 = len(mats)
        memo = {} if shared else None
        for pt in pts:
            at_goal = at(pt, pts[4])
            if quick and ke != prm.k_e_nominal and not (
                    at_goal or (QUICK_PATH_START[prm.scheme] and at(pt, pts[0]))):
                continue
            try:
                M = loop_matrices(plant, prm, pt, h_int, shared=memo)
            except (RuntimeError, ValueError, np.linalg.LinAlgError):
                if ke == prm.k_e_nominal:
                    raise
                continue            # e.g. the tip would rest beyond the arm's reach
            extra = gains if not quick or (at_goal and ke == prm.k_e_nominal) else ()
            for g in (1.0,) + tuple(extra):
                mats.append(M._replace(B_u=g * M.B_u))
                tags.append((ke, pt._replace(gain=g)))
        if progress is not None:
            progress(f"linearized the sampled loop at {len(mats) - n0} design points, "
                     f"k_e = {ke:g} N/m")
    return mats, tags


def unmodelled_matrices(arm, prm: ControllerParams, k_e_set, delays=(0, 1),
                        h_int: float = 1e-3, progress=None):
    """Loop matrices with unmodelled dynamics: the plant has one more mode per link
    than ``arm`` (undamped, as the paper's links), the controller models ``arm`` and
    measures the first modes of each link; the task's :func:`path_equilibria` on each
    plane of stiffness k_e in ``k_e_set`` with each plant-step delay in ``delays``
    (default: the torque at once and one plant step late; one whole sample late both
    schemes' presets lose undamped third modes, 1.0065-1.0212, docs/controller.md).
    Each equilibrium's fixed point and C are shared by its delays (``loop_matrices``'
    ``shared``).  Returns (mats, [(k_e, DesignPoint, "unmodelled mode")])."""
    ap = arm.params
    bigger = FlexibleArm(replace(ap, link1=replace(ap.link1, n_modes=ap.link1.n_modes + 1,
                                                   damping=ap.link1.damping + (0.0,)),
                                 link2=replace(ap.link2, n_modes=ap.link2.n_modes + 1,
                                               damping=ap.link2.damping + (0.0,))))
    tr = prm.trajectory
    mats, tags = [], []
    for ke in k_e_set:
        plant = nominal_plant(bigger, replace(prm, k_e_nominal=float(ke)))
        memo = {}
        for pt in path_equilibria(tr.p_start, tr.p_goal, tr.f_goal, plant.contact,
                                  delays=tuple(delays)):
            mats.append(loop_matrices(plant, prm, pt, h_int, ctrl_arm=arm, shared=memo))
            tags.append((float(ke), pt, "unmodelled mode"))
        if progress is not None:
            progress(f"linearized the sampled loop at {len(memo) * len(delays)} design "
                     f"points with one undamped mode more per link, k_e = {ke:g} N/m")
    return mats, tags


@dataclass(frozen=True, eq=False)
class RigidEquivalent:
    """The equivalent rigid arm of eqn 13 on a plane: state y = [theta (2) rad, dtheta
    (2) rad/s], input tau (2,) [N m],

        theta'' = B_bar_tt^-1 (tau - c_bar - g_bar - J_bar^T f),

    the overbar terms at delta = 0 and f by eqn 23 at the rigid tip k(theta, 0).  Its
    reference step is the plant's own RK4 step (:meth:`flexarm.plant.Plant.rk4_step`,
    which needs only :meth:`derivative`); :meth:`advance` takes the kernel's."""

    arm: FlexibleArm
    contact: ContactParams

    def __post_init__(self) -> None:
        # the packed model of the arm on this plane, for the kernel's flexarm_rigid_step
        object.__setattr__(self, "_plant", Plant(self.arm, self.contact))

    def advance(self, y, tau, h: float, n_steps: int = 1) -> np.ndarray:
        """n_steps RK4 steps of length h [s] from y (4,) with tau (2,) held: the
        kernel's ``flexarm_rigid_step`` when it is available (equal to :meth:`rk4_step`,
        the reference, to round-off; tests/test_kernel.py), else :meth:`rk4_step`."""
        lib = self._plant._lib
        z = np.array(y, dtype=float)
        if lib is not None:
            t = np.ascontiguousarray(tau, dtype=float)
            if lib.flexarm_rigid_step(ctypes.addressof(self._plant._struct), z.ctypes.data,
                                      t.ctypes.data, float(h), int(n_steps)) == 0:
                return z
            z = np.array(y, dtype=float)          # the reference says what went wrong
        for _ in range(n_steps):
            z = self.rk4_step(z, tau, h)
        return z

    def force(self, theta) -> np.ndarray:
        """f (2,) [N] of eqn 23 at the rigid tip k(theta, 0)."""
        return contact_force(self.arm.overbar_terms(theta, np.zeros(2)).p, self.contact)

    def derivative(self, y, tau) -> np.ndarray:
        """dy/dt (4,) of eqn 13 with the torques tau (2,) [N m] (eqn 7's tau)."""
        t = self.arm.overbar_terms(y[:2], y[2:])
        dd = np.linalg.solve(t.B[:2, :2],
                             tau - t.c[:2] - t.g[:2] - t.J[:, :2].T @ self.force(y[:2]))
        return np.concatenate([y[2:], dd])

    rk4_step = Plant.rk4_step


def slow_system_eigenvalues(arm, prm: ControllerParams, point: DesignPoint,
                            k_e: float = 50.0, h_int: float = 1e-3,
                            contact: ContactParams | None = None) -> np.ndarray:
    """Eigenvalues of the sampled slow system alone at an equilibrium: the controller's
    slow law (eqns 20-21 or 27-31, with eqn 7) on the equivalent rigid arm of eqn 13
    (:class:`RigidEquivalent`) on the plane ``contact`` (default: that of
    ``flexarm.params.ContactParams`` with stiffness ``k_e``; free space if
    ``point.contact`` is false).  The controller holds tau over each sample T_s (it
    measures delta = 0); the arm is integrated by the plant's RK4 step over the steps of
    :func:`flexarm.closedloop.sample_steps` (T_s, h_int), as the loop's plant is, and the
    fixed point found by :func:`flexarm.closedloop.newton_fixed_point`.

    Tikhonov's theorem, on which the composite design rests (section 3), asks this
    system to be stable by itself: then u_f only has to damp the fast one.  Returns the
    eigenvalues of the one-sample map (complex, state theta, dtheta and the scheme's
    force states), less the exactly neutral ones (the tangential force integral or
    p_c; in free space also the normal one).  Its largest modulus is what the slow gains
    allow the whole loop in the limit of stiff links (eps -> 0); on the flexible arm
    the fast action moves it by order eps.
    """
    contact = ContactParams(k_e=float(k_e)) if contact is None else contact
    if not point.contact:
        contact = replace(contact, k_e=0.0)
    rigid = RigidEquivalent(arm, contact)
    traj = ending_at(prm, contact, point)
    zero = tuple((0.0,) * arm.n_delta for _ in range(2))   # no u_f (and no gains designed)
    ctrl = CompositeController(arm, replace(prm, fast_control=False, K1=zero, K2=zero,
                                            trajectory=traj))
    k_hold = int(round((max(traj.t_move, traj.t_force) + 1.0) / prm.T_s))
    nsub, h = sample_steps(prm.T_s, h_int)
    dz = np.zeros(arm.n_delta)
    s1 = prm.scheme == 1

    def phi(Y):                   # Y = [theta, dtheta, xi] or [theta, dtheta, p_c, dp_c]
        z2 = np.zeros(2)
        cs = ControllerState(k_hold, Y[4:6] if s1 else z2, z2 if s1 else Y[4:6],
                             z2 if s1 else Y[6:8], dz, dz)
        out, cs = ctrl.step(cs, Y[:2], Y[2:4], dz, dz, rigid.force(Y[:2]))
        y = rigid.advance(Y[:4], out.tau, h, nsub)
        return np.concatenate([y, cs.xi] if s1 else [y, cs.p_c, cs.dp_c])

    def jac(Y):
        return central_jacobian(phi, Y, 1e-7)

    p_eq = np.asarray(point.p, float)
    off = p_eq - np.asarray(traj.p_goal, float)
    Y0 = np.concatenate([rigid_inverse_kinematics(arm, p_eq), np.zeros(2)]
                        + ([prm.k_P * off / prm.k_I if prm.k_I > 0 else np.zeros(2)] if s1
                           else [off, np.zeros(2)]))
    Y = newton_fixed_point(phi, Y0, jac, what="fixed point of the slow system")
    # the neutral integrators (f has no tangential part; none acts in free space) give 1
    lam = np.linalg.eigvals(jac(Y))
    return lam[np.abs(lam - 1.0) > 1e-7]
