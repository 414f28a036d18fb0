import math

import numpy as np

from flexarm import PAPER_DELTA0, PAPER_THETA0
from conftest import random_states

EPS = 1e-6


def test_jacobian_and_h_against_finite_differences(arm):
    for q, dq in random_states(arm, 30, seed=4):
        p, J, dp, h = arm.tip(q, dq)
        J_fd = np.column_stack([(arm.tip_position(q + EPS * e) - arm.tip_position(q - EPS * e))
                                / (2 * EPS) for e in np.eye(arm.n_q)])
        np.testing.assert_allclose(J, J_fd, atol=1e-9)
        np.testing.assert_allclose(p, arm.tip_position(q), atol=1e-15)
        # h = dJ/dt dq: derivative of J along dq
        dJ = (arm.jacobian(q + EPS * dq) - arm.jacobian(q - EPS * dq)) / (2 * EPS)
        np.testing.assert_allclose(h, dJ @ dq, atol=1e-7)


def test_undeformed_arm_is_rigid_forward_kinematics(arm):
    for th1, th2 in [(0.0, 0.0), (-1.396, 1.462), (2.5, -1.0)]:
        p = arm.tip_position(np.r_[th1, th2, np.zeros(arm.n_delta)])
        np.testing.assert_allclose(p, [0.5 * math.cos(th1) + 0.5 * math.cos(th1 + th2),
                                       0.5 * math.sin(th1) + 0.5 * math.sin(th1 + th2)],
                                   atol=1e-15)


def test_papers_printed_state_with_exact_kinematics(arm):
    """The paper's theta(0), delta(0) map to p = [0.5441, -0.5515] with exact rotations,
    6 mm from the printed p(0) = [0.55, -0.55] (first-order kinematics give ~2 mm)."""
    p = arm.tip_position(np.r_[PAPER_THETA0, PAPER_DELTA0])
    print("p(paper state) =", p)
    np.testing.assert_allclose(p, [0.5441, -0.5515], atol=2e-4)
