"""The discrete composite force/position controller (sections 3-5).

Sampled at T_s (default 5 ms); at each sample t_k = k T_s it reads theta, dtheta,
delta, ddelta and the contact force f, and holds the joint torques

    tau = g_theta(theta, delta) + J_theta^T(theta, delta) f + u_s + u_f      (eqns 7, 16)

until the next sample.

Slow control, scheme 1 (regulation, eqns 20-21)::

    u_s = J_bar_theta^T(theta) k_P (p_r - p) - k_D dtheta
    p_r = p_d + k_P^-1 (k_F (f_d - f) + k_I xi),    xi_{k+1} = xi_k + T_s (f_d - f)_k

Slow control, scheme 2 (inverse dynamics tracking, eqns 27-31)::

    u_s = B_bar_tt J_bar_theta^-1 (a_s - h_bar) + c_bar_theta
    a_s = ddp_r + k_D (dp_r - dp) + k_P (p_r - p),   p_r = p_d + p_c
    k_A ddp_c + k_V dp_c = f_d - f                 (exact zero-order-hold discretization)

Integral action along the plane (an extension, ``k_It`` > 0; 0 is the paper's law): in
both schemes p_r gains k_It eta, eta_{k+1} = eta_k + T_s P_t (p_d - p), P_t = I - n n^T
with n = f_goal / |f_goal| the normal the task presses along (P_t = I when f_goal = 0).
Along the normal the force integral acts; along the plane nothing else removes the
static error a wrong model leaves (its gravity compensation, eqn 7, and its static
deflections), docs/robustness.md.

As in the paper, the measured f and the tip position p = k(theta, delta) (and its rate
J dq) replace the slow variables.

Fast control (eqn 19) on z = K delta (eqn 8)::

    u_f = K1 dz_f/dt_f + K2 z_f,   z_f = z - z_s,   dz_f/dt_f = epsilon K ddelta

with z_s from eqn 12.  Optional washout (``tau_w`` > 0, an extension; 0 is eqn 19 as
printed): z_f is replaced by z_f - w, w its first-order low-pass (time constant tau_w),
so u_f vanishes at every equilibrium even when the controller's model of the arm is not
the plant (a payload or EI mismatch leaves K delta - z_s != 0 at rest, and a standing
u_f would bias the tip along the plane, where the slow law has no integral action).
Likewise (``tau_v`` > 0) dz_f/dt_f is replaced by dz_f/dt_f - v, v its low-pass: eqn 19
neglects dz_s/dt, so during a slow motion or force build-up epsilon K ddelta follows
epsilon dz_s/dt and K1 turns it into a slow u_f that the washout removes.
While the actuators saturate, u_f is bounded by ``u_f_share`` tau_max per joint before
tau is clipped (an extension; the presets leave it at 1, tau only clipped).
By eqn 11, H_dd^-1 H_td^T = -B_dt B_tt^-1, so
z_s = -B_dt B_tt^-1 (u_s - c_t) - c_d - g_d - J_d^T f.  The paper evaluates these terms
at delta = 0 ("overbar"); with static deflections of 18 % of the link that leaves a
standing u_f at equilibrium, so by default they are evaluated at the measured state
(``z_s_at_state=True``), which makes z_f = 0 exactly at every equilibrium.

K1, K2 (``fast_gains``): by default the structured gains designed on the sampled
closed loop (:mod:`flexarm.design`, :mod:`flexarm.presets`); the paper's printed
matrices; or the paper's method, a discrete LQ design on the fast system (eqn 15)
sampled at T_s (in the fast time scale, T_s / epsilon) at the initial configuration
(:func:`design_fast_gains`); :func:`law_gains`.  The quick design on the sampled loop
(``fast_gains = "quick"``) is made above this module, by :func:`flexarm.gains.fast_gains`,
and given to the controller (:func:`flexarm.gains.controller_for`).
"""
from __future__ import annotations

import ctypes
import math
from dataclasses import dataclass, field
from typing import NamedTuple, Optional, Tuple

import numpy as np

from . import _ckernel
from .model import FlexibleArm
from .params import _as_tuple, bounded, check_fields
from .presets import DESIGNED_GAINS, PAPER_K1, PAPER_K2, TAU_W
from .statics import static_equilibrium
from .trajectory import Trajectory

__all__ = ["ControllerParams", "ControllerState", "ControlOutput", "FastDesign",
           "CompositeController", "design_fast_gains", "fast_system", "law_gains",
           "PAPER_K1", "PAPER_K2", "BUMPLESS_TIP_TOLERANCE"]

#: ``bumpless`` starts the washouts at the first sample's z_f, dz_f/dt_f only when that
#: sample is consistent with a start at the task's beginning: the tip it measures (the
#: model's k(theta, delta)) within this distance [m] of the path's start p_start.  A
#: wrong model of +-10 % (lengths 2 %) puts it up to 16 mm off
#: (benchmarks/robust_model.py's plants); a master that starts every connector at 0
#: gives theta = 0, the tip at (L1 + L2, 0), 0.71 m from the cases' start, and that
#: sample's nonsense is not latched into the washouts (docs/robustness.md).
BUMPLESS_TIP_TOLERANCE = 0.05


@dataclass(frozen=True)
class ControllerParams:
    """Gains, sampling, trajectory and fast design of the composite controller.

    Slow gains of the paper (section 6): scheme 1 k_P = 100, k_D = 4, k_F = 100,
    k_I = 500; scheme 2 k_P = 100, k_D = 22, k_A = 0.7813, k_V = 13.75.  The defaults
    are the presets of :data:`flexarm.presets.SLOW` (scheme 1 k_P = 300, k_D = 8,
    k_F = 1, k_I = 15, tau_v = 0.1 s; scheme 2 k_A = 0.7, k_V = 7), retuned to hold for
    k_e from 20 to 500 N/m without being told k_e (docs/controller.md) and a 10 % error
    in every arm parameter (docs/robustness.md), with ``bumpless`` washouts.  Scheme 2's
    preset also has k_P = 200 and k_D = 22, where the defaults here are scheme 1's: use
    :func:`flexarm.cases.case_params` (or ``scheme_defaults``) for either case.
    Units: k_P [N/m] (scheme
    1) or [1/s^2] (scheme 2), k_D [N m s/rad] or [1/s], k_F [-], k_I [1/s],
    k_A [N s^2/m], k_V [N s/m].

    Fast gains (eqn 19), by ``fast_gains``:

    - ``"designed"`` (default): the structured gains designed on the sampled closed loop
      for the preset slow gains of the scheme (:mod:`flexarm.presets`, made by
      :mod:`flexarm.design`);
    - ``"paper"``: the K1, K2 printed in section 6;
    - ``"lq"``: discrete LQ on eqn 15 at the initial configuration (the paper's
      method) with weights ``q_z`` on z_f, ``q_dz`` on dz_f/dt_f, ``r`` on u_f;
    - ``"quick"``: designed for these parameters and this arm
      (:func:`flexarm.design.quick_design`, a few seconds, warm-started from the
      presets, on the plane the controller assumes: ``k_e_nominal``); build such a
      controller with :func:`flexarm.gains.controller_for`;
    - ``"auto"``: ``"designed"`` at the presets' design point, ``"quick"`` off it
      (:func:`flexarm.gains.fast_gains`; the controller FMU's default);
    - explicit ``K1``, ``K2`` (2 x m tuples) override all of these.
    """

    scheme: int = bounded(1, 1, 2)
    fast_control: bool = True
    k_P: float = bounded(300.0, 0.0, lo_open=True)
    k_D: float = bounded(8.0, 0.0)
    k_F: float = bounded(1.0, 0.0)
    k_I: float = bounded(15.0, 0.0, unit="1/s")
    k_A: float = bounded(0.7, 0.0, lo_open=True, unit="N.s2/m")
    k_V: float = bounded(7.0, 0.0, lo_open=True, unit="N.s/m")
    #: the lower bound keeps a doStep's work bounded (at most MAX_SAMPLES samples)
    T_s: float = bounded(0.005, 1e-4, 0.1, unit="s")
    trajectory: Trajectory = field(default_factory=Trajectory)
    q_z: float = bounded(1.0, 0.0)
    q_dz: float = bounded(1.0, 0.0)
    r: float = bounded(1.0, 0.0, lo_open=True)
    fast_gains: str = "designed"
    K1: Optional[Tuple[Tuple[float, ...], ...]] = None
    K2: Optional[Tuple[Tuple[float, ...], ...]] = None
    z_s_at_state: bool = True
    #: washout time constant of z_f [s] (0: eqn 19 as printed): u_f = K1 dz_f/dt_f +
    #: K2 (z_f - w), dw/dt = (z_f - w) / tau_w, exact ZOH at T_s; the designed gains
    #: are made for the default (flexarm.presets.TAU_W)
    tau_w: float = bounded(TAU_W, 0.0, unit="s")
    #: washout time constant of dz_f/dt_f [s] (0: eqn 19 as printed): u_f = K1 (dz_f/dt_f
    #: - v) + K2 (z_f - w), dv/dt = (dz_f/dt_f - v) / tau_v, exact ZOH at T_s
    tau_v: float = bounded(0.1, 0.0, unit="s")
    #: tip kinematics in the slow law: "exact" k(theta, delta) (default, as the paper
    #: says), "rigid" k(theta, 0) or "first_order" k(theta, 0) + J_delta delta (for
    #: analysis: benchmarks/paper_gains_variants.py)
    slow_kinematics: str = "exact"
    #: actuator limit per joint: tau is clipped to [-tau_max, tau_max] (the case
    #: studies peak at 7.4 and 2.1 N m); while a joint saturates the force integral xi
    #: and the washout states w, v are held (anti-windup by conditional integration)
    tau_max: Tuple[float, float] = bounded((20.0, 20.0), 0.0, lo_open=True, unit="N.m")
    #: while the actuators saturate, the fast action yields first: |u_f_i| is bounded
    #: by u_f_share * tau_max_i before tau is clipped (an extension; 1, both presets:
    #: tau is only clipped).  With scheme 1's previous slow gains (k_P = 150, k_F = 0,
    #: their slow system unstable on stiff planes) the unbounded fast law overturned
    #: the saturated slow law after a large disturbance (a master's zero first sample:
    #: 5 ms at the torque limit); with the present ones 1 recovers the most
    #: (docs/controller.md, "Self-check, actuator limit").
    u_f_share: float = bounded(1.0, 0.0, 1.0, lo_open=True)
    #: contact stiffness the controller assumes for its own stability check (the control
    #: law itself needs no model of the environment): flexarm.design.goal_spectral_radius
    k_e_nominal: float = bounded(50.0, 0.0, lo_open=True, unit="N/m")
    #: integral gain along the plane [1/s] (0: the paper's law): p_r gains k_It eta,
    #: eta the integral of P_t (p_d - p) (eqns 20, 27 extended; docs/robustness.md)
    k_It: float = bounded(0.0, 0.0, unit="1/s")
    #: the washouts start at the first sample's z_f and dz_f/dt_f (w, v), so u_f starts
    #: at 0, when that sample's tip is within BUMPLESS_TIP_TOLERANCE of p_start (an
    #: extension, on in both presets; False: they start at 0, and a model error's static
    #: z_f at the start kicks u_f: scheme 2 lost 2 of 33 wrong plants that way,
    #: docs/robustness.md).  On the nominal plant started at rest z_f = 0 there, so it
    #: changes nothing
    bumpless: bool = True

    def __post_init__(self) -> None:
        if self.scheme not in (1, 2):
            raise ValueError(f"scheme = {self.scheme!r} must be 1 (regulation) or 2 (tracking)")
        object.__setattr__(self, "tau_max", _as_tuple("tau_max", self.tau_max, 2))
        check_fields(self)
        if (self.K1 is None) != (self.K2 is None):
            raise ValueError("K1 and K2 must be given together")
        if self.slow_kinematics not in ("exact", "rigid", "first_order"):
            raise ValueError(f"slow_kinematics = {self.slow_kinematics!r} must be 'exact', "
                             "'rigid' or 'first_order'")
        if self.fast_gains not in ("designed", "paper", "lq", "quick", "auto"):
            raise ValueError(f"fast_gains = {self.fast_gains!r} must be 'designed', 'paper', "
                             "'lq', 'quick' or 'auto'")


class ControllerState(NamedTuple):
    """Discrete controller state, updated once per sample.

    k : sample index (t_k = k T_s); xi (2,) force-error integral [N s] (scheme 1);
    p_c (2,) [m], dp_c (2,) [m/s] compliance offset of eqn 31 (scheme 2); w (m,) [N]
    the low-pass of z_f removed by the washout (zero while ``tau_w`` = 0); v (m,) [N]
    the low-pass of dz_f/dt_f (zero while ``tau_v`` = 0); eta (2,) [m s] the integral of
    the position error along the plane (zero while ``k_It`` = 0; None reads as zero);
    first: true before the run's first sample (the washouts start there with
    ``bumpless``).
    """
    k: int
    xi: np.ndarray
    p_c: np.ndarray
    dp_c: np.ndarray
    w: np.ndarray
    v: np.ndarray
    eta: Optional[np.ndarray] = None
    first: bool = False


class ControlOutput(NamedTuple):
    """Held over [t_k, t_k + T_s): tau, u_s, u_f [N m] (2,); p_d, p [m], f_d [N] (2,)."""
    tau: np.ndarray
    u_s: np.ndarray
    u_f: np.ndarray
    p_d: np.ndarray
    f_d: np.ndarray
    p: np.ndarray


class FastDesign(NamedTuple):
    """K1, K2 (2, m); Ad (2m, 2m), Bd (2m, 2) the fast system sampled at T_s; rho the
    spectral radius of Ad + Bd [K2 K1]."""
    K1: np.ndarray
    K2: np.ndarray
    Ad: np.ndarray
    Bd: np.ndarray
    rho: float


def fast_system(arm: FlexibleArm, theta) -> Tuple[np.ndarray, np.ndarray]:
    """Continuous fast system eqn 15 in t_f = t / epsilon, state [z_f; dz_f/dt_f].

    Returns A (2m, 2m) and B (2m, 2) with the overbar terms at ``theta`` (2,).
    """
    r = arm.rigid_terms(theta, np.zeros(2))
    m = arm.n_delta
    Kh = np.diag(arm.K / arm.K.min())
    A = np.zeros((2 * m, 2 * m))
    A[:m, m:] = np.eye(m)
    A[m:, :m] = -Kh @ r.H_dd
    B = np.zeros((2 * m, 2))
    B[m:] = Kh @ r.H_td.T
    return A, B


def _eta(state: ControllerState) -> np.ndarray:
    """state.eta (2,) [m s]; zeros where it is None (a state made without it)."""
    return np.zeros(2) if state.eta is None else np.asarray(state.eta, dtype=float)


def _lowpass_gain(T: float, tau: float) -> float:
    """a in y_{k+1} = y_k + a (x_k - y_k): the first-order low-pass dy/dt = (x - y) / tau
    with x held over T, exactly; 0 (y stays) for tau = 0."""
    return -math.expm1(-T / tau) if tau > 0 else 0.0


def _zoh(A, B, T):
    n, p = B.shape
    M = np.zeros((n + p, n + p))
    M[:n, :n] = A
    M[:n, n:] = B
    from scipy.linalg import expm        # here: importing flexarm stays light
    E = expm(M * T)
    return E[:n, :n], E[:n, n:]


def design_fast_gains(arm: FlexibleArm, theta, T_s: float, q_z: float = 1.0,
                      q_dz: float = 1.0, r: float = 1.0) -> FastDesign:
    """Discrete LQ design of u_f = K1 dz_f/dt_f + K2 z_f on eqn 15 sampled at T_s.

    Minimizes sum_k (q_z |z_f|^2 + q_dz |dz_f/dt_f|^2 + r |u_f|^2) for the fast
    system with zero-order hold over T_s / epsilon in the fast time scale.
    theta (2,) [rad]: the configuration for the configuration-dependent terms.
    """
    A, B = fast_system(arm, theta)
    m = arm.n_delta
    Ad, Bd = _zoh(A, B, T_s / arm.epsilon)
    Q = np.diag([q_z] * m + [q_dz] * m)
    R = r * np.eye(2)
    from scipy.linalg import solve_discrete_are
    P = solve_discrete_are(Ad, Bd, Q, R)
    Kd = np.linalg.solve(R + Bd.T @ P @ Bd, Bd.T @ P @ Ad)
    K2, K1 = -Kd[:, :m], -Kd[:, m:]
    rho = float(np.abs(np.linalg.eigvals(Ad - Bd @ Kd)).max())
    return FastDesign(K1, K2, Ad, Bd, rho)


def law_gains(arm: FlexibleArm, prm: ControllerParams) -> Tuple[np.ndarray, np.ndarray]:
    """The fast gains K1, K2 (2, m) of ``prm`` that need no design on the sampled loop:
    the given ``prm.K1``, ``prm.K2``; the presets' designed gains of the scheme
    (``"designed"``) or the paper's printed ones (``"paper"``), both for 2 + 2 modes;
    or LQ on eqn 15 at the initial configuration (``"lq"``, :func:`design_fast_gains`).
    ``fast_gains = "quick"`` or ``"auto"`` raises ValueError: that design is
    :func:`flexarm.gains.fast_gains`."""
    shape = (2, arm.n_delta)
    if prm.K1 is not None:
        K1 = np.array(prm.K1, dtype=float)
        K2 = np.array(prm.K2, dtype=float)
        if K1.shape != shape or K2.shape != shape:
            raise ValueError(f"K1 and K2 must be {shape[0]} x {shape[1]}")
    elif prm.fast_gains in ("quick", "auto"):
        raise ValueError(f"fast_gains = {prm.fast_gains!r} is designed on the sampled loop: "
                         "build the controller with flexarm.gains.controller_for(arm, params), or "
                         "give K1, K2")
    elif prm.fast_gains == "lq":
        theta0 = static_equilibrium(arm, prm.trajectory.p_start).theta
        d = design_fast_gains(arm, theta0, prm.T_s, prm.q_z, prm.q_dz, prm.r)
        K1, K2 = d.K1, d.K2
    else:
        K1, K2 = (PAPER_K1, PAPER_K2) if prm.fast_gains == "paper" \
            else DESIGNED_GAINS[prm.scheme]
        K1, K2 = np.array(K1, dtype=float), np.array(K2, dtype=float)
        if K1.shape != shape:
            raise ValueError(f"fast_gains = {prm.fast_gains!r} has gains for 2 + 2 modes; "
                             f"this arm has {arm.params.n_modes}: give K1, K2 or "
                             "use fast_gains='lq'")
    return K1, K2


@dataclass(frozen=True, eq=False)
class CompositeController:
    """The composite controller for one arm model; immutable, state passed explicitly.

    ``step(state, theta, dtheta, delta, ddelta, f)`` returns the held outputs and the
    next state.  ``K1``, ``K2`` (2, m): the fast gains in use; given (e.g. designed by
    :func:`flexarm.gains.controller_for` for ``fast_gains = "quick"``) or, by default,
    :func:`law_gains` of ``params``.  ``params`` is kept as given either way.
    """

    arm: FlexibleArm
    params: ControllerParams = field(default_factory=ControllerParams)
    K1: Optional[np.ndarray] = None
    K2: Optional[np.ndarray] = None

    def __post_init__(self) -> None:
        prm = self.params
        if (self.K1 is None) != (self.K2 is None):
            raise ValueError("K1 and K2 must be given together")
        if self.K1 is None:
            K1, K2 = law_gains(self.arm, prm)
        else:
            K1, K2 = np.array(self.K1, dtype=float), np.array(self.K2, dtype=float)
            shape = (2, self.arm.n_delta)
            if K1.shape != shape or K2.shape != shape:
                raise ValueError(f"K1 and K2 must be {shape[0]} x {shape[1]}")
        K1.setflags(write=False)
        K2.setflags(write=False)
        object.__setattr__(self, "K1", K1)
        object.__setattr__(self, "K2", K2)
        object.__setattr__(self, "_tau_max", np.array(prm.tau_max))
        # exact discretization of k_A ddp_c + k_V dp_c = e (scheme 2)
        a = prm.k_V / prm.k_A
        E = math.exp(-a * prm.T_s)
        object.__setattr__(self, "_pc_map",
                           ((1.0, (1.0 - E) / a, (prm.T_s - (1.0 - E) / a) / prm.k_V),
                            (0.0, E, (1.0 - E) / prm.k_V)))
        # the washouts' low-passes of z_f (w) and of dz_f/dt_f (v)
        object.__setattr__(self, "_a_w", _lowpass_gain(prm.T_s, prm.tau_w))
        object.__setattr__(self, "_a_v", _lowpass_gain(prm.T_s, prm.tau_v))
        # P_t (2, 2): the plane's directions, orthogonal to the goal force's
        fg = np.asarray(prm.trajectory.f_goal, dtype=float)
        nf = float(np.linalg.norm(fg))
        P_t = np.eye(2) - (np.outer(fg, fg) / nf ** 2 if nf > 0.0 else 0.0)
        P_t.setflags(write=False)
        object.__setattr__(self, "_P_t", P_t)
        # the compiled law (flexarm_control_step) where the arm's kernel is there
        lib = _ckernel.load_kernel() if self.arm._kernel is not None else None
        law = _ckernel.pack_law(self.arm, prm, K1, K2, self._pc_map, self._a_w,
                                self._a_v, P_t, BUMPLESS_TIP_TOLERANCE) \
            if lib is not None else None
        object.__setattr__(self, "_lib", lib)
        object.__setattr__(self, "_law", law)
        object.__setattr__(self, "_law_ref", ctypes.byref(law) if law is not None else None)

    @property
    def backend(self) -> str:
        """'c' when the compiled law takes the samples, else 'numpy'."""
        return "c" if self._law is not None else "numpy"

    def pack_state(self, state: ControllerState) -> np.ndarray:
        """The state as one float64 vector [k, xi (2), p_c (2), dp_c (2), w (m), v (m),
        eta (2), first (1 or 0)]."""
        return np.concatenate([[float(state.k)], state.xi, state.p_c, state.dp_c, state.w,
                               state.v, _eta(state), [1.0 if state.first else 0.0]])

    def unpack_state(self, S) -> ControllerState:
        """Inverse of :meth:`pack_state` (copies)."""
        m = self.arm.n_delta
        S = np.array(S, dtype=float)
        return ControllerState(int(S[0]), S[1:3], S[3:5], S[5:7], S[7:7 + m],
                               S[7 + m:7 + 2 * m], S[7 + 2 * m:9 + 2 * m],
                               bool(S[9 + 2 * m]))

    def native_law(self):
        """(address of ``int flexarm_control_step(const void *law, double *state, const
        double *meas, double *out)``, address of its law) for native callers: one
        sample on the packed state (:meth:`pack_state`), meas = [theta, dtheta, delta,
        ddelta, f], out = [tau, u_s, u_f, p_d, f_d, p]; 0 or non-zero with state and out
        unchanged.  None without the compiled kernel.  The law lives as long as self."""
        if self._law is None:
            return None
        return (ctypes.cast(self._lib.flexarm_control_step, ctypes.c_void_p).value,
                ctypes.addressof(self._law))

    def initial_state(self) -> ControllerState:
        z = np.zeros(2)
        m = self.arm.n_delta
        return ControllerState(0, z, z.copy(), z.copy(), np.zeros(m), np.zeros(m), z.copy(),
                               True)

    def _washouts(self, state: ControllerState, z_f, dz_f, p):
        """(w, v) the sample uses: the state's, or with ``bumpless`` at the run's first
        sample z_f and dz_f/dt_f themselves (u_f starts at 0) when the measured tip p
        (2,) [m] is within :data:`BUMPLESS_TIP_TOLERANCE` of the path's start."""
        if self.params.bumpless and state.first:
            d = np.asarray(p, dtype=float) - np.asarray(self.params.trajectory.p_start,
                                                         dtype=float)
            if math.sqrt(d[0] * d[0] + d[1] * d[1]) <= BUMPLESS_TIP_TOLERANCE:
                return np.array(z_f, dtype=float), np.array(dz_f, dtype=float)
        return state.w, state.v

    def _fast_variables(self, full, rig, u_s, delta, ddelta, f):
        """(dz_f/dt_f, z_f), each (m,) [N]: eqns 8, 12 (before the washout)."""
        arm = self.arm
        src = full if self.params.z_s_at_state else rig
        B, c, g, Jd = src.B, src.c, src.g, src.J[:, 2:]
        # eqn 12 with H_dd^-1 H_td^T = -B_dt B_tt^-1 (eqn 11)
        z_s = -B[2:, :2] @ np.linalg.solve(B[:2, :2], u_s - c[:2]) - c[2:] - g[2:] - Jd.T @ f
        z_f = arm.K * np.asarray(delta, dtype=float) - z_s
        dz_f = arm.epsilon * arm.K * np.asarray(ddelta, dtype=float)
        return dz_f, z_f

    def _evaluate(self, state, theta, dtheta, delta, ddelta, f):
        """Terms at the measured state and at delta = 0, and the slow law, for one
        sample: (full, rig, dtheta, f, (u_s, xi, p_c, dp_c, p_d, f_d))."""
        theta = np.asarray(theta, dtype=float)
        dtheta = np.asarray(dtheta, dtype=float)
        delta = np.asarray(delta, dtype=float)
        f = np.asarray(f, dtype=float)
        dq = np.concatenate([dtheta, ddelta])
        full = self.arm.terms(np.concatenate([theta, delta]), dq)
        rig = self.arm.overbar_terms(theta, dtheta)
        return full, rig, f, self._slow(state, full, rig, dtheta, delta, dq, f)

    def _packed(self, state, theta, dtheta, delta, ddelta, f):
        meas = np.concatenate([np.asarray(a, dtype=float).ravel()
                               for a in (theta, dtheta, delta, ddelta, f)])
        if meas.size != 6 + 2 * self.arm.n_delta:
            raise ValueError(f"the measurements have {meas.size} values; this controller "
                             f"needs {6 + 2 * self.arm.n_delta}")
        return self.pack_state(state), meas

    def fast_variables(self, state: ControllerState, theta, dtheta, delta, ddelta, f):
        """(dz_f/dt_f - v, z_f - w), each (m,), that ``step`` would feed to eqn 19 (for
        analysis, whether or not u_f acts): :meth:`fast_variables_reference` in the
        compiled kernel when it is available (equal to round-off)."""
        if self._law is not None:
            S, meas = self._packed(state, theta, dtheta, delta, ddelta, f)
            fz = np.empty(2 * self.arm.n_delta)
            if not self._lib.flexarm_fast_variables(self._law_ref, S.ctypes.data,
                                                    meas.ctypes.data, fz.ctypes.data):
                m = self.arm.n_delta
                return fz[:m], fz[m:]
        return self.fast_variables_reference(state, theta, dtheta, delta, ddelta, f)

    def fast_variables_reference(self, state: ControllerState, theta, dtheta, delta,
                                 ddelta, f):
        """:meth:`fast_variables` in numpy (the reference)."""
        full, rig, f, slow = self._evaluate(state, theta, dtheta, delta, ddelta, f)
        dz_f, z_f = self._fast_variables(full, rig, slow[0], delta, ddelta, f)
        w, v = self._washouts(state, z_f, dz_f, full.p)
        return dz_f - v, z_f - w

    def _slow_tip(self, full, rig, delta, dq):
        """Tip position p (2,) [m] and velocity (2,) [m/s] the slow law uses
        (``slow_kinematics``): "exact" k(theta, delta) and J dq; "rigid" k(theta, 0) and
        J_theta(theta, 0) dtheta; "first_order" k(theta, 0) + J_delta(theta, 0) delta and
        J(theta, 0) dq."""
        kin = self.params.slow_kinematics
        if kin == "exact":
            return full.p, full.J @ dq
        if kin == "rigid":
            return rig.p, rig.J[:, :2] @ dq[:2]
        return rig.p + rig.J[:, 2:] @ delta, rig.J @ dq

    def _slow(self, state, full, rig, dtheta, delta, dq, f):
        """u_s (2,), the next (xi, p_c, dp_c, eta), and p_d, f_d: eqns 20-21 or 27-31
        (with the integral along the plane, ``k_It``)."""
        prm = self.params
        t = state.k * prm.T_s
        p, dp = self._slow_tip(full, rig, delta, dq)
        p_d, dp_d, ddp_d = prm.trajectory.p_d(t)
        f_d = prm.trajectory.f_d(t)[0]
        e_f = f_d - f
        xi, p_c, dp_c, eta = state.xi, state.p_c, state.dp_c, _eta(state)
        p_i = prm.k_It * eta                      # the integral action along the plane
        if prm.k_It > 0:                          # else eta stays (no drifting state)
            eta = eta + prm.T_s * (self._P_t @ (p_d - p))
        if prm.scheme == 1:
            p_r = p_d + (prm.k_F * e_f + prm.k_I * xi) / prm.k_P + p_i
            u_s = rig.J[:, :2].T @ (prm.k_P * (p_r - p)) - prm.k_D * dtheta
            xi = xi + prm.T_s * e_f
        else:
            ddp_c = (e_f - prm.k_V * dp_c) / prm.k_A
            p_r, dp_r, ddp_r = p_d + p_c + p_i, dp_d + dp_c, ddp_d + ddp_c
            a_s = ddp_r + prm.k_D * (dp_r - dp) + prm.k_P * (p_r - p)
            u_s = rig.B[:2, :2] @ np.linalg.solve(rig.J[:, :2], a_s - rig.h) + rig.c[:2]
            (a11, a12, b1), (_, a22, b2) = self._pc_map
            p_c, dp_c = a11 * p_c + a12 * dp_c + b1 * e_f, a22 * dp_c + b2 * e_f
        return u_s, xi, p_c, dp_c, eta, p_d, f_d

    def step(self, state: ControllerState, theta, dtheta, delta, ddelta, f):
        """One sample of the control law at t_k = state.k * T_s: :meth:`step_reference`,
        in the compiled kernel when it is available (the two agree to round-off,
        tests/test_kernel.py); where the kernel declines (a singular system, a
        non-finite torque) the reference takes the sample and says why."""
        if self._law is None:
            return self.step_reference(state, theta, dtheta, delta, ddelta, f)
        S, meas = self._packed(state, theta, dtheta, delta, ddelta, f)
        out = np.empty(12)
        if self._lib.flexarm_control_step(self._law_ref, S.ctypes.data, meas.ctypes.data,
                                          out.ctypes.data):
            return self.step_reference(state, theta, dtheta, delta, ddelta, f)
        return (ControlOutput(out[0:2], out[2:4], out[4:6], out[6:8], out[8:10], out[10:12]),
                self.unpack_state(S))

    def step_reference(self, state: ControllerState, theta, dtheta, delta, ddelta, f):
        """One sample of the control law at t_k = state.k * T_s (numpy, the reference).

        Parameters
        ----------
        state : ControllerState
        theta, dtheta : (2,) [rad], [rad/s];  delta, ddelta : (m,) [m], [m/s]
        f : (2,) [N] measured force of the arm on the environment

        Returns
        -------
        (ControlOutput, ControllerState) : outputs held until t_{k+1}, next state.
        """
        prm = self.params
        full, rig, f, (u_s, xi, p_c, dp_c, eta, p_d, f_d) = self._evaluate(
            state, theta, dtheta, delta, ddelta, f)
        w0, v0 = w, v = state.w, state.v         # the washouts at this sample
        if prm.fast_control:
            dz_f, z_f = self._fast_variables(full, rig, u_s, delta, ddelta, f)
            w0, v0 = self._washouts(state, z_f, dz_f, full.p)
            u_f = self.K1 @ (dz_f - v0) + self.K2 @ (z_f - w0)
            w = w0 + self._a_w * (z_f - w0)
            v = v0 + self._a_v * (dz_f - v0)
        else:
            u_f = np.zeros(2)
        base = full.g[:2] + full.J[:, :2].T @ f + u_s
        lim = self._tau_max
        if np.any(np.abs(base + u_f) > lim):    # actuators saturate: the fast action
            u_f_lim = prm.u_f_share * lim       # yields first, the integral and the
            u_f = np.clip(u_f, -u_f_lim, u_f_lim)   # washout's low-passes are held
            xi, eta, w, v = state.xi, _eta(state), w0, v0
        tau = np.clip(base + u_f, -lim, lim)
        out = ControlOutput(tau, u_s, u_f, p_d, f_d, full.p)
        return out, ControllerState(state.k + 1, xi, p_c, dp_c, w, v, eta, False)

    def step_state(self, state: ControllerState, x, f):
        """:meth:`step` with the measurements taken from a plant state x = [q; dq]
        (2n,) (the controller's model has the plant's number of modes)."""
        n = self.arm.n_q
        return self.step(state, x[:2], x[n:n + 2], x[2:n], x[n + 2:], f)
