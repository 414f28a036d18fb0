import numpy as np
import pytest

from flexarm import PAPER_DELTA0, PAPER_THETA0, static_equilibrium


def test_static_initialization_at_papers_start(arm, plant):
    s = static_equilibrium(arm, [0.55, -0.55])
    q = np.r_[s.theta, s.delta]
    print("theta =", s.theta, "delta =", s.delta, "tau =", s.tau)
    np.testing.assert_allclose(arm.tip_position(q), [0.55, -0.55], atol=1e-9)
    assert np.abs(s.residual).max() < 1e-9
    np.testing.assert_allclose(s.theta, PAPER_THETA0, atol=0.025)
    # Known discrepancy (notes): the paper prints delta_11 = -0.106; no parameter set
    # found reproduces it. This model's static deflections:
    np.testing.assert_allclose(s.delta, [-0.0892, 0.00233, -0.00792, -0.000107], atol=2e-4)
    assert abs(s.delta[0] - PAPER_DELTA0[0]) > 0.01
    # the holding torques keep the arm at rest: zero acceleration
    x = np.r_[q, np.zeros(arm.n_q)]
    assert np.abs(plant.derivative(x, s.tau)).max() < 1e-10


def test_unreachable_target_is_a_clear_error(arm):
    with pytest.raises(ValueError, match="outside the workspace"):
        static_equilibrium(arm, [1.5, 0.0])
