"""Invariants of eqn 5 and the closed form of the rigid-equivalent arm."""
import math
from dataclasses import replace

import numpy as np
import pytest

from flexarm import ArmParams, FlexibleArm, LinkParams
from conftest import random_states

EPS = 1e-6


def dB_dq(arm, q):
    n = arm.n_q
    return [(arm.mass_matrix(q + EPS * e) - arm.mass_matrix(q - EPS * e)) / (2 * EPS)
            for e in np.eye(n)]


def christoffel_C(arm, q, dq):
    """C_ij = sum_k Gamma_ijk dq_k, Gamma_ijk = (dB_ij/dq_k + dB_ik/dq_j - dB_jk/dq_i) / 2."""
    dB = np.array(dB_dq(arm, q))          # dB[k, i, j] = dB_ij / dq_k
    G = 0.5 * (dB.transpose(1, 2, 0) + dB.transpose(1, 0, 2) - dB)
    return G @ dq


def test_B_symmetric_positive_definite(arm):
    for q, dq in random_states(arm, 200):
        B = arm.mass_matrix(q)
        assert np.abs(B - B.T).max() < 1e-14
        assert np.linalg.eigvalsh(B).min() > 1e-3


def test_c_from_christoffel_symbols_and_skew_symmetry(arm):
    for q, dq in random_states(arm, 20, seed=1):
        C = christoffel_C(arm, q, dq)
        c = arm.coriolis(q, dq)
        np.testing.assert_allclose(c, C @ dq, atol=1e-8 * max(1, np.abs(c).max()))
        dB = sum(dBk * dqk for dBk, dqk in zip(dB_dq(arm, q), dq))
        N = dB - 2 * C
        assert np.abs(N + N.T).max() < 1e-8


def test_gravity_is_gradient_of_potential(arm):
    for q, _ in random_states(arm, 20, seed=2):
        U = lambda z: arm.potential_energy(z)[0]
        g_fd = np.array([(U(q + EPS * e) - U(q - EPS * e)) / (2 * EPS) for e in np.eye(arm.n_q)])
        np.testing.assert_allclose(arm.gravity(q), g_fd, atol=1e-8)


def _rigid_inertia(arm, th2):
    """Closed-form inertia (2, 2) of the rigid two-link arm with hubs and payload."""
    prm = arm.params
    l1 = prm.link1.length
    Jr = prm.J_h2 * prm.J_h2_rotor
    Js = prm.J_h2 - Jr
    M2 = prm.link2.mass + prm.m_p
    md2 = prm.link2.mass * prm.link2.d + prm.m_p * prm.link2.length
    Jo2 = prm.link2.J_o + prm.m_p * prm.link2.length ** 2
    Jo1 = prm.link1.J_o + prm.m_h2 * l1 ** 2
    c2 = math.cos(th2)
    B22 = Jr + prm.J_p + Jo2
    B12 = B22 + md2 * l1 * c2
    B11 = prm.J_h1 + Js + Jo1 + M2 * l1 ** 2 + B22 + 2 * md2 * l1 * c2
    return np.array([[B11, B12], [B12, B22]])


def test_rigid_equivalent_closed_form(arm):
    """At delta = 0 the theta-theta block and g_theta are those of a rigid two-link arm."""
    prm = arm.params
    l1 = prm.link1.length
    M2 = prm.link2.mass + prm.m_p
    md2 = prm.link2.mass * prm.link2.d + prm.m_p * prm.link2.length
    md1 = prm.link1.mass * prm.link1.d + prm.m_h2 * l1
    for th1, th2 in [(-1.4, 1.46), (0.3, -2.0), (2.0, 0.1)]:
        q = np.r_[th1, th2, np.zeros(arm.n_delta)]
        B = arm.mass_matrix(q)
        np.testing.assert_allclose(B[:2, :2], _rigid_inertia(arm, th2), rtol=1e-13)
        g = arm.gravity(q)
        g0 = prm.g0
        np.testing.assert_allclose(
            g[:2], [g0 * ((md1 + M2 * l1) * math.cos(th1) + md2 * math.cos(th1 + th2)),
                    g0 * md2 * math.cos(th1 + th2)], rtol=1e-13)


@pytest.mark.parametrize("theta", [(-1.396, 1.462), (0.3, -2.0), (2.0, 0.1)])
def test_eqn14_slow_inertia_is_the_rigid_arms(arm, theta):
    """Eqn 14: the inertia of the slow subsystem, B_tt = (H_tt - H_td H_dd^-1 H_td^T)^-1,
    is that of the rigid two-link arm (closed form, independent of the modes)."""
    r = arm.rigid_terms(list(theta), [0.2, -0.1])
    np.testing.assert_allclose(r.B_tt, _rigid_inertia(arm, theta[1]), rtol=1e-12)
    # and it is not the theta-theta block of H^-1's inverse alone (the modes matter)
    assert np.abs(np.linalg.inv(r.H_tt) - r.B_tt).max() > 1e-3


def test_more_modes_per_link():
    arm3 = FlexibleArm(ArmParams(link1=LinkParams(n_modes=3), link2=LinkParams(n_modes=1)))
    assert arm3.n_q == 6 and arm3.K.shape == (4,)
    for q, dq in random_states(arm3, 5, seed=3):
        B = arm3.mass_matrix(q)
        assert np.linalg.eigvalsh(B).min() > 0
        np.testing.assert_allclose(arm3.coriolis(q, dq), christoffel_C(arm3, q, dq) @ dq,
                                   atol=1e-8)


def test_sampled_velocity_gain_limit(arm):
    """Notes: a velocity gain k_D sampled at T and held is unstable when
    k_D T lambda_max(H_theta_theta) > 2.  With the paper's k_D = 4, T = 5 ms the
    joint-space inertia the torques see instantly must keep lambda_max below 100."""
    from flexarm import static_equilibrium
    s = static_equilibrium(arm, [0.55, -0.55])
    H = np.linalg.inv(arm.mass_matrix(np.r_[s.theta, s.delta]))
    lam = np.linalg.eigvalsh(H[:2, :2]).max()
    print(f"lambda_max(H_theta_theta) at the initial state = {lam:.2f} 1/(kg m^2); "
          f"limit 2/(k_D T) = {2 / (4 * 0.005):.0f}")
    assert lam < 2.0 / (4 * 0.005)
    # the trap itself: all of J_h2 on one side of joint 2 breaks the limit
    one_side = FlexibleArm(replace(ArmParams(), J_h2_rotor=0.0))
    H1 = np.linalg.inv(one_side.mass_matrix(np.r_[s.theta, s.delta]))
    assert np.linalg.eigvalsh(H1[:2, :2]).max() > 2.0 / (4 * 0.005)
