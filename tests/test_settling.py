"""Eqns 25-26 and the settling criterion shared by the envelope, the orchestrator's
summary, the unit suite and the kick benchmark (flexarm.closedloop.steady_state)."""
import numpy as np

from flexarm import ContactParams
from flexarm.closedloop import SETTLE_POSITION, equilibrium_eqn25, steady_state


def test_eqn25_on_an_inclined_plane():
    """The tip rests where the plane, pushed in by f_n / k_e, meets the normal through
    p_d; f_inf is the normal part of f_d (eqn 26)."""
    a = 0.3
    n = np.array([np.cos(a), np.sin(a)])
    c = ContactParams(k_e=80.0, n=tuple(n), p_o=(0.5, -0.1))
    p_d, f_d = np.array([0.6, -0.4]), np.array([4.0, 1.0])
    p_inf, f_inf = equilibrium_eqn25(c, p_d, f_d)
    t = np.array([-n[1], n[0]])
    assert abs(t @ (p_inf - p_d)) < 1e-15                          # same tangential place
    np.testing.assert_allclose(n @ (p_inf - np.array(c.p_o)), (n @ f_d) / 80.0, rtol=1e-14)
    np.testing.assert_allclose(f_inf, n * (n @ f_d), rtol=1e-14)
    assert equilibrium_eqn25(ContactParams(k_e=0.0), p_d, f_d) is None


def test_steady_state_looks_at_the_last_second_only():
    t = np.arange(0.0, 10.0 + 1e-9, 0.005)
    p_inf, f_inf = np.array([0.65, -0.35]), np.array([5.0, 0.0])
    f = np.tile(f_inf, (t.size, 1))
    p = np.tile(p_inf, (t.size, 1))
    f[t < 8.99, 0] += 1.0                          # off before the last second: settled
    s = steady_state(t, f, p, p_inf, f_inf)
    assert s.settled and s.force_error == 0.0
    f[t > 9.5, 0] = 5.0 + 0.049                    # just under 1 % of |f_inf|
    p[-1, 1] += 0.99 * SETTLE_POSITION
    s = steady_state(t, f, p, p_inf, f_inf)
    assert s.settled and np.isclose(s.force_error, 0.049)
    p[t > 9.2, 0] += 1.01 * SETTLE_POSITION        # the tip 1.01 mm off along the normal
    assert not steady_state(t, f, p, p_inf, f_inf).settled
