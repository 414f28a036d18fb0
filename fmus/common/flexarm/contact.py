"""Unilateral elastic contact with a compliant plane (eqn 23).

    f = k_e n n^T (p - p_o)   while the tip penetrates, n^T (p - p_o) > 0,
    f = 0                     otherwise (the plane cannot pull).

f is the force exerted by the arm on the environment; on the arm it acts as -J^T f
(eqn 5).  The stored energy is k_e (n^T (p - p_o))^2 / 2 while in contact.
"""
from __future__ import annotations

import numpy as np

from .params import ContactParams

__all__ = ["penetration", "contact_force", "contact_energy"]


def penetration(p, contact: ContactParams) -> float:
    """n^T (p - p_o) [m]: positive inside the environment. p (2,) [m]."""
    n, po = contact.n, contact.p_o
    return n[0] * (p[0] - po[0]) + n[1] * (p[1] - po[1])


def contact_force(p, contact: ContactParams) -> np.ndarray:
    """Force of the arm on the plane, eqn 23, unilateral. p (2,) [m] -> f (2,) [N]."""
    s = penetration(p, contact)
    if s <= 0.0:
        return np.zeros(2)
    return contact.k_e * s * np.asarray(contact.n)


def contact_energy(p, contact: ContactParams) -> float:
    """Elastic energy stored in the plane [J]."""
    s = penetration(p, contact)
    return 0.5 * contact.k_e * s * s if s > 0.0 else 0.0
