"""Desired tip position and contact force (section 6): fifth-order polynomials with null
initial and final first and second derivatives."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Tuple

import numpy as np

from .params import _as_tuple, bounded, check_fields

__all__ = ["quintic", "Trajectory"]


def quintic(t: float, duration: float, start, goal):
    """Point-to-point quintic s(t) = start + (goal - start) (10 r^3 - 15 r^4 + 6 r^5),
    r = t / duration clipped to [0, 1].

    Returns (value, first derivative, second derivative), each shaped like ``start``.
    """
    start = np.asarray(start, dtype=float)
    d = np.asarray(goal, dtype=float) - start
    if duration <= 0.0 or t >= duration:
        return start + d, 0.0 * d, 0.0 * d
    if t <= 0.0:
        return start.copy(), 0.0 * d, 0.0 * d
    r = t / duration
    r2 = r * r
    s = r2 * r * (10.0 - 15.0 * r + 6.0 * r2)
    ds = 30.0 * r2 * (1.0 - 2.0 * r + r2) / duration
    dds = 60.0 * r * (1.0 - 3.0 * r + 2.0 * r2) / duration ** 2
    return start + s * d, ds * d, dds * d


@dataclass(frozen=True)
class Trajectory:
    """p_d(t) from ``p_start`` to ``p_goal`` in ``t_move`` s; f_d(t) from 0 to ``f_goal``
    in ``t_force`` s.  Defaults: section 6."""

    p_start: Tuple[float, float] = bounded((0.55, -0.55), unit="m")
    p_goal: Tuple[float, float] = bounded((0.55, -0.35), unit="m")
    t_move: float = bounded(5.0, 0.0, unit="s")
    f_goal: Tuple[float, float] = bounded((5.0, 0.0), unit="N")
    t_force: float = bounded(1.0, 0.0, unit="s")

    def __post_init__(self) -> None:
        for name in ("p_start", "p_goal", "f_goal"):
            object.__setattr__(self, name, _as_tuple(name, getattr(self, name), 2))
        check_fields(self)

    def p_d(self, t: float):
        """(p_d, dp_d, ddp_d) at time t, each (2,) [m, m/s, m/s^2]."""
        return quintic(t, self.t_move, self.p_start, self.p_goal)

    def f_d(self, t: float):
        """(f_d, df_d, ddf_d) at time t, each (2,) [N, N/s, N/s^2]."""
        return quintic(t, self.t_force, (0.0, 0.0), self.f_goal)
