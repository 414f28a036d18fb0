"""The compiled kernel equals the numpy reference (model.py, plant.py) to round-off."""
import ctypes

import numpy as np
import pytest

from flexarm import ArmParams, ContactParams, FlexibleArm, LinkParams, Plant, _ckernel
from conftest import random_states

pytestmark = pytest.mark.skipif(_ckernel.load_kernel() is None,
                                reason="no C compiler: numpy path only")


def _c_derivative(plant, x, tau):
    dx = np.empty_like(x)
    tau = np.ascontiguousarray(tau, dtype=float)
    err = plant._lib.flexarm_derivative(ctypes.byref(plant._struct), x.ctypes.data,
                                        tau.ctypes.data, dx.ctypes.data)
    assert err == 0
    return dx


@pytest.mark.parametrize("arm_params, contact", [
    (ArmParams(), ContactParams()),
    (ArmParams(link1=LinkParams(n_modes=3, damping=0.2), link2=LinkParams(n_modes=1),
               J_h2_rotor=0.3, g0=3.0), ContactParams(k_e=300.0, n=(0.6, 0.8), p_o=(0.2, -0.1))),
])
def test_derivative_matches_reference(arm_params, contact):
    plant = Plant(FlexibleArm(arm_params), contact)
    ref_plant = Plant(FlexibleArm(arm_params, use_kernel=False), contact, use_kernel=False)
    assert plant.backend == "c" and ref_plant.backend == "numpy"
    rng = np.random.default_rng(5)
    for q, dq in random_states(plant.arm, 50, seed=6):
        x = np.r_[q, dq]
        tau = rng.uniform(-3, 3, 2)
        ref = ref_plant.derivative(x, tau)
        np.testing.assert_allclose(_c_derivative(plant, x, tau), ref,
                                   rtol=1e-11, atol=1e-11 * np.abs(ref).max())


def test_rk4_matches_reference(plant):
    ref = Plant(FlexibleArm(plant.arm.params, use_kernel=False), plant.contact,
                use_kernel=False)
    x = np.r_[-1.4, 1.45, -0.09, 0.002, -0.008, 0.0, 0.5, -0.3, 0.1, 0.0, 0.0, 0.0]
    xc = plant.advance(x, [2.7, 1.7], 1e-3, 200)
    xp = ref.advance(x, [2.7, 1.7], 1e-3, 200)
    np.testing.assert_allclose(xc, xp, rtol=1e-9, atol=1e-11)


def test_divergence_is_reported(plant):
    x = np.full(plant.n_x, np.nan)
    with pytest.raises(FloatingPointError, match="diverged"):
        plant.advance(x, [0.0, 0.0], 1e-3, 1)


def test_terms_match_reference():
    arm = FlexibleArm(ArmParams(link1=LinkParams(n_modes=3), J_h2_rotor=0.2))
    assert arm._kernel is not None
    for q, dq in random_states(arm, 30, seed=9):
        fast, ref = arm.terms(q, dq), arm.terms_reference(q, dq)
        for a, b, name in zip(fast, ref, fast._fields):
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * max(1.0, np.abs(b).max()),
                                       err_msg=name)
