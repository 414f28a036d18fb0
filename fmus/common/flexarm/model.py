"""Kinematics and dynamics of the planar two-link flexible arm (eqns 2-6, 17).

Generalized coordinates  q = [theta_1, theta_2, delta_11 .. delta_1m1, delta_21 .. delta_2m2].

Kinematics (exact in delta)
---------------------------
Link i is a frame with origin p_i and angle alpha_i; a point at abscissa x of the link
sits at  r_i(x) = p_i + R(alpha_i) [x, w_i(x)]^T  with  w_i(x) = phi_i(x)^T delta_i (eqn 2).
The tip frame of link 1 is rotated by the tip slope w_1'(l_1) (as an angle, not the
linearized rotation matrix of De Luca & Siciliano 1991), so

    alpha_1 = theta_1,                  p_1 = 0,
    alpha_2 = theta_1 + theta_2 + phi_1'(l_1)^T delta_1,
    p_2 = R(alpha_1) [l_1, phi_1(l_1)^T delta_1]^T,
    p   = p_2 + R(alpha_2) [l_2, phi_2(l_2)^T delta_2]^T              (eqn 3).

Deflections enter the tip position exactly (no truncation in delta); only the axial
shortening of a bent beam is neglected, as in every assumed-modes model of this kind.

Dynamics (exact Lagrangian of this kinematics)
----------------------------------------------
The kinetic energy of each link, with the hub-2 mass folded into link 1's tip and the
payload mass into link 2's tip, reduces to the modal integrals int rho phi, int rho x phi,
int rho phi phi^T (no term of any order in delta is dropped).  Rotary inertias ride on
angles linear in q: hub 1 on theta_1, hub 2's stator on link 1's tip slope angle, its
rotor on alpha_2, the payload on alpha_2 + phi_2'(l_2)^T delta_2.  Then

    B(q) ddq + c(q, dq) + g(q) + [0; D ddelta + K delta] = [tau; 0] - J^T(q) f     (eqn 5)

with B = sum int J_r^T J_r dm (symmetric positive definite by construction),
c = sum int J_r^T (dJ_r/dt dq) dm (so dB/dt - 2C is skew-symmetric), g = dU_g/dq for
gravity g0 along -y.  Total energy T + U_g + delta^T K delta / 2 is conserved for
tau = 0, f = 0, D = 0.  Unlike De Luca & Siciliano's closed form, B here is not affine
in delta and its delta-delta block is not exactly m_i I (it is, to first order, at the
configuration the clamped-mass modes assume).

All functions take 1-D numpy arrays; shapes: q, dq (n,), n = 2 + m_1 + m_2 (6 for the
paper's arm); p, h (2,); J (2, n); B (n, n).
"""
from __future__ import annotations

import ctypes
import math
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np

from . import _ckernel
from .modes import clamped_mass_modes
from .params import ArmParams

__all__ = ["FlexibleArm", "DynamicsTerms", "RigidTerms", "with_damping_ratio"]


class DynamicsTerms(NamedTuple):
    """Everything eqn 5 and eqn 17 need at one state.

    B (n, n) [kg, kg m, kg m^2]; c, g (n,) [N, N m]; p (2,) [m]; J (2, n); h (2,) [m/s^2];
    U_g the gravity potential [J] (zero at y = 0).
    """
    B: np.ndarray
    c: np.ndarray
    g: np.ndarray
    p: np.ndarray
    J: np.ndarray
    h: np.ndarray
    U_g: float


class RigidTerms(NamedTuple):
    """"Overbar" terms at delta = 0, ddelta = 0 (eqns 12-14, 18).

    B (n, n) full inertia B_bar; H = B_bar^-1 (eqn 11) with blocks H_tt (2, 2),
    H_td (2, m), H_dd (m, m); B_tt (2, 2) rigid-equivalent inertia (eqn 14);
    c_t (2,), c_d (m,); g_t (2,), g_d (m,); J_t (2, 2), J_d (2, m); p, h (2,).
    """
    B: np.ndarray
    H_tt: np.ndarray
    H_td: np.ndarray
    H_dd: np.ndarray
    B_tt: np.ndarray
    c_t: np.ndarray
    c_d: np.ndarray
    g_t: np.ndarray
    g_d: np.ndarray
    J_t: np.ndarray
    J_d: np.ndarray
    p: np.ndarray
    h: np.ndarray


@dataclass(frozen=True, eq=False)
class FlexibleArm:
    """Assumed-modes model of the two-link arm, precomputed from :class:`ArmParams`.

    Immutable: build a new one (``FlexibleArm(params)``) to change a parameter.
    ``use_kernel=False`` keeps every evaluation in numpy.
    Attributes: ``params``, ``modes`` (two :class:`LinkModes`), ``n_q``, ``n_delta``,
    ``K`` and ``D`` (diagonals, (n_delta,)), ``epsilon`` = 1/sqrt(min K) (eqn 8).
    """

    params: ArmParams
    use_kernel: bool = True

    def __post_init__(self) -> None:
        prm = self.params
        (M1t, J1t), (M2t, J2t) = prm.modal_tip_loads
        L1, L2 = prm.links
        mo1 = clamped_mass_modes(L1.length, L1.rho, L1.EI, M1t, J1t, L1.n_modes)
        mo2 = clamped_mass_modes(L2.length, L2.rho, L2.EI, M2t, J2t, L2.n_modes)
        m1, m2 = L1.n_modes, L2.n_modes
        n = 2 + m1 + m2
        s1 = slice(2, 2 + m1)
        s2 = slice(2 + m1, n)
        l1, l2 = L1.length, L2.length

        def embed(vec, sl):
            out = np.zeros(n)
            out[sl] = vec
            return out

        # Link 1 with hub 2's mass at x = l_1; link 2 with the payload mass at x = l_2.
        mh2, mp = prm.m_h2, prm.m_p
        md1 = L1.mass * L1.d + mh2 * l1
        Jo1 = L1.J_o + mh2 * l1 ** 2
        v1 = mo1.v + mh2 * mo1.phi_e
        w1 = mo1.w + mh2 * l1 * mo1.phi_e
        Z1 = mo1.Z + mh2 * np.outer(mo1.phi_e, mo1.phi_e)
        M2 = L2.mass + mp
        md2 = L2.mass * L2.d + mp * l2
        Jo2 = L2.J_o + mp * l2 ** 2
        v2 = mo2.v + mp * mo2.phi_e
        w2 = mo2.w + mp * l2 * mo2.phi_e
        Z2 = mo2.Z + mp * np.outer(mo2.phi_e, mo2.phi_e)

        e0 = embed([1.0], slice(0, 1))
        e1 = embed([1.0], slice(1, 2))
        Phi1 = embed(mo1.phi_e, s1)
        dPhi1 = embed(mo1.dphi_e, s1)
        Phi2 = embed(mo2.phi_e, s2)
        dPhi2 = embed(mo2.dphi_e, s2)
        a2 = e0 + e1 + dPhi1                     # alpha_2 = a2 . q
        W1, W2, V2 = embed(w1, s1), embed(w2, s2), embed(v2, s2)
        Z1e = np.zeros((n, n)); Z1e[s1, s1] = Z1
        Z2e = np.zeros((n, n)); Z2e[s2, s2] = Z2

        # Constant part of B: rotary inertias on linear angles + terms of both links
        # that do not depend on q.
        J_rotor = prm.J_h2 * prm.J_h2_rotor
        J_stator = prm.J_h2 - J_rotor
        B0 = (prm.J_h1 * np.outer(e0, e0)
              + J_stator * np.outer(e0 + dPhi1, e0 + dPhi1)
              + J_rotor * np.outer(a2, a2)
              + prm.J_p * np.outer(a2 + dPhi2, a2 + dPhi2)
              + Jo1 * np.outer(e0, e0) + np.outer(e0, W1) + np.outer(W1, e0) + Z1e
              + Jo2 * np.outer(a2, a2) + np.outer(a2, W2) + np.outer(W2, a2) + Z2e)

        K = np.concatenate([mo1.k, mo2.k])
        c = dict(
            modes=(mo1, mo2), n_q=n, n_delta=m1 + m2, s1=s1, s2=s2, l1=l1, l2=l2,
            K=K, D=np.asarray(prm.D, dtype=float), epsilon=1.0 / math.sqrt(K.min()),
            md1=md1, v1=v1, Z1=Z1, M2=M2, md2=md2, v2=v2, Z2=Z2,
            phi1e=mo1.phi_e, dphi1e=mo1.dphi_e, phi2e=mo2.phi_e, dphi2e=mo2.dphi_e,
            e0=e0, Phi1=Phi1, Phi2=Phi2, a2=a2, V2=V2, B0=B0,
            Q=np.vstack([e0, Phi1]),            # basis of the columns of dp_2/dq
        )
        for k_, v_ in c.items():
            if isinstance(v_, np.ndarray):
                v_.setflags(write=False)
            object.__setattr__(self, k_, v_)
        lib = _ckernel.load_kernel() if self.use_kernel else None
        if lib is not None:
            struct = _ckernel.pack_model(self)
            object.__setattr__(self, "_struct", struct)          # keeps the struct alive
            object.__setattr__(self, "_kernel", (lib.flexarm_terms, ctypes.byref(struct)))
        else:
            object.__setattr__(self, "_kernel", None)

    # ------------------------------------------------------------------ kinematics
    def _frames(self, q):
        """Angles and link-1 tip quantities shared by all terms."""
        th1 = q[0]
        d1, d2 = q[self.s1], q[self.s2]
        u1 = float(self.phi1e @ d1)                  # w_1(l_1)
        beta = q[1] + float(self.dphi1e @ d1)        # alpha_2 - alpha_1
        u2 = float(self.phi2e @ d2)                  # w_2(l_2)
        return th1, th1 + beta, beta, u1, u2, d1, d2

    def tip_position(self, q) -> np.ndarray:
        """Tip position p = k(theta, delta), eqn 3. q (n,) -> (2,) [m]."""
        q = np.asarray(q, dtype=float)
        a1, a2, _, u1, u2, _, _ = self._frames(q)
        c1, s1, c2, s2 = math.cos(a1), math.sin(a1), math.cos(a2), math.sin(a2)
        return np.array([c1 * self.l1 - s1 * u1 + c2 * self.l2 - s2 * u2,
                         s1 * self.l1 + c1 * u1 + s2 * self.l2 + c2 * u2])

    def link_points(self, q, n: int = 21) -> np.ndarray:
        """Points along the deflected links (eqns 2-3): (2, n, 2) [m], link i's n points
        from its joint to its tip in the base frame.  The last point of link 2 is the tip
        position p = k(theta, delta)."""
        q = np.asarray(q, dtype=float)
        a1, a2, _, u1, _, d1, d2 = self._frames(q)
        out = np.empty((2, n, 2))
        base = np.zeros(2)
        for i, (a, mo, d) in enumerate(((a1, self.modes[0], d1), (a2, self.modes[1], d2))):
            x = np.linspace(0.0, mo.length, n)
            w = mo.shapes(x) @ d                        # w_i(x), eqn 2
            c, s = math.cos(a), math.sin(a)
            out[i, :, 0] = base[0] + c * x - s * w
            out[i, :, 1] = base[1] + s * x + c * w
            base = out[i, -1].copy()
        return out

    def jacobian(self, q) -> np.ndarray:
        """J = [J_theta J_delta] = dk/dq, eqn 4. q (n,) -> (2, n)."""
        return self.terms(q, np.zeros(self.n_q)).J

    def tip(self, q, dq):
        """p (2,), J (2, n), dp = J dq (2,) and h = dJ/dt dq (2,), eqns 3, 4, 17."""
        t = self.terms(q, dq)
        return t.p, t.J, t.J @ np.asarray(dq, dtype=float), t.h

    # ------------------------------------------------------------------ dynamics
    def terms(self, q, dq) -> DynamicsTerms:
        """B(q), c(q, dq), g(q) of eqn 5 and p, J, h of eqns 3, 4, 17 in one pass.

        Parameters
        ----------
        q, dq : (n,) generalized coordinates [rad, m] and velocities [rad/s, m/s]

        Computed by the compiled kernel when it is available, else by
        :meth:`terms_reference` (the two agree to round-off; tests/test_kernel.py).
        """
        if self._kernel is None:
            return self.terms_reference(q, dq)
        fn, ref = self._kernel
        n = self.n_q
        # one buffer [q, dq, B, c, g, p, J, h, U_g]: a single address for the kernel
        buf = np.empty(n * n + 7 * n + 5)
        buf[:n] = q
        buf[n:2 * n] = dq
        fn(ref, buf.ctypes.data)
        o = 2 * n
        B = buf[o:o + n * n].reshape(n, n)
        o += n * n
        c, g = buf[o:o + n], buf[o + n:o + 2 * n]
        o += 2 * n
        p, J = buf[o:o + 2], buf[o + 2:o + 2 + 2 * n].reshape(2, n)
        o += 2 + 2 * n
        return DynamicsTerms(B, c, g, p, J, buf[o:o + 2], float(buf[o + 2]))

    def terms_reference(self, q, dq) -> DynamicsTerms:
        """:meth:`terms` in numpy: the reference implementation of eqns 3-5, 17."""
        q = np.asarray(q, dtype=float)
        dq = np.asarray(dq, dtype=float)
        a1, a2, beta, u1, u2, d1, d2 = self._frames(q)
        l1, l2 = self.l1, self.l2
        c1, s1, c2, s2 = math.cos(a1), math.sin(a1), math.cos(a2), math.sin(a2)
        cb, sb = math.cos(beta), math.sin(beta)
        w1 = dq[0]                                     # d alpha_1 / dt
        w2 = float(self.a2 @ dq)                       # d alpha_2 / dt
        du1 = float(self.phi1e @ dq[self.s1])
        du2 = float(self.phi2e @ dq[self.s2])
        dd1, dd2 = dq[self.s1], dq[self.s2]
        Z1d1, Z2d2 = self.Z1 @ d1, self.Z2 @ d2
        vd2 = float(self.v2 @ d2)
        g0 = self.params.g0
        M2, md2 = self.M2, self.md2
        a2v, e0, V2 = self.a2, self.e0, self.V2

        # Link 2's frame: dp_2/dq in link-2 axes is Pt = [ra rb] Q (Q = [e0; Phi1]).
        ra = np.array([-cb * u1 + sb * l1, sb * u1 + cb * l1])
        rb = np.array([sb, cb])
        R = np.column_stack([ra, rb])
        Pt = R @ self.Q                                # (2, n)
        # Velocity-product acceleration of p_2 in link-2 axes.
        hp = -w1 * w1 * np.array([l1, u1]) + 2.0 * w1 * np.array([-du1, 0.0])
        ht = np.array([cb * hp[0] + sb * hp[1], -sb * hp[0] + cb * hp[1]])
        ms = np.array([md2, vd2])                      # int rho s dx of link 2
        Sms = np.array([-vd2, md2])

        # ---- B
        Ptv = Pt.T @ Sms
        Pty = Pt[1]
        B = self.B0.copy()
        B[0, 0] += float(d1 @ Z1d1)
        B += M2 * (Pt.T @ Pt)
        B += np.outer(Ptv, a2v) + np.outer(a2v, Ptv)
        B += np.outer(Pty, V2) + np.outer(V2, Pty)
        B += float(d2 @ Z2d2) * np.outer(a2v, a2v)

        # ---- c
        c = np.zeros(self.n_q)
        c[0] += 2.0 * w1 * float(d1 @ (self.Z1 @ dd1))
        c[self.s1] -= w1 * w1 * Z1d1
        fP = M2 * ht - w2 * w2 * ms + 2.0 * w2 * np.array([-float(self.v2 @ dd2), 0.0])
        c += Pt.T @ fP
        c += (float(Sms @ ht) + 2.0 * w2 * float(d2 @ (self.Z2 @ dd2))) * a2v
        c[self.s2] += self.v2 * ht[1] - w2 * w2 * Z2d2

        # ---- g (gravity along -y)
        g = np.zeros(self.n_q)
        vd1 = float(self.v1 @ d1)
        g[0] += g0 * (c1 * self.md1 - s1 * vd1)
        g[self.s1] += g0 * c1 * self.v1
        # link 2 translation with p_2: d(p_2,y)/dq = e0 (c1 l1 - s1 u1) + Phi1 c1
        g += g0 * M2 * ((c1 * l1 - s1 * u1) * e0 + c1 * self.Phi1)
        g += g0 * (c2 * md2 - s2 * vd2) * a2v + g0 * c2 * V2

        # ---- tip kinematics
        rot1 = np.array([[c1, -s1], [s1, c1]])
        rot2 = np.array([[c2, -s2], [s2, c2]])
        p2 = rot1 @ np.array([l1, u1])
        p = p2 + rot2 @ np.array([l2, u2])
        # J = dp_2/dq + R2 S s2e a2^T + R2 e_y phi2e^T E2
        J = rot2 @ Pt + np.outer(rot2 @ np.array([-u2, l2]), a2v) \
            + np.outer(rot2[:, 1], self.Phi2)
        h = rot2 @ (ht - w2 * w2 * np.array([l2, u2]) + 2.0 * w2 * np.array([-du2, 0.0]))
        return DynamicsTerms(B, c, g, p, J, h, self.potential_energy(q)[0])

    def mass_matrix(self, q) -> np.ndarray:
        """B(q), eqn 5, (n, n)."""
        return self.terms(q, np.zeros(self.n_q)).B

    def coriolis(self, q, dq) -> np.ndarray:
        """c(q, dq), Coriolis and centrifugal terms of eqn 5, (n,)."""
        return self.terms(q, dq).c

    def gravity(self, q) -> np.ndarray:
        """g(q) = dU_g/dq, gravity along -y, (n,)."""
        return self.terms(q, np.zeros(self.n_q)).g

    def elastic(self, q, dq) -> np.ndarray:
        """[0; D ddelta + K delta] of eqn 5, (n,)."""
        q = np.asarray(q, dtype=float)
        dq = np.asarray(dq, dtype=float)
        out = np.zeros(self.n_q)
        out[2:] = self.K * q[2:] + self.D * dq[2:]
        return out

    def potential_energy(self, q) -> tuple[float, float]:
        """(U_g, U_e): gravity potential (zero at y = 0) and elastic energy [J]."""
        q = np.asarray(q, dtype=float)
        a1, a2, _, u1, u2, d1, d2 = self._frames(q)
        c1, s1, c2, s2 = math.cos(a1), math.sin(a1), math.cos(a2), math.sin(a2)
        g0 = self.params.g0
        Ug = g0 * (s1 * self.md1 + c1 * float(self.v1 @ d1)
                   + self.M2 * (s1 * self.l1 + c1 * u1)
                   + s2 * self.md2 + c2 * float(self.v2 @ d2))
        Ue = 0.5 * float(q[2:] @ (self.K * q[2:]))
        return Ug, Ue

    # ------------------------------------------------------------ rigid equivalent
    def overbar_terms(self, theta, dtheta) -> DynamicsTerms:
        """:meth:`terms` at delta = 0, ddelta = 0 (the "overbar" of eqns 12-14, 18).

        theta, dtheta : (2,) joint angles [rad] and rates [rad/s].
        """
        q = np.zeros(self.n_q)
        dq = np.zeros(self.n_q)
        q[:2] = theta
        dq[:2] = dtheta
        return self.terms(q, dq)

    def rigid_terms(self, theta, dtheta) -> RigidTerms:
        """Overbar terms at delta = 0, ddelta = 0 (eqns 11-14), with the blocks of
        H = B_bar^-1 (eqn 11).

        theta, dtheta : (2,) joint angles [rad] and rates [rad/s].
        """
        t = self.overbar_terms(theta, dtheta)
        H = np.linalg.inv(t.B)
        return RigidTerms(
            B=t.B, H_tt=H[:2, :2], H_td=H[:2, 2:], H_dd=H[2:, 2:], B_tt=t.B[:2, :2].copy(),
            c_t=t.c[:2], c_d=t.c[2:], g_t=t.g[:2], g_d=t.g[2:],
            J_t=t.J[:, :2], J_d=t.J[:, 2:], p=t.p, h=t.h)


def with_damping_ratio(params: ArmParams, zeta: float, first_mode: int = 1) -> ArmParams:
    """``params`` with the modes of each link from the ``first_mode``-th on (1-based)
    damped at the damping ratio ``zeta`` [-] of the clamped-mass mode:
    D_ij = 2 zeta omega_ij m_i [N s/m] (eqn 5; modal mass m_i = rho_i l_i and
    k_ij = omega_ij^2 m_i, :mod:`flexarm.modes`); the earlier modes keep their damping.
    E.g. ``with_damping_ratio(p, 0.01, 3)`` gives the modes beyond the second, which
    a 2-mode controller does not model, 1 % structural damping."""
    if not zeta >= 0.0:
        raise ValueError(f"zeta = {zeta!r} must be >= 0")
    links = []
    for L, (M, J) in zip(params.links, params.modal_tip_loads):
        if L.n_modes < first_mode:             # no mode to damp: no mode shapes needed
            links.append(L)
            continue
        mo = clamped_mass_modes(L.length, L.rho, L.EI, M, J, L.n_modes)
        D = tuple(2.0 * zeta * float(w) * L.rho * L.length if j + 1 >= first_mode else d
                  for j, (w, d) in enumerate(zip(mo.omega, L.damping)))
        links.append(replace(L, damping=D))
    return replace(params, link1=links[0], link2=links[1])
