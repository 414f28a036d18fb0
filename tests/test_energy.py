"""Energy balance of the plant (eqns 5, 23) over free motion."""
from dataclasses import replace

import numpy as np
from scipy.integrate import solve_ivp

from flexarm import ArmParams, ContactParams, FlexibleArm, LinkParams, Plant, static_equilibrium


def _run(plant, x0, t_end=2.0):
    sol = solve_ivp(lambda t, x: plant.derivative(x, np.zeros(2)), (0.0, t_end), x0,
                    method="DOP853", rtol=1e-12, atol=1e-12, dense_output=False,
                    t_eval=np.linspace(0.0, t_end, 41))
    assert sol.success
    return np.array([plant.energy(x) for x in sol.y.T])


def _x0(arm, dtheta=(0.5, -1.0)):
    s = static_equilibrium(arm, [0.55, -0.55])
    return np.r_[s.theta + [0.2, -0.3], s.delta, dtheta, np.zeros(arm.n_delta)]


def test_energy_conserved_free_motion_with_gravity(plant):
    free = Plant(plant.arm, ContactParams(k_e=0.0))
    E = _run(free, _x0(plant.arm))
    drift = np.abs(E - E[0]).max() / abs(E[0])
    print(f"relative energy drift over 2 s: {drift:.2e}")
    assert drift < 1e-11                  # measured 7e-14 (DOP853, rtol 1e-12)


def test_energy_conserved_through_contact(plant):
    """Tip thrown into the plane (x = 0.55) and bouncing: arm + spring energy is kept."""
    arm = plant.arm
    s = static_equilibrium(arm, [0.5, -0.5])
    x0 = np.r_[s.theta, s.delta, 0.3, 0.6, np.zeros(arm.n_delta)]
    E = _run(Plant(arm, ContactParams(k_e=500.0)), x0, 1.0)
    assert np.abs(E - E[0]).max() / abs(E[0]) < 1e-11   # measured 3e-13


def test_damping_dissipates():
    prm = replace(ArmParams(), link1=LinkParams(damping=0.5), link2=LinkParams(damping=0.5))
    damped = Plant(FlexibleArm(prm), ContactParams(k_e=0.0))
    E = _run(damped, _x0(damped.arm))
    assert np.all(np.diff(E) <= 1e-12 * abs(E[0]))
    assert E[-1] < E[0] - 1e-3


def test_damping_ratio_of_the_unmodelled_modes():
    """with_damping_ratio(p, zeta, 3): D = 2 zeta omega m on each link's modes beyond
    the second.  Link 2's clamped-mass modes are orthogonal with modal mass m_2 (their
    block of B is m_2 I), so with the hubs held its modes decouple: the third has
    damping ratio zeta exactly, the first two stay undamped."""
    from flexarm.model import with_damping_ratio

    p3 = replace(ArmParams(), link1=LinkParams(n_modes=3), link2=LinkParams(n_modes=3))
    arm = FlexibleArm(with_damping_ratio(p3, 0.01, 3))
    assert arm.D[[0, 1, 3, 4]].tolist() == [0.0] * 4 and arm.D[2] > 0 and arm.D[5] > 0
    s = static_equilibrium(arm, [0.55, -0.55])
    B = arm.terms(np.r_[s.theta, s.delta], np.zeros(arm.n_q)).B
    i = 2 + np.arange(3, 6)                              # link 2's modes in q
    M, K, D = B[np.ix_(i, i)], np.diag(arm.K[3:]), np.diag(arm.D[3:])
    np.testing.assert_allclose(M, 0.5 * np.eye(3), atol=1e-9)
    A = np.block([[np.zeros((3, 3)), np.eye(3)],
                  [-np.linalg.solve(M, K), -np.linalg.solve(M, D)]])
    lam = np.linalg.eigvals(A)
    lam = lam[np.argsort(np.abs(lam))][::2]                # one of each pair, by |lambda|
    zeta = -lam.real / np.abs(lam)
    np.testing.assert_allclose(zeta, [0.0, 0.0, 0.01], atol=1e-9)
    np.testing.assert_allclose(np.abs(lam), arm.modes[1].omega, rtol=1e-9)
    with_none = with_damping_ratio(p3, 0.0, 3)
    assert with_none.link1.damping == (0.0,) * 3
