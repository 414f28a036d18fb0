"""Design and verification of the fast gains on the sampled closed loop.

The paper designs K1, K2 (eqn 19) by LQ on the fast system (eqn 15) alone.  On this
model that is not enough: at 5 ms the slow laws with the measured tip position excite
the first flexible modes, and the loop is unstable already in continuous time (see the
README).  Here the judge is the whole sampled closed loop (plant + controller, one
sample period), linearized at in-contact equilibria along the task:

    X_{k+1} = (A0 + B_u [K1 K2] C) X_k

where A0 is the loop without u_f, B_u the effect of a torque held over one sample and
C the derivative of [dz_f/dt_f; z_f] with respect to X.  Because z_s is evaluated at the
measured state, u_f vanishes at every equilibrium, so A0, B_u, C do not depend on the
gains and the loop matrix is affine in them.  :func:`design_structured_gains` keeps the
paper's structure (eqn 19, constant gains) and minimizes the largest spectral radius
over the equilibria (a smooth log-sum-exp bound, L-BFGS with continuation, several
starts, a small penalty on the gain size).

The tangential components of the force integral (scheme 1) and of p_c (scheme 2) are
exactly neutral (f stays normal to the plane, so f_d - f has no tangential part): they
are removed before eigenvalues are taken.
"""
from __future__ import annotations

import math
from dataclasses import replace
from typing import NamedTuple, Sequence

import numpy as np
from scipy.optimize import minimize

from .closedloop import SampledLoop
from .control import CompositeController, ControllerParams
from .params import ContactParams
from .plant import Plant

__all__ = ["DesignPoint", "LoopMatrices", "loop_matrices", "spectral_radius", "design_structured_gains",
           "nominal_lead",
           "path_equilibria", "task_validity", "robust_matrices", "design_for", "K_E_SET",
           "GAIN_MARGIN", "slow_system_eigenvalues", "slow_goal_radius", "unmodelled_matrices",
           "goal_point", "BEYOND_REACH",
           "QUICK_PATH_START", "QUICK_ZERO_FALLBACK",
           "goal_spectral_radius", "instability_cause", "nominal_plant",
           "quick_design"]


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


class LoopMatrices(NamedTuple):
    """A0 (N, N), B_u (N, 2), C (2m, N) of the reduced sampled loop at one equilibrium;
    X_star the fixed point (full coordinates of :class:`SampledLoop`)."""
    A0: np.ndarray
    B_u: np.ndarray
    C: np.ndarray
    X_star: np.ndarray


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


#: how :func:`task_validity`'s reason ends when an equilibrium of the task does not exist
BEYOND_REACH = "does not exist: beyond the arm's reach"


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
    from .closedloop import contact_equilibrium
    from .statics import static_equilibrium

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


def _ending_at(prm: ControllerParams, contact: ContactParams, point: DesignPoint):
    """prm's trajectory set to end at the equilibrium ``point``: in contact, p_d is the
    point of the undeformed plane ``contact`` below p (eqn 25) and f_d = f (eqn 26); in
    free space p_d = p and f_d = 0."""
    p = np.asarray(point.p, float)
    if point.contact:
        nv = np.asarray(contact.n, float)
        p = p - nv * float(nv @ (p - np.asarray(contact.p_o, float)))
    return replace(prm.trajectory, p_goal=tuple(p), f_goal=tuple(map(float, point.f)))


def goal_point(contact: ContactParams, trajectory) -> DesignPoint:
    """The design point of a task's goal on the plane ``contact``: eqn 25's equilibrium
    for the trajectory's p_goal, f_goal (:func:`flexarm.closedloop.equilibrium_eqn25`),
    or p_goal in free space when the plane exerts no force (k_e = 0)."""
    from .closedloop import equilibrium_eqn25
    eq = equilibrium_eqn25(contact, trajectory.p_goal, trajectory.f_goal)
    if eq is None:
        return DesignPoint(tuple(map(float, trajectory.p_goal)), (0.0, 0.0), False)
    return DesignPoint(tuple(map(float, eq[0])), tuple(map(float, eq[1])))


def loop_matrices(plant: Plant, prm: ControllerParams, point: DesignPoint,
                  h_int: float = 1e-3, ctrl_arm=None) -> LoopMatrices:
    """A0, B_u, C of the sampled loop at a design point; the controller's arm model is
    ``ctrl_arm`` (default the plant's; it may have fewer modes per link).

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
                                                 trajectory=_ending_at(prm, plant.contact,
                                                                      point)))
    L = SampledLoop(plant, ctrl, h_int=h_int, delay=point.delay)
    X = L.case_fixed_point(p_eq, f_eq)        # with a delay, the torque is appended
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

    Xr = T @ X
    C = np.column_stack([(fast_vars(Xr + eps * e) - fast_vars(Xr - eps * e)) / (2 * eps)
                         for e in np.eye(X.size)])
    return LoopMatrices(A[np.ix_(keep, keep)], point.gain * B[keep], C[:, keep], X)


def slow_system_eigenvalues(arm, prm: ControllerParams, point: DesignPoint,
                            k_e: float = 50.0, h_int: float = 1e-3,
                            contact: ContactParams | None = None) -> np.ndarray:
    """Eigenvalues of the sampled slow system alone at an equilibrium: the controller's
    slow law (eqns 20-21 or 27-31, with eqn 7) on the equivalent rigid arm of eqn 13,
    theta'' = B_bar_tt^-1 (tau - c_bar - g_bar - J_bar^T f), f by eqn 23 at the rigid
    tip k(theta, 0) on the plane ``contact`` (default: that of
    ``flexarm.params.ContactParams`` with stiffness ``k_e``; free space if
    ``point.contact`` is false).  The controller holds tau over
    each sample T_s (it measures delta = 0); the arm is integrated by RK4 with steps
    <= h_int [s].

    Tikhonov's theorem, on which the composite design rests (section 3), asks this
    system to be stable by itself: then u_f only has to damp the fast one.  Returns the
    eigenvalues of the one-sample map (complex, state theta, dtheta and the scheme's
    force states), less the exactly neutral ones (the tangential force integral or
    p_c; in free space also the normal one).  Its largest modulus is what the slow gains
    allow the whole loop in the limit of stiff links (eps -> 0); on the flexible arm
    the fast action moves it by order eps.
    """
    from .contact import contact_force
    from .control import ControllerState
    from .statics import rigid_inverse_kinematics
    contact = ContactParams(k_e=float(k_e)) if contact is None else contact
    if not point.contact:
        contact = replace(contact, k_e=0.0)
    traj = _ending_at(prm, contact, point)
    zero = tuple((0.0,) * arm.n_delta for _ in range(2))   # no u_f (and no gains designed)
    ctrl = CompositeController(arm, replace(prm, fast_control=False, K1=zero, K2=zero,
                                            trajectory=traj))
    k_hold = int(round((max(traj.t_move, traj.t_force) + 1.0) / prm.T_s))
    nsub, h = _plant_steps(prm.T_s, h_int)
    m = arm.n_delta
    dz = np.zeros(m)

    def force(theta):                                   # eqn 23 at the rigid tip
        return contact_force(arm.overbar_terms(theta, np.zeros(2)).p, contact)

    def rhs(y, tau):                                    # eqn 13 with eqn 7's tau
        t = arm.overbar_terms(y[:2], y[2:])
        dd = np.linalg.solve(t.B[:2, :2], tau - t.c[:2] - t.g[:2] - t.J[:, :2].T @ force(y[:2]))
        return np.concatenate([y[2:], dd])

    s1 = prm.scheme == 1

    def phi(Y):                   # Y = [theta, dtheta, xi] or [theta, dtheta, p_c, dp_c]
        z2 = np.zeros(2)
        cs = ControllerState(k_hold, Y[4:6] if s1 else z2, z2 if s1 else Y[4:6],
                             z2 if s1 else Y[6:8], dz, dz)
        out, cs = ctrl.step(cs, Y[:2], Y[2:4], dz, dz, force(Y[:2]))
        y = Y[:4].copy()
        for _ in range(nsub):
            k1 = rhs(y, out.tau)
            k2 = rhs(y + 0.5 * h * k1, out.tau)
            k3 = rhs(y + 0.5 * h * k2, out.tau)
            y = y + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + rhs(y + h * k3, out.tau))
        return np.concatenate([y, cs.xi] if s1 else [y, cs.p_c, cs.dp_c])

    def jac(Y, eps=1e-7):
        return np.column_stack([(phi(Y + eps * e) - phi(Y - eps * e)) / (2 * eps)
                                for e in np.eye(Y.size)])

    p_eq = np.asarray(point.p, float)
    off = p_eq - np.asarray(traj.p_goal, float)
    Y = np.concatenate([rigid_inverse_kinematics(arm, p_eq), np.zeros(2)]
                       + ([prm.k_P * off / prm.k_I if prm.k_I > 0 else np.zeros(2)] if s1
                          else [off, np.zeros(2)]))
    for _ in range(30):                                 # Newton on phi(Y) = Y
        r = phi(Y) - Y
        A = jac(Y)
        if np.abs(r).max() < 1e-11:
            break
        Y = Y + np.linalg.lstsq(A - np.eye(Y.size), -r, rcond=None)[0]
    else:
        raise RuntimeError(f"no fixed point of the slow system (residual {np.abs(r).max():.2e})")
    # the neutral integrators (f has no tangential part; none acts in free space) give 1
    lam = np.linalg.eigvals(A)
    return lam[np.abs(lam - 1.0) > 1e-7]


def spectral_radius(mats: Sequence[LoopMatrices], K1, K2) -> np.ndarray:
    """Spectral radius of the sampled loop with gains K1, K2 (2, m) at each equilibrium."""
    K = np.hstack([np.asarray(K1, float), np.asarray(K2, float)])
    return np.array([np.abs(np.linalg.eigvals(M.A0 + M.B_u @ K @ M.C)).max() for M in mats])


def _lse(Kv, mats, beta, mu, m, lead):
    """Smooth maximum (log-sum-exp, sharpness beta) of |lambda| + lead[j] over every
    eigenvalue of every loop matrix j, plus mu |K|^2, and its gradient in K (flattened
    2 x 2m)."""
    K = Kv.reshape(2, 2 * m)
    eig = []
    for M in mats:
        w, V = np.linalg.eig(M.A0 + M.B_u @ K @ M.C)
        W = np.linalg.inv(V)
        eig.append((w, W @ M.B_u, M.C @ V))        # d lambda_i / dK = WB[i] (x) CV[:, i]
    mods = [np.maximum(np.abs(w), 1e-300) for w, _, _ in eig]
    top = max(a.max() + c for a, c in zip(mods, lead))
    total, g = 0.0, np.zeros((2, 2 * m))
    for (w, WB, CV), a, c in zip(eig, mods, lead):
        e = np.exp(beta * (a + c - top))
        total += e.sum()
        coef = e * np.conj(w) / a                    # weight of d|lambda_i| = Re(...)
        g += np.real((WB.T * coef) @ CV.T)
    return top + np.log(total) / beta + mu * Kv @ Kv, g.ravel() / total + 2 * mu * Kv


def design_structured_gains(mats: Sequence[LoopMatrices], n_starts: int = 8,
                            seed: int = 0, mu: float = 1e-5, K0=None, progress=None,
                            lead=None):
    """Minimize max spectral radius over ``mats`` with u_f = K1 dz_f/dt_f + K2 z_f.

    Parameters
    ----------
    mats : loop matrices at the design equilibria (:func:`loop_matrices`)
    n_starts : random starts besides zero gains (and K0 when given)
    seed : seed of the random starts (the design is deterministic)
    mu : penalty on |K|^2, keeps gains moderate
    K0 : optional (K1, K2) to start from
    progress : optional ``progress(done, total, best_rho)``, called after each start
    lead : optional (len(mats),) offsets added to each point's radius in the objective
        (default 0): max_j (rho_j + lead_j) is minimized, so a point with lead 0.005 is
        held 0.005 below the worst point with lead 0 (:func:`nominal_lead`)

    Returns
    -------
    (K1, K2, rho) : gains (2, m) and the spectral radius at each equilibrium.
    """
    m = mats[0].C.shape[0] // 2
    lead = np.zeros(len(mats)) if lead is None else np.asarray(lead, float)
    rng = np.random.default_rng(seed)
    starts = [np.zeros(4 * m)]
    if K0 is not None:
        starts.append(np.hstack([np.asarray(K0[0], float), np.asarray(K0[1], float)]).ravel())
    starts += [rng.normal(0.0, 0.3, 4 * m) for _ in range(n_starts)]
    best = (np.inf, None)
    for i, K in enumerate(starts, 1):
        for beta in (30.0, 100.0, 300.0, 1000.0, 3000.0):
            K = minimize(_lse, K, args=(mats, beta, mu, m, lead), jac=True,
                         method="L-BFGS-B", options={"maxiter": 3000}).x
        Kr = K.reshape(2, 2 * m)
        r = (spectral_radius(mats, Kr[:, :m], Kr[:, m:]) + lead).max()
        if r < best[0]:
            best = (r, Kr)
        if progress is not None:
            progress(i, len(starts), best[0])
    Kr = best[1]
    return Kr[:, :m].copy(), Kr[:, m:].copy(), spectral_radius(mats, Kr[:, :m], Kr[:, m:])


#: environment stiffnesses [N/m] the preset fast gains are designed over: the envelope's
#: range (parallel control needs no model of the environment, so one K1, K2 must hold
#: for all of them)
K_E_SET = (20.0, 50.0, 100.0, 200.0, 500.0)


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

#: whether a quick design that ends unstable from the warm start runs again from zero
#: gains, per scheme.  Measured (python -m flexarm.design --scheme N --quick --set
#: T_s=0.01, docs/controller.md): scheme 1 with its k_P = 150 presets went from 1.006
#: to 0.9915 (9.0 s in all; the present presets hold there from the warm start, 0.988);
#: scheme 2 from 1.057 to 1.014, still unstable, in 15.5 s instead of 7.7, so it has none
QUICK_ZERO_FALLBACK = {1: True, 2: False}


def robust_matrices(arm, prm: ControllerParams, k_e_set=K_E_SET, h_int: float = 1e-3,
                    quick: bool = False, gains=None, progress=None):
    """Loop matrices and design points over a set of environments and a gain margin:
    for each k_e in ``k_e_set`` the :func:`nominal_plant` with that stiffness and the
    task's :func:`path_equilibria` (torque at once, 1 ms and one sample late), each
    also with u_f scaled by every factor in ``gains`` (default: the scheme's
    :data:`GAIN_MARGIN`).  ``quick`` keeps the whole path only for ``prm.k_e_nominal``
    and for the other k_e the goal (and the path's start with the goal's force, where
    :data:`QUICK_PATH_START`), and the other gains only at the goal on k_e_nominal.
    Points without an equilibrium (beyond the arm's reach) are left out, except for
    k_e_nominal.  Returns (mats, [(k_e, DesignPoint)])."""
    nsub, h = _plant_steps(prm.T_s, h_int)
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
        for pt in pts:
            at_goal = at(pt, pts[4])
            if quick and ke != prm.k_e_nominal and not (
                    at_goal or (QUICK_PATH_START[prm.scheme] and at(pt, pts[0]))):
                continue
            try:
                M = loop_matrices(plant, prm, pt, h)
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
                        h_int: float = 1e-3):
    """Loop matrices with unmodelled dynamics: the plant has one more mode per link
    than ``arm`` (undamped, as the paper's links), the controller models ``arm`` and
    measures the first modes of each link; the task's :func:`path_equilibria` on each
    plane of stiffness k_e in ``k_e_set`` with each plant-step delay in ``delays``
    (default: the torque at once and one plant step late; one whole sample late both
    schemes' presets lose undamped third modes, 1.0065-1.0212, docs/controller.md).
    Returns
    (mats, [(k_e, DesignPoint, "unmodelled mode")])."""
    from .model import FlexibleArm
    _, h = _plant_steps(prm.T_s, h_int)
    ap = arm.params
    bigger = FlexibleArm(replace(ap, link1=replace(ap.link1, n_modes=ap.link1.n_modes + 1,
                                                   damping=ap.link1.damping + (0.0,)),
                                 link2=replace(ap.link2, n_modes=ap.link2.n_modes + 1,
                                               damping=ap.link2.damping + (0.0,))))
    tr = prm.trajectory
    mats, tags = [], []
    for ke in k_e_set:
        plant = nominal_plant(bigger, replace(prm, k_e_nominal=float(ke)))
        for pt in path_equilibria(tr.p_start, tr.p_goal, tr.f_goal, plant.contact,
                                  delays=tuple(delays)):
            mats.append(loop_matrices(plant, prm, pt, h, ctrl_arm=arm))
            tags.append((float(ke), pt, "unmodelled mode"))
    return mats, tags


def nominal_lead(prm: ControllerParams, tags, lead: float) -> np.ndarray:
    """Offsets for :func:`design_structured_gains`' ``lead``: ``lead`` for the design
    points on the plane the controller assumes (k_e_nominal, u_f unscaled, the plant
    modelled), 0 for the others.  The design then holds the task's own environment
    ``lead`` below the worst of the others: the nominal plane gets the damping the
    paper's u_f claim needs, the other planes keep stability."""
    return np.array([lead if (t[0] == prm.k_e_nominal and t[1].gain == 1.0 and len(t) == 2)
                     else 0.0 for t in tags])


def design_for(prm: ControllerParams, arm=None, k_e_set=K_E_SET, gains=None,
               n_starts: int = 8, seed: int = 0, mu: float = 1e-5, K0=None, progress=None,
               unmodelled=(), lead: float = 0.0):
    """Design structured fast gains for slow gains ``prm`` over :func:`robust_matrices`
    (the task's path in every environment of ``k_e_set``, with the gain margin
    ``gains``), and over :func:`unmodelled_matrices` on the planes ``unmodelled``
    (k_e [N/m]; default none).  Returns (K1, K2, rho per
    design point, [(k_e, design point)]).  ``progress(message)`` receives one line per
    stage (linearization, each start)."""
    from .model import FlexibleArm
    from .params import ArmParams
    arm = FlexibleArm(ArmParams()) if arm is None else arm
    mats, tags = robust_matrices(arm, prm, k_e_set, gains=gains, progress=progress)
    if unmodelled:
        more, more_tags = unmodelled_matrices(arm, prm, unmodelled)
        mats, tags = mats + more, tags + more_tags
        if progress is not None:
            progress(f"linearized the sampled loop at {len(more)} design points with one "
                     "undamped mode more per link in the plant")
    report = None if progress is None else (
        lambda i, n, r: progress(f"start {i}/{n}: best worst-case spectral radius {r:.5f}"
                                 + (f" (with the nominal lead {lead:g})" if lead else "")))
    K1, K2, rho = design_structured_gains(mats, n_starts=n_starts, seed=seed, mu=mu, K0=K0,
                                          progress=report,
                                          lead=nominal_lead(prm, tags, lead))
    return K1, K2, rho, tags


def main(argv=None) -> int:
    """``python -m flexarm.design --scheme 1 --set k_F=50 --set k_I=250``: design the
    fast gains and print them as a presets literal.  ``--quick`` designs in a few
    seconds from the presets (what the controller FMU does with fast_gains = 4);
    ``--out FILE`` writes a gains file for ``python -m orchestrator run --gains FILE``."""
    import argparse
    import json
    import sys
    import time

    from .model import FlexibleArm
    from .params import ArmParams, LinkParams

    ap = argparse.ArgumentParser(prog="python -m flexarm.design", description=main.__doc__)
    ap.add_argument("--scheme", type=int, default=1, choices=(1, 2))
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="a field of ControllerParams (slow gains, T_s, k_e_nominal)")
    ap.add_argument("--arm", action="append", default=[], metavar="NAME=VALUE",
                    help="a field of ArmParams (m_p, J_p, ...) or EI, rho, length of both "
                    "links")
    ap.add_argument("--quick", action="store_true",
                    help="a few seconds: the task on k_e_nominal and the goal (scheme 2: and "
                    "the path's start) on the other k_e (else every design point in every "
                    "environment, 4-14 minutes)")
    ap.add_argument("--out", help="write the gains to this JSON file")
    ap.add_argument("--k-e", type=lambda v: tuple(float(x) for x in v.split(",")),
                    default=K_E_SET, metavar="K1,K2,...",
                    help="environment stiffnesses [N/m] to design over (default "
                    f"{','.join(f'{k:g}' for k in K_E_SET)})")
    ap.add_argument("--gain-margin", type=lambda v: tuple(float(x) for x in v.split(",") if x),
                    default=None, metavar="A,B",
                    help="also hold every design point with u_f scaled by these (default: "
                    "scheme 1 none, scheme 2 0.7,1.4)")
    ap.add_argument("--start", metavar="FILE", help="a gains file to start from (default: "
                    "the scheme's presets)")
    ap.add_argument("--starts", type=int, default=0,
                    help="random starts besides zero gains and the start gains (each some "
                    "minutes over the 135-405 design points)")
    ap.add_argument("--unmodelled", type=lambda v: tuple(float(x) for x in v.split(",") if x),
                    default=(), metavar="K1,K2,...",
                    help="also hold the plant with one undamped mode more per link than the "
                    "controller models, on planes of these stiffnesses [N/m] (the torque at "
                    "once and 1 ms late; default none)")
    ap.add_argument("--nominal-lead", type=float, default=0.0, metavar="D",
                    help="hold the design points on k_e_nominal this much below the worst "
                    "of the others (spectral radius; default 0: one worst case for all)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--mu", type=float, default=1e-5)
    args = ap.parse_args(argv)
    if not 0.0 <= args.nominal_lead < 0.1:
        print(f"error: --nominal-lead {args.nominal_lead:g} must be in [0, 0.1) (a margin "
              "of spectral radius)", file=sys.stderr)
        return 2
    from .presets import SLOW
    prm = ControllerParams(scheme=args.scheme, **SLOW[args.scheme])
    arm_prm = ArmParams()
    try:
        for item in args.set:
            name, _, value = item.partition("=")
            prm = replace(prm, **{name: float(value)})
        for item in args.arm:
            name, _, value = item.partition("=")
            if name in ("EI", "rho", "length"):
                arm_prm = replace(arm_prm, **{k: replace(getattr(arm_prm, k), **{name: float(value)})
                                              for k in ("link1", "link2")})
            else:
                arm_prm = replace(arm_prm, **{name: float(value)})
    except (TypeError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()

    def progress(msg):
        print(f"[{time.perf_counter() - t0:6.1f} s] {msg}", file=sys.stderr, flush=True)

    arm = FlexibleArm(arm_prm)
    if args.quick:
        K1, K2, rho = quick_design(arm, prm, progress=progress, lead=args.nominal_lead)
    else:
        from .presets import DESIGNED_GAINS
        K0 = DESIGNED_GAINS[args.scheme]
        if args.start:
            with open(args.start) as fh:
                g = json.load(fh)
            K0 = (g["K1"], g["K2"])
        K1, K2, rho, tags = design_for(prm, arm, k_e_set=args.k_e, gains=args.gain_margin,
                                       n_starts=args.starts,
                                       seed=args.seed, mu=args.mu, K0=K0, progress=progress,
                                       unmodelled=args.unmodelled, lead=args.nominal_lead)
        for tag, r in zip(tags, rho):
            ke, pt = tag[:2]
            print(f"# k_e = {ke:5g} p = ({pt.p[0]:.4f}, {pt.p[1]:.4f}) f = ({pt.f[0]:.2f}, "
                  f"{pt.f[1]:.2f}) {'contact' if pt.contact else 'free   '} delay {pt.delay} "
                  f"u_f x {pt.gain:g}  spectral radius {r:.5f}" + "".join(
                      f"  ({x})" for x in tag[2:]))
    progress(f"done: worst spectral radius {rho.max():.5f} over {rho.size} design points")
    fmt = lambda K: "(" + ", ".join("(" + ", ".join(f"{v:.6g}" for v in row) + ")"
                                    for row in K) + ")"
    print(f"K1 = {fmt(K1)}\nK2 = {fmt(K2)}")
    if args.out:
        from dataclasses import asdict
        with open(args.out, "w") as fh:
            json.dump({"K1": np.asarray(K1).tolist(), "K2": np.asarray(K2).tolist(),
                       "worst_spectral_radius": float(rho.max()),
                       "controller": {k: v for k, v in asdict(prm).items()
                                      if k not in ("K1", "K2")},
                       "arm": asdict(arm_prm)}, fh, indent=1)
        print(f"gains written to {args.out}", file=sys.stderr)
    return 0


def goal_spectral_radius(ctrl: CompositeController, h_int: float = 1e-3) -> np.ndarray:
    """Spectral radius of the sampled closed loop of ``ctrl`` (its own arm model and
    gains, u_f off when ``fast_control`` is false) at the goal equilibrium, with the new
    torque applied at once, one plant step late and one whole sample late: (3,).

    The controller needs no model of the environment; for this check it assumes
    :func:`nominal_plant` (eqn 25: the tip rests at p_goal + f_goal / k_e_nominal); with
    f_goal = 0 the goal is a point in free space.  h_int [s] is the plant step (made to
    divide T_s)."""
    prm = ctrl.params
    nsub, h = _plant_steps(prm.T_s, h_int)
    plant = nominal_plant(ctrl.arm, prm)
    pt = goal_point(plant.contact, prm.trajectory)
    m = ctrl.arm.n_delta
    K1, K2 = (ctrl.K1, ctrl.K2) if prm.fast_control else (np.zeros((2, m)), np.zeros((2, m)))
    return np.array([spectral_radius([loop_matrices(plant, prm, pt._replace(delay=d), h)],
                                     K1, K2)[0] for d in (0, 1, nsub)])


def slow_goal_radius(ctrl: CompositeController, k_e_set=(min(K_E_SET), max(K_E_SET)),
                     h_int: float = 1e-3):
    """The slow system alone (:func:`slow_system_eigenvalues`) at the goal of ``ctrl``'s
    task, on the plane it assumes (:func:`nominal_plant`) with k_e_nominal and each
    stiffness of ``k_e_set`` [N/m] (default the extremes of K_E_SET, 20 and 500: the
    force integral is slowest on the softest plane and least damped on the stiffest;
    in free space when f_goal = 0).  A plane on which the goal's equilibrium lies beyond
    the arm's reach (a large f_goal on a soft plane) is left out, as in
    :func:`robust_matrices`, except k_e_nominal's.  Returns (rho, k_e): the spectral
    radius on each plane evaluated (n,) and their stiffnesses (n,) [N/m]."""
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
    from .presets import SLOW
    if not prm.fast_control:
        return ("fast control is off: the slow law alone is unstable on this arm (the first "
                "flexible modes are inside its band); turn fast_control on")
    if prm.fast_gains == "paper":
        return ("the paper's printed K1, K2 do not stabilize this model (docs/controller.md); "
                "use fast_gains = 1 (designed)")
    if prm.fast_gains == "lq" or prm.K1 is not None:
        return ("these fast gains (LQ on eqn 15 or given K1, K2) do not stabilize the sampled "
                "loop; design gains with fast_gains = 4 or python -m flexarm.design --quick")
    preset = SLOW[prm.scheme]
    changed = [f"{k} = {getattr(prm, k):g} (preset {v:g})" for k, v in preset.items()
               if getattr(prm, k) != v]
    if changed:
        return (f"the designed K1, K2 are for scheme {prm.scheme}'s preset slow gains, not "
                f"for {', '.join(changed)}; design gains for these with fast_gains = 4 or "
                f"python -m flexarm.design --quick --scheme {prm.scheme} " + " ".join(
                    f"--set {k}={getattr(prm, k):g}" for k in preset
                    if getattr(prm, k) != preset[k]))
    return ("the designed K1, K2 do not cover this task, arm or environment (goal, payload, "
            "k_e_nominal, T_s); design gains for it with fast_gains = 4 or python -m "
            "flexarm.design --quick")


def _plant_steps(T_s: float, h_int: float):
    """(nsub, h): the fewest plant steps h <= h_int that make up one sample T_s."""
    nsub = max(1, int(math.ceil(T_s / h_int - 1e-9)))
    return nsub, T_s / nsub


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


def quick_design(arm, prm: ControllerParams, K0=None, progress=None,
                 k_e_set=K_E_SET, lead: float = 0.0):
    """Fast gains for the controller parameters ``prm`` on ``arm`` in a few seconds:
    the structured design of :func:`design_structured_gains` over the task's design
    points on the :func:`nominal_plant` and the goal (and, per :data:`QUICK_PATH_START`,
    the path's start) in each environment of ``k_e_set`` (:func:`robust_matrices` with
    ``quick``), warm-started from ``K0``
    (default: the preset gains of the scheme) with a short continuation; when that ends
    unstable (worst radius >= 1) and :data:`QUICK_ZERO_FALLBACK` says so for the
    scheme, the continuation is run again from zero gains (the first start of
    :func:`design_structured_gains`) and the better result kept, which doubles the time
    of such a design.
    ``lead``: the design points on k_e_nominal are held that much below the others
    (:func:`nominal_lead`).
    Deterministic.  Returns (K1, K2, rho per design point); the start is kept when the
    optimization does not improve on it."""
    from .presets import DESIGNED_GAINS

    mats, tags = robust_matrices(arm, prm, k_e_set, quick=True)
    offsets = nominal_lead(prm, tags, lead)
    m = arm.n_delta
    K0 = DESIGNED_GAINS[prm.scheme] if K0 is None else K0
    K0 = (np.asarray(K0[0], float), np.asarray(K0[1], float))
    if K0[0].shape != (2, m):
        K0 = (np.zeros((2, m)), np.zeros((2, m)))         # another number of modes
    best = [(spectral_radius(mats, *K0) + offsets).max(), K0]

    def continuation(label, K, betas):
        for i, beta in enumerate(betas, 1):      # 250 evaluations each: 3-10 s in all
            K = minimize(_lse, K, args=(mats, beta, 1e-5, m, offsets), jac=True,
                         method="L-BFGS-B", options={"maxiter": 1000, "maxfun": 250}).x
            Kr = K.reshape(2, 2 * m)
            r = (spectral_radius(mats, Kr[:, :m], Kr[:, m:]) + offsets).max()
            if r < best[0]:
                best[:] = r, (Kr[:, :m].copy(), Kr[:, m:].copy())
            if progress is not None:
                progress(f"quick design ({label}), stage {i}/{len(betas)}: worst spectral "
                         f"radius {best[0]:.5f}" + (f" (with the nominal lead {lead:g})"
                                                    if lead else ""))

    continuation("warm start", np.hstack(K0).ravel(), (100.0, 300.0, 1000.0, 3000.0))
    if spectral_radius(mats, *best[1]).max() >= 1.0 and QUICK_ZERO_FALLBACK[prm.scheme]:
        continuation("from zero gains", np.zeros(4 * m), (30.0, 100.0, 300.0, 1000.0))
    K1, K2 = best[1]
    return K1, K2, spectral_radius(mats, K1, K2)


if __name__ == "__main__":
    raise SystemExit(main())
