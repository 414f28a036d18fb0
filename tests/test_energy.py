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
