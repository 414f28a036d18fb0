"""Static initialization: the arm at rest with its tip at a given point, f = 0.

Unknowns theta (2) and delta (m); equations

    k(theta, delta) = p_target                       (eqn 3)
    K delta + g_delta(theta, delta) = 0              (eqn 5 at rest, no contact force)

The joint torques that hold this state are tau = g_theta(theta, delta) (eqn 7 with f = 0).
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .model import FlexibleArm

__all__ = ["StaticState", "rigid_inverse_kinematics", "static_equilibrium"]


class StaticState(NamedTuple):
    """theta (2,) [rad], delta (m,) [m], tau (2,) holding torques [N m],
    residual (2 + m,) of the equations above [m, N]."""
    theta: np.ndarray
    delta: np.ndarray
    tau: np.ndarray
    residual: np.ndarray


def rigid_inverse_kinematics(arm: FlexibleArm, p, elbow: int = 1) -> np.ndarray:
    """Joint angles of the undeformed arm reaching p (2,) [m]; elbow = +1 gives
    theta_2 > 0 (the paper's configuration), -1 the other branch."""
    l1, l2 = arm.l1, arm.l2
    x, y = float(p[0]), float(p[1])
    c2 = (x * x + y * y - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
    if not -1.0 <= c2 <= 1.0:
        raise ValueError(f"p = ({x}, {y}) is outside the workspace of the undeformed arm "
                         f"(reach {abs(l1 - l2)} .. {l1 + l2} m)")
    th2 = math.copysign(math.acos(c2), elbow)
    th1 = math.atan2(y, x) - math.atan2(l2 * math.sin(th2), l1 + l2 * math.cos(th2))
    return np.array([th1, th2])


def static_equilibrium(arm: FlexibleArm, p_target, elbow: int = 1,
                       tol: float = 1e-13) -> StaticState:
    """Solve theta, delta of the arm at rest under gravity with its tip at p_target.

    Parameters
    ----------
    arm : the model
    p_target : (2,) tip position [m]
    elbow : +1 (theta_2 > 0) or -1, selects the inverse-kinematics branch
    tol : tolerance on the residual

    Raises
    ------
    ValueError if p_target is unreachable or no equilibrium is found.
    """
    p_target = np.asarray(p_target, dtype=float)
    n = arm.n_q
    zero = np.zeros(n)

    def residual(z):
        t = arm.terms(z, zero)
        return np.concatenate([t.p - p_target, arm.K * z[2:] + t.g[2:]])

    def jac(z):
        t = arm.terms(z, zero)
        eps = 1e-7
        dg = np.empty((n - 2, n))
        for i in range(n):
            e = np.zeros(n)
            e[i] = eps
            dg[:, i] = (arm.terms(z + e, zero).g[2:] - arm.terms(z - e, zero).g[2:]) / (2 * eps)
        dg[:, 2:] += np.diag(arm.K)
        return np.vstack([t.J, dg])

    z0 = np.concatenate([rigid_inverse_kinematics(arm, p_target, elbow), np.zeros(n - 2)])
    from scipy.optimize import root      # here: importing flexarm stays light
    sol = root(residual, z0, jac=jac, method="hybr", options={"xtol": 1e-14})
    z = sol.x
    for _ in range(3):                                   # Newton polish
        r = residual(z)
        if np.abs(r).max() < tol:
            break
        z = z - np.linalg.solve(jac(z), r)
    r = residual(z)
    if not np.all(np.isfinite(r)) or np.abs(r).max() > 1e-9:
        raise ValueError(f"no static equilibrium found at p = {p_target.tolist()} "
                         f"(residual {np.abs(r).max():.3g})")
    g = arm.terms(z, zero).g
    return StaticState(theta=z[:2].copy(), delta=z[2:].copy(), tau=g[:2].copy(), residual=r)
