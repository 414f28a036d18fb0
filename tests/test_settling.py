"""Eqns 25-26 and the settling criterion shared by the envelope, the orchestrator's
summary and sweep, the unit suite and the kick benchmark (flexarm.closedloop.settled,
through steady_state)."""
import numpy as np

from flexarm import ContactParams
from flexarm.closedloop import (SETTLE_FORCE, SETTLE_POSITION, equilibrium_eqn25, settled,
                                steady_state)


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


def test_settled_is_one_percent_and_one_millimetre():
    f_inf = (3.0, 4.0)                                     # |f_inf| = 5 N
    assert SETTLE_FORCE == 0.01 and SETTLE_POSITION == 1e-3
    assert settled(0.0499, 0.00099, f_inf)
    assert not settled(0.05, 0.0, f_inf) and not settled(0.0, 1e-3, f_inf)
    assert not settled(float("nan"), 0.0, f_inf)


def _run(t, f, p, f_d=(5.0, 0.0), p_d=(0.65, -0.35)):
    from orchestrator.master import CoSimResult

    cols = {}
    for name, x in (("plant.f", f), ("plant.p", p),
                    ("controller.f_d", np.tile(f_d, (t.size, 1))),
                    ("controller.p_d", np.tile(p_d, (t.size, 1))),
                    ("controller.u_f", np.zeros((t.size, 2)))):
        for i in (1, 2):
            cols[f"{name}[{i}]"] = x[:, i - 1]
    return CoSimResult(t, cols, None, 1.0)


def test_summary_marks_settled_by_the_one_criterion():
    """The summary's steady_state_last_1s.settled (also the sweep's and the envelope's
    column) is flexarm.closedloop.settled of its errors; the bands have their own names
    (force_within_2pct_from, ...)."""
    from flexarm_fmi.tables import CONTROLLER_TABLE, PLANT_TABLE
    from orchestrator.results import summarize

    pv = {v.name: v.start for v in PLANT_TABLE}            # k_e = 50, n = (1, 0), p_o 0.55
    cv = dict({v.name: v.start for v in CONTROLLER_TABLE}, **{"f_goal[1]": 5.0})
    t = np.arange(0.0, 10.0 + 1e-9, 0.005)
    p_inf, f_inf = np.array([0.65, -0.35]), np.array([5.0, 0.0])
    for df, dp in ((0.04, 0.0009), (0.06, 0.0), (0.0, 0.0011)):
        f, p = np.tile(f_inf, (t.size, 1)), np.tile(p_inf, (t.size, 1))
        f[t > 9.5, 0] += df
        p[t > 9.5, 1] += dp
        s = summarize(_run(t, f, p), pv, cv, "case1")
        ss = s["steady_state_last_1s"]
        assert ss["settled"] == settled(ss["max_force_error"], ss["max_position_error"],
                                        f_inf) == (df < 0.05 and dp < 1e-3)
        assert s["force_within_2pct_from"] == 0.0 and "settling_time_force_2pct" not in s
