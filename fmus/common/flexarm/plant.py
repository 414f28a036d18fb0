"""The plant: flexible arm + compliant plane, as a first-order system x' = F(x, tau).

State x = [q; dq], shape (2 n,), n = 2 + m_1 + m_2 (12 for the paper's arm):
q = [theta (2) rad, delta (m) m], dq their rates.  Input tau (2,) [N m] joint torques,
held constant over a step.

:meth:`Plant.derivative` and :meth:`Plant.rk4_step` are the numpy reference;
:meth:`Plant.advance` integrates whole steps, in the compiled kernel when it is
available (see ``flexarm._ckernel``), with identical results to round-off.
"""
from __future__ import annotations

import ctypes
from dataclasses import dataclass, field

import numpy as np

from . import _ckernel
from .contact import contact_energy, contact_force
from .model import FlexibleArm
from .params import ArmParams, ContactParams

__all__ = ["Plant", "MAX_DEFLECTION"]

#: Largest tip deflection of a link, as a fraction of its length, inside the model's
#: validity (the case studies stay below 0.08).
MAX_DEFLECTION = 0.3


@dataclass(frozen=True, eq=False)
class Plant:
    """Arm in contact with the plane (eqns 5 and 23); immutable, no hidden state."""

    arm: FlexibleArm = field(default_factory=lambda: FlexibleArm(ArmParams()))
    contact: ContactParams = field(default_factory=ContactParams)
    use_kernel: bool = True

    def __post_init__(self) -> None:
        lib = _ckernel.load_kernel() if self.use_kernel and self.arm._kernel else None
        object.__setattr__(self, "_lib", lib)
        object.__setattr__(self, "_struct",
                           _ckernel.pack_model(self.arm, self.contact) if lib else None)
        object.__setattr__(self, "_struct_ref",
                           ctypes.byref(self._struct) if lib else None)

    @property
    def backend(self) -> str:
        """'c' when the compiled kernel integrates, else 'numpy'."""
        return "c" if self._lib is not None else "numpy"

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

    def advance(self, x, tau, h: float, n_steps: int = 1) -> np.ndarray:
        """n_steps RK4 steps of length h [s] from x (2n,) with tau (2,) held.

        Returns the new state (a new array).  Raises FloatingPointError when the state
        stops being finite (a diverging simulation) or B loses positive definiteness.
        """
        y = np.array(x, dtype=float)
        tau = np.ascontiguousarray(tau, dtype=float)
        if self._lib is not None:
            err = self._lib.flexarm_rk4(self._struct_ref, y.ctypes.data, tau.ctypes.data,
                                        float(h), int(n_steps))
        else:
            err = 0
            for _ in range(n_steps):
                try:
                    z = self.rk4_step(y, tau, h)
                except np.linalg.LinAlgError:
                    err = 2
                    break
                if not np.all(np.isfinite(z)):
                    err = 1
                    break
                y = z
        if err:
            why = "non-finite state" if err == 1 else "inertia matrix not positive definite"
            raise FloatingPointError(f"plant integration diverged: {why}")
        return y

    def simulate(self, x0, tau, t_end: float, h: float = 1e-3) -> np.ndarray:
        """Fixed-step RK4 from x0 over [0, t_end] with constant tau.

        Returns the states at the grid points, shape (N + 1, 2n), N = round(t_end / h).
        """
        N = int(round(t_end / h))
        xs = np.empty((N + 1, self.n_x))
        xs[0] = x0
        for k in range(N):
            xs[k + 1] = self.advance(xs[k], tau, h)
        return xs

    def outputs(self, x):
        """Tip position p (2,), velocity dp (2,), contact force f (2,) for state x."""
        n = self.arm.n_q
        q, dq = x[:n], x[n:]
        t = self.arm.terms(q, dq)
        return t.p, t.J @ dq, contact_force(t.p, self.contact)

    def observe(self, x):
        """(p, dp, f, energy) of state x from one evaluation of the dynamics terms:
        tip position (2,) [m], velocity (2,) [m/s], contact force (2,) [N], total
        energy [J]: kinetic + gravity + link elastic + contact spring."""
        n = self.arm.n_q
        q, dq = x[:n], x[n:]
        t = self.arm.terms(q, dq)
        Ue = 0.5 * float(q[2:] @ (self.arm.K * q[2:]))
        E = 0.5 * float(dq @ t.B @ dq) + t.U_g + Ue + contact_energy(t.p, self.contact)
        return t.p, t.J @ dq, contact_force(t.p, self.contact), E

    def energy(self, x) -> float:
        """Total energy [J]: kinetic + gravity + link elastic + contact spring."""
        return self.observe(x)[3]

    def tip_deflections(self, x) -> np.ndarray:
        """w_i(l_i) = phi_i(l_i)^T delta_i, the deflection of each link's tip (2,) [m]."""
        m1 = self.arm.params.link1.n_modes
        d = np.asarray(x)[2:self.arm.n_q]
        mo1, mo2 = self.arm.modes
        return np.array([mo1.phi_e @ d[:m1], mo2.phi_e @ d[m1:]])

    def invalid_state(self, x, max_deflection: float = MAX_DEFLECTION):
        """None while x is inside the model's validity, else why not: a non-finite
        value, or a link tip deflected by more than ``max_deflection`` times the link
        length (the assumed-modes model of small deflections no longer holds)."""
        if not np.all(np.isfinite(x)):
            return "the state is not finite"
        w = self.tip_deflections(x)
        lengths = np.array([lk.length for lk in self.arm.params.links])
        bad = np.abs(w) > max_deflection * lengths
        if bad.any():
            i = int(np.argmax(bad))
            return (f"the tip of link {i + 1} is deflected by {w[i]:.4g} m, more than "
                    f"{max_deflection:g} of its length {lengths[i]:g} m (small-deflection "
                    "model no longer valid)")
        return None
