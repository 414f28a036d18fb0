"""The plant: flexible arm + compliant plane, as a first-order system x' = F(x, tau).

State x = [q; dq], shape (2 n,), n = 2 + m_1 + m_2 (12 for the paper's arm):
q = [theta (2) rad, delta (m) m], dq their rates.  Input tau (2,) [N m] joint torques,
held constant over a step.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .contact import contact_energy, contact_force
from .model import FlexibleArm
from .params import ArmParams, ContactParams

__all__ = ["Plant"]


@dataclass(frozen=True, eq=False)
class Plant:
    """Arm in contact with the plane (eqns 5 and 23); immutable, no hidden state."""

    arm: FlexibleArm = field(default_factory=lambda: FlexibleArm(ArmParams()))
    contact: ContactParams = field(default_factory=ContactParams)

    @property
    def n_x(self) -> int:
        """Length of the state vector, 2 n."""
        return 2 * self.arm.n_q

    def derivative(self, x, tau) -> np.ndarray:
        """dx/dt for state x (2n,) and torques tau (2,) [N m]; returns (2n,)."""
        n = self.arm.n_q
        q, dq = x[:n], x[n:]
        t = self.arm.terms(q, dq)
        f = contact_force(t.p, self.contact)
        rhs = -t.c - t.g - t.J.T @ f
        rhs[2:] -= self.arm.K * q[2:] + self.arm.D * dq[2:]
        rhs[:2] += tau
        return np.concatenate([dq, np.linalg.solve(t.B, rhs)])

    def rk4_step(self, x, tau, h: float) -> np.ndarray:
        """One classical Runge-Kutta step of length h [s] with tau held."""
        k1 = self.derivative(x, tau)
        k2 = self.derivative(x + 0.5 * h * k1, tau)
        k3 = self.derivative(x + 0.5 * h * k2, tau)
        k4 = self.derivative(x + h * k3, tau)
        return x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)

    def simulate(self, x0, tau, t_end: float, h: float = 1e-3) -> np.ndarray:
        """Fixed-step RK4 from x0 over [0, t_end] with constant tau.

        Returns the states at the grid points, shape (N + 1, 2n), N = round(t_end / h).
        """
        N = int(round(t_end / h))
        xs = np.empty((N + 1, self.n_x))
        xs[0] = x0
        for k in range(N):
            xs[k + 1] = self.rk4_step(xs[k], tau, h)
        return xs

    def outputs(self, x):
        """Tip position p (2,), velocity dp (2,), contact force f (2,) for state x."""
        n = self.arm.n_q
        q, dq = x[:n], x[n:]
        t = self.arm.terms(q, dq)
        return t.p, t.J @ dq, contact_force(t.p, self.contact)

    def energy(self, x) -> float:
        """Total energy [J]: kinetic + gravity + link elastic + contact spring."""
        n = self.arm.n_q
        q, dq = x[:n], x[n:]
        Ug, Ue = self.arm.potential_energy(q)
        return (self.arm.kinetic_energy(q, dq) + Ug + Ue
                + contact_energy(self.arm.tip_position(q), self.contact))
