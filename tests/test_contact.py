import numpy as np
import pytest

from flexarm import ContactParams, contact_energy, contact_force, penetration


def test_no_force_off_the_plane():
    c = ContactParams()
    assert np.all(contact_force([0.54, -0.5], c) == 0.0)
    assert np.all(contact_force([0.55, -0.5], c) == 0.0)       # touching, not pressing
    assert contact_energy([0.5, 0.0], c) == 0.0


@pytest.mark.parametrize("angle", [0.0, 0.7, -2.0])
def test_force_is_normal_and_proportional_to_penetration(angle):
    n = (np.cos(angle), np.sin(angle))
    c = ContactParams(k_e=80.0, n=n, p_o=(0.3, -0.2))
    t = np.array([-n[1], n[0]])
    p = np.array(c.p_o) + 0.01 * np.array(n) + 0.37 * t        # 1 cm in, slid along
    f = contact_force(p, c)
    assert penetration(p, c) == pytest.approx(0.01)
    np.testing.assert_allclose(f, 80.0 * 0.01 * np.array(n), atol=1e-14)
    assert abs(f @ t) < 1e-14
    assert contact_energy(p, c) == pytest.approx(0.5 * 80.0 * 0.01 ** 2)


def test_paper_equilibrium_force():
    """Eqn 23 at the case-1 equilibrium x = 0.55 + f_d / k_e = 0.65 m gives 5 N."""
    np.testing.assert_allclose(contact_force([0.65, -0.35], ContactParams()), [5.0, 0.0])
