"""The plant: flexible arm + compliant plane, as a first-order system x' = F(x, tau).

State x = [q; dq], shape (2 n,), n = 2 + m_1 + m_2 (12 for the paper's arm):
q = [theta (2) rad, delta (m) m], dq their rates.  Inputs, held constant over a step:
tau (2,) [N m] joint torques and, optionally, f_ext (2,) [N] an external force on the
tip in the base frame (a disturbance; default 0), which enters eqn 5 as +J^T f_ext, the
path of the contact force: B ddq + ... = [tau; 0] - J^T (f - f_ext).

:meth:`Plant.derivative` and :meth:`Plant.rk4_step` are the numpy reference;
:meth:`Plant.step` is the one stepper (in place, state unchanged on failure, a status),
in the compiled kernel when it is available (see ``flexarm._ckernel``), with identical
results to round-off; :meth:`Plant.advance` is the same on a copy.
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

__all__ = ["Plant", "PlantDiverged", "MAX_DEFLECTION", "substeps"]

#: Largest tip deflection of a link, as a fraction of its length, inside the model's
#: validity (the case studies stay below 0.08).
MAX_DEFLECTION = 0.3


def substeps(h: float, h_int: float) -> int:
    """How many equal RK4 substeps of at most ``h_int`` [s] make up a step of ``h`` [s]:
    ceil(h / h_int), with a relative slack of 1e-9 so that h = n h_int gives n; at
    least 1.  Every caller that splits a step (the plant FMU, the in-process loop, the
    design's linearization, the master) uses this one rule; the substep is h / n."""
    return max(1, math.ceil(h / h_int - 1e-9))


class PlantDiverged(FloatingPointError):
    """The plant's integration failed: a non-finite state or an inertia matrix B that is
    not positive definite (``status`` 1 or 2, as :meth:`Plant.step` returns)."""

    def __init__(self, message: str, status: int):
        super().__init__(message)
        self.status = status


#: Reasons of a failed :meth:`Plant.step`, by status.
_WHY = {1: "plant integration diverged: non-finite state",
        2: "plant integration diverged: inertia matrix not positive definite"}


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
                           _ckernel.pack_model(self.arm, self.contact, MAX_DEFLECTION)
                           if lib else None)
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

    def derivative(self, x, tau, f_ext=None) -> np.ndarray:
        """dx/dt for state x (2n,), torques tau (2,) [N m] and the external tip force
        f_ext (2,) [N] (None: 0); returns (2n,).  Raises numpy.linalg.LinAlgError when
        B(q) is not positive definite."""
        n = self.arm.n_q
        q, dq = x[:n], x[n:]
        t = self.arm.terms(q, dq)
        f = contact_force(t.p, self.contact)
        if f_ext is not None:
            f = f - np.asarray(f_ext, dtype=float)     # net force of the tip on the world
        rhs = -t.c - t.g - t.J.T @ f
        rhs[2:] -= self.arm.K * q[2:] + self.arm.D * dq[2:]
        rhs[:2] += tau
        np.linalg.cholesky(t.B)     # LinAlgError when B is not positive definite, as the kernel
        return np.concatenate([dq, np.linalg.solve(t.B, rhs)])

    def rk4_step(self, x, tau, h: float, f_ext=None) -> np.ndarray:
        """One classical Runge-Kutta step of length h [s] with tau (and f_ext, if
        given) held."""
        d = self.derivative if f_ext is None else \
            (lambda y, u: self.derivative(y, u, f_ext))
        k1 = d(x, tau)
        k2 = d(x + 0.5 * h * k1, tau)
        k3 = d(x + 0.5 * h * k2, tau)
        k4 = d(x + h * k3, tau)
        return x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)

    def step(self, x: np.ndarray, tau, h: float, n_steps: int = 1,
             check: bool = True, f_ext=None) -> int:
        """The plant's one stepper: ``n_steps`` RK4 steps of length h [s] on the buffer
        ``x`` (2n,) float64, in place, with tau (2,) [N m] and the external tip force
        f_ext (2,) [N] (None: 0) held; with ``check`` then the
        model's validity (:meth:`invalid_state`).  Returns 0 with x advanced, or the
        reason with x unchanged: 1 a non-finite state, 2 B not positive definite, 3 a
        link tip beyond the validity bound (:meth:`why` says it in words).  The compiled
        kernel (``flexarm_step``) and the numpy reference keep the same contract."""
        if not (isinstance(x, np.ndarray) and x.dtype == np.float64
                and x.flags.c_contiguous and x.flags.writeable and x.shape == (self.n_x,)):
            raise ValueError(f"x must be a writable, contiguous float64 array of shape "
                             f"({self.n_x},)")
        if self._lib is not None:
            u = np.zeros(4)                             # the kernel's inputs [tau, f_ext]
            u[:2] = tau
            if f_ext is not None:
                u[2:] = f_ext
            return self._lib.flexarm_step(self._struct_ref, x.ctypes.data, u.ctypes.data,
                                          float(h), int(n_steps), int(check))
        tau = np.ascontiguousarray(tau, dtype=float)
        y = x
        for _ in range(n_steps):
            try:
                y = self.rk4_step(y, tau, h, f_ext)
            except np.linalg.LinAlgError:
                return 2
            if not np.all(np.isfinite(y)):
                return 1
        if check and self.invalid_state(y) is not None:
            return 3
        x[:] = y
        return 0

    def why(self, status: int, x, tau, h: float, n_steps: int = 1, f_ext=None) -> str:
        """The reason of a :meth:`step` from ``x`` that returned ``status`` != 0, in
        words (status 3: the step is taken again on a copy, to name the link and its
        deflection)."""
        if status == 3:
            return self.invalid_state(self.advance(x, tau, h, n_steps, f_ext)) or "status 3"
        return _WHY.get(status, f"status {status}")

    def advance(self, x, tau, h: float, n_steps: int = 1, f_ext=None) -> np.ndarray:
        """n_steps RK4 steps of length h [s] from x (2n,) with tau (2,) [N m] and f_ext
        (2,) [N] (None: 0) held, without the validity check: :meth:`step` on a copy.
        Returns the new state (x is not changed); raises :class:`PlantDiverged` (a
        FloatingPointError) when the state stops being finite or B loses positive
        definiteness."""
        y = np.array(x, dtype=float)
        err = self.step(y, tau, h, n_steps, check=False, f_ext=f_ext)
        if err:
            raise PlantDiverged(_WHY[err], err)
        return y

    def native_stepper(self):
        """(address of ``int flexarm_step_valid(const void *model, double *x, const double
        *u, double h, int n)``, address of its model) for native callers that step
        buffers of their own: :meth:`step` with ``check`` and u = [tau (2), f_ext (2)]
        (4 values), same statuses; None without the compiled kernel.  The model lives
        as long as this Plant."""
        if self._lib is None:
            return None
        return (ctypes.cast(self._lib.flexarm_step_valid, ctypes.c_void_p).value,
                ctypes.addressof(self._struct))

    def native_observer(self) -> int:
        """Address of ``void flexarm_observe(const void *model, const double *x, double
        *obs)``, :meth:`observe` for native callers (obs = [p, dp, f, energy], 7 values)
        with the model of :meth:`native_stepper`; 0 without the compiled kernel."""
        if self._lib is None:
            return 0
        return ctypes.cast(self._lib.flexarm_observe, ctypes.c_void_p).value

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
        """Tip position p (2,), velocity dp (2,), contact force f (2,) for state x: the
        first three of :meth:`observe`."""
        return self.observe(x)[:3]

    def observe(self, x):
        """(p, dp, f, energy) of state x from one evaluation of the dynamics terms:
        tip position (2,) [m], velocity (2,) [m/s], contact force (2,) [N], total
        energy [J]: kinetic + gravity + link elastic + contact spring.  In the compiled
        kernel when it is available (``flexarm_observe``, also the plant FMU's after a
        native step), else :meth:`observe_reference`; the two agree to round-off."""
        if self._lib is None:
            return self.observe_reference(x)
        x = np.ascontiguousarray(x, dtype=float)
        obs = np.empty(7)
        self._lib.flexarm_observe(self._struct_ref, x.ctypes.data, obs.ctypes.data)
        return obs[0:2], obs[2:4], obs[4:6], float(obs[6])

    def observe_reference(self, x):
        """:meth:`observe` in numpy (the reference)."""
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
