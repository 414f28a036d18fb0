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
import math
from dataclasses import dataclass, field

import numpy as np

from . import _ckernel
from .contact import contact_energy, contact_force
from .model import FlexibleArm
from .params import ArmParams, ContactParams

__all__ = ["Plant", "MAX_DEFLECTION", "substeps"]

#: Largest tip deflection of a link, as a fraction of its length, inside the model's
#: validity (the case studies stay below 0.08).
MAX_DEFLECTION = 0.3


def substeps(h: float, h_int: float) -> int:
    """How many equal RK4 substeps of at most ``h_int`` [s] make up a step of ``h`` [s]:
    ceil(h / h_int), with a relative slack of 1e-9 so that h = n h_int gives n; at
    least 1.  Every caller that splits a step (the plant FMU, the in-process loop, the
    design's linearization, the master) uses this one rule; the substep is h / n."""
    return max(1, math.ceil(h / h_int - 1e-9))


def _diverged(err: int):
    why = "non-finite state" if err == 1 else "inertia matrix not positive definite"
    raise FloatingPointError(f"plant integration diverged: {why}")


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
        # rows of phi_i(l_i) over q: tip deflections as one product
        rows = np.zeros((2, self.arm.n_q))
        m1 = self.arm.params.link1.n_modes
        rows[0, 2:2 + m1] = self.arm.modes[0].phi_e
        rows[1, 2 + m1:] = self.arm.modes[1].phi_e
        object.__setattr__(self, "_tip_rows", rows)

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
            _diverged(err)
        return y

    def stepper(self, x: np.ndarray, tau: np.ndarray):
        """``step(h, n_steps)``: :meth:`advance` in place on the buffers ``x`` (2n,) and
        ``tau`` (2,) (float64, C-contiguous, kept alive by the caller), for callers that
        step often (one RK4 step per FMI call).  Raises like :meth:`advance`; ``x`` then
        holds the last finite state (compiled kernel) or the start (numpy path)."""
        if self._lib is None:
            def step(h: float, n_steps: int = 1) -> None:
                x[:] = self.advance(x, tau, h, n_steps)
            return step
        fn, model = self._lib.flexarm_rk4, self._struct_ref
        xp, tp = x.ctypes.data, tau.ctypes.data

        def step(h: float, n_steps: int = 1) -> None:
            err = fn(model, xp, tp, h, n_steps)
            if err:
                _diverged(err)
        return step

    def native_step(self, x: np.ndarray, tau: np.ndarray, h_int: float, max_substeps: int,
                    stale: np.ndarray, max_deflection: float = MAX_DEFLECTION):
        """(address of the kernel's ``flexarm_step_checked``, its context) for a native
        caller, or None without the compiled kernel.  The function advances the buffer
        ``x`` by a communication step h in ceil(h / h_int) RK4 substeps with the torques
        in ``tau``, sets ``stale[0] = 1`` and returns 0, or returns -1 with x unchanged
        when the step needs more than ``max_substeps`` or :meth:`invalid_state` would
        object.  The caller keeps the buffers and the context alive."""
        if self._lib is None:
            return None
        ctx = _ckernel.StepContext()
        ctx.M = ctypes.addressof(self._struct)
        ctx.x, ctx.tau, ctx.stale = x.ctypes.data, tau.ctypes.data, stale.ctypes.data
        ctx.h_int, ctx.max_substeps = float(h_int), float(max_substeps)
        ctx.tip1[:self.arm.n_q] = self._tip_rows[0].tolist()
        ctx.tip2[:self.arm.n_q] = self._tip_rows[1].tolist()
        ctx.w1_max = max_deflection * self.arm.l1
        ctx.w2_max = max_deflection * self.arm.l2
        fn = ctypes.cast(self._lib.flexarm_step_checked, ctypes.c_void_p).value
        return fn, ctx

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
        return self._tip_rows @ np.asarray(x)[:self.arm.n_q]

    def invalid_state(self, x, max_deflection: float = MAX_DEFLECTION):
        """None while x is inside the model's validity, else why not: a non-finite
        value, or a link tip deflected by more than ``max_deflection`` times the link
        length (the assumed-modes model of small deflections no longer holds)."""
        w1, w2 = (self._tip_rows @ x[:self.arm.n_q]).tolist()
        l1, l2 = self.arm.l1, self.arm.l2
        if abs(w1) <= max_deflection * l1 and abs(w2) <= max_deflection * l2 \
                and np.isfinite(x).all():
            return None                                   # the common case, cheaply
        if not np.all(np.isfinite(x)):
            return "the state is not finite"
        i, w, l = (0, w1, l1) if abs(w1) > max_deflection * l1 else (1, w2, l2)
        return (f"the tip of link {i + 1} is deflected by {w:.4g} m, more than "
                f"{max_deflection:g} of its length {l:g} m (small-deflection model no "
                "longer valid)")
