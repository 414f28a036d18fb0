import numpy as np
import pytest

from flexarm import clamped_mass_modes


def test_stiffness_matches_paper(arm):
    """Section 6: k11 = 38.79, k12 = 513.37, k21 = 536.09, k22 = 20792.09 N/m."""
    paper = np.array([38.79, 513.37, 536.09, 20792.09])
    print("K =", arm.K, "epsilon =", arm.epsilon)
    np.testing.assert_allclose(arm.K, paper, rtol=1e-3)
    assert arm.epsilon == pytest.approx(0.1606, abs=5e-5)


def test_clamped_free_limit():
    """Without tip loads, beta l are the cantilever roots 1.87510, 4.69409, 7.85476."""
    mo = clamped_mass_modes(1.0, 1.0, 1.0, 0.0, 0.0, 3)
    np.testing.assert_allclose(mo.beta, [1.8751041, 4.6940911, 7.8547574], rtol=1e-7)


@pytest.mark.parametrize("M, J, n", [(1.6, 0.13383, 2), (0.1, 0.0005, 2), (0.3, 0.01, 4)])
def test_boundary_conditions_and_normalization(M, J, n):
    l, rho, EI = 0.5, 1.0, 10.0
    mo = clamped_mass_modes(l, rho, EI, M, J, n)
    w2 = mo.omega ** 2
    np.testing.assert_allclose(mo.shapes(0.0)[0], 0.0, atol=1e-12)
    np.testing.assert_allclose(mo.shapes(0.0, 1)[0], 0.0, atol=1e-12)
    d1, d2, d3 = (mo.shapes(l, k)[0] for k in (1, 2, 3))
    scale = np.abs(EI * d2).max()
    np.testing.assert_allclose(EI * d2, J * w2 * d1, atol=1e-9 * scale)        # moment
    np.testing.assert_allclose(EI * d3, -M * w2 * mo.phi_e, atol=1e-9 * np.abs(EI * d3).max())
    # orthonormality with respect to the mass including the tip load
    G = mo.Z + M * np.outer(mo.phi_e, mo.phi_e) + J * np.outer(mo.dphi_e, mo.dphi_e)
    np.testing.assert_allclose(G, rho * l * np.eye(n), atol=1e-10)
    assert np.all(mo.shapes(0.0, 2)[0] > 0)                                    # sign rule
    assert np.all(np.diff(mo.omega) > 0)


def test_tip_values_match_notes(arm):
    m1, m2 = arm.modes
    np.testing.assert_allclose(m1.phi_e, [0.3898, 0.3578], atol=1e-4)
    np.testing.assert_allclose(m1.dphi_e, [1.3398, -1.3818], atol=1e-4)
    np.testing.assert_allclose(m2.phi_e, [1.4895, -0.7567], atol=1e-4)
    np.testing.assert_allclose(m2.dphi_e, [4.3027, -15.488], atol=1e-3)
    np.testing.assert_allclose(np.r_[m1.freq_hz, m2.freq_hz], [1.402, 5.100, 5.211, 32.46],  # notes, 4 digits
                               atol=5e-3)
