"""Control laws of sections 3-5 as functions: identities, discretization, equilibria."""
import itertools

import numpy as np
import pytest
from scipy.linalg import expm

from flexarm.closedloop import SampledLoop, contact_equilibrium
from flexarm.control import (PAPER_K1, PAPER_K2, CompositeController, ControllerParams,
                             ControllerState, design_fast_gains, fast_system)
from flexarm.statics import static_equilibrium


def _meas(arm, x, plant):
    n = arm.n_q
    return x[:2], x[n:n + 2], x[2:n], x[n + 2:], plant.outputs(x)[2]


@pytest.mark.parametrize("z_s_at_state", [True, False])
def test_eqn12_z_s_is_the_elastic_force_that_stops_the_deflections(arm, z_s_at_state):
    """Eqn 12: with tau = g_theta + J_theta^T f + u_s (eqn 7) and the elastic force K delta
    replaced by z_s, the full model (eqn 5, its inertia solved as a whole) gives
    delta'' = 0: z_s is the quasi-steady elastic force.  Checked at the measured state
    (z_s_at_state) and, for the paper's overbar terms, at delta = 0."""
    ctrl = CompositeController(arm, ControllerParams(z_s_at_state=z_s_at_state))
    theta, delta = np.array([-1.4, 1.45]), np.array([-0.09, 0.002, -0.008, 0.0001])
    q = np.r_[theta, delta] if z_s_at_state else np.r_[theta, np.zeros(4)]
    dq = np.r_[0.3, -0.2, 0.05, -0.01, 0.02, 0.0]
    u_s, f = np.array([1.3, -0.7]), np.array([2.5, 0.4])
    full = arm.terms(np.r_[theta, delta], dq)
    rig = arm.overbar_terms(theta, dq[:2])
    _, z_f = ctrl._fast_variables(full, rig, u_s, delta, dq[2:], f)
    z_s = arm.K * delta - z_f
    t = arm.terms(q, dq if z_s_at_state else np.r_[dq[:2], np.zeros(4)])
    tau = t.g[:2] + t.J[:, :2].T @ f + u_s
    rhs = -t.c - t.g - t.J.T @ f
    rhs[:2] += tau
    rhs[2:] -= z_s
    ddq = np.linalg.solve(t.B, rhs)
    assert np.abs(ddq[2:]).max() < 1e-9 * np.abs(ddq[:2]).max()
    # a wrong z_s (its sign, say) leaves the deflections accelerating
    rhs[2:] += 2 * z_s
    assert np.abs(np.linalg.solve(t.B, rhs)[2:]).max() > 1e-2


def test_pc_discretization_is_exact(arm):
    """p_c of eqn 31 over one sample equals the matrix exponential with e held."""
    prm = ControllerParams(scheme=2, k_D=22.0, fast_control=False)
    ctrl = CompositeController(arm, prm)
    kA, kV, T = prm.k_A, prm.k_V, prm.T_s
    A = np.array([[0.0, 1.0, 0.0], [0.0, -kV / kA, 1.0 / kA], [0.0, 0.0, 0.0]])
    E = expm(A * T)
    (a11, a12, b1), (_, a22, b2) = ctrl._pc_map
    np.testing.assert_allclose([[a11, a12, b1], [0.0, a22, b2]], E[:2], rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("scheme", [1, 2])
def test_equilibrium_is_held_with_zero_fast_torque(plant, scheme):
    """At the case's in-contact equilibrium (eqns 25-26) the controller holds the arm at
    rest with u_s = 0 and, with z_s evaluated at the measured state, u_f = 0."""
    arm = plant.arm
    prm = ControllerParams(scheme=scheme, K1=PAPER_K1, K2=PAPER_K2)
    ctrl = CompositeController(arm, prm)
    L = SampledLoop(plant, ctrl)
    X = L.case_fixed_point((0.65, -0.35), (5.0, 0.0))
    x, cs = L.unpack(X)
    out, _ = ctrl.step(cs, *_meas(arm, x, plant))
    np.testing.assert_allclose(out.u_f, 0.0, atol=1e-9)
    np.testing.assert_allclose(out.u_s, 0.0, atol=1e-9)
    np.testing.assert_allclose(plant.outputs(x)[2], [5.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(out.p, [0.65, -0.35], atol=1e-9)
    assert np.abs(plant.derivative(x, out.tau)).max() < 1e-8


def test_rigid_overbar_z_s_leaves_a_standing_fast_torque(plant):
    """The paper's overbar evaluation of eqn 12 at delta = 0 is biased by the large
    static deflections: at the equilibrium held with zero u_f it asks for u_f != 0."""
    arm = plant.arm
    x = contact_equilibrium(plant, (0.65, -0.35), (5.0, 0.0))
    prm = ControllerParams(K1=PAPER_K1, K2=PAPER_K2, z_s_at_state=False)
    ctrl = CompositeController(arm, prm)
    xi = prm.k_P * (np.array([0.65, -0.35]) - [0.55, -0.35]) / prm.k_I
    cs = ControllerState(2000, xi, np.zeros(2), np.zeros(2), np.zeros(4), np.zeros(4))
    out, _ = ctrl.step(cs, *_meas(arm, x, plant))
    print("u_f with overbar z_s at equilibrium:", out.u_f)
    assert np.abs(out.u_f).max() > 0.05


@pytest.mark.parametrize("scheme", [1, 2])
def test_controller_step_is_eqns_7_19_20_and_27_31(plant, scheme):
    """One sample of ``step`` against the laws written out here from the arm's terms:
    u_s of eqn 20 (scheme 1: J_theta^T k_P (p_r - p) - k_D dtheta, p_r = p_d + (k_F e_f
    + k_I xi) / k_P) or eqns 27-31 (scheme 2: inverse dynamics B (J_theta^-1 (a - h)) + c
    with a = ddp_r + k_D (dp_r - dp) + k_P (p_r - p), p_r = p_d + p_c), u_f of eqn 19 with
    the washout, tau of eqn 7 (g_theta + J_theta^T f + u_s + u_f), and the next state
    (xi + T_s e_f; p_c, dp_c by the exact discretization of k_A p_c'' + k_V p_c' = e_f).
    The given state is left as it was (the law is a pure function)."""
    arm = plant.arm
    prm = ControllerParams(scheme=scheme, k_D=22.0 if scheme == 2 else 6.0)
    ctrl = CompositeController(arm, prm)
    t = 100 * prm.T_s                                        # 0.5 s: both ramps moving
    p_d, dp_d, ddp_d = prm.trajectory.p_d(t)
    f_d = prm.trajectory.f_d(t)[0]                           # 2.5 N
    x = contact_equilibrium(plant, (0.6, p_d[1] + 0.002), (2.5, 0.0))   # near the task
    x[6:] = [0.001, -0.002, 0.003, 0.0, -0.001, 0.002]
    f = plant.outputs(x)[2] + [0.3, -0.1]                   # e_f = (-0.3, 0.1) N
    hold = np.array([0.6, p_d[1] + 0.002]) - p_d             # the states that hold it,
    cs = ControllerState(100, prm.k_P * hold / prm.k_I + [0.01, 0.002],      # perturbed
                         hold + [3e-4, -1e-4], np.array([2e-3, 1e-3]), np.full(4, 1e-4),
                         np.full(4, -2e-4), np.array([1e-3, -2e-3]))
    before = [np.copy(a) for a in cs[1:]]
    out, nxt = ctrl.step(cs, *_meas(arm, x, plant)[:4], f)
    for a, b in zip(cs[1:], before):
        np.testing.assert_array_equal(a, b)
    theta, dtheta, delta, ddelta = _meas(arm, x, plant)[:4]
    full = arm.terms(x[:6], x[6:])
    rig = arm.overbar_terms(theta, dtheta)
    e_f = f_d - f
    p, dp = full.p, full.J @ x[6:]
    Jt = rig.J[:, :2]
    if scheme == 1:
        u_s = Jt.T @ (prm.k_P * (p_d + (prm.k_F * e_f + prm.k_I * cs.xi) / prm.k_P - p)) \
            - prm.k_D * dtheta
        np.testing.assert_allclose(nxt.xi, cs.xi + prm.T_s * e_f, rtol=1e-14)
    else:
        ddp_c = (e_f - prm.k_V * cs.dp_c) / prm.k_A
        a = (ddp_d + ddp_c + prm.k_D * (dp_d + cs.dp_c - dp)
             + prm.k_P * (p_d + cs.p_c - p))
        u_s = rig.B[:2, :2] @ np.linalg.solve(Jt, a - rig.h) + rig.c[:2]
        A = np.array([[0.0, 1.0, 0.0], [0.0, -prm.k_V / prm.k_A, 1.0 / prm.k_A],
                      [0.0, 0.0, 0.0]])
        for j in range(2):
            nx_j = expm(A * prm.T_s) @ [cs.p_c[j], cs.dp_c[j], e_f[j]]
            np.testing.assert_allclose([nxt.p_c[j], nxt.dp_c[j]], nx_j[:2], rtol=1e-10,
                                       atol=1e-15)
    np.testing.assert_allclose(out.u_s, u_s, rtol=1e-12, atol=1e-12)
    dz, z = ctrl.fast_variables(cs, theta, dtheta, delta, ddelta, f)
    u_f = ctrl.K1 @ dz + ctrl.K2 @ z                            # the designed gains
    np.testing.assert_allclose(out.u_f, u_f, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(out.tau, full.g[:2] + full.J[:, :2].T @ f + u_s + u_f,
                               rtol=1e-12, atol=1e-12)
    assert nxt.k == 101 and np.abs(out.tau).max() < 20.0           # not clipped
    np.testing.assert_allclose(out.p_d, p_d, rtol=1e-15)
    np.testing.assert_allclose(out.f_d, f_d, rtol=1e-15)


def test_lq_design_stabilizes_sampled_fast_system(arm):
    theta0 = static_equilibrium(arm, [0.55, -0.55]).theta
    for q_z, q_dz, r in [(1, 1, 1), (0, 100, 1), (10, 1, 0.1)]:
        d = design_fast_gains(arm, theta0, 0.005, q_z, q_dz, r)
        print(f"LQ q_z={q_z} q_dz={q_dz} r={r}: sampled fast-system radius {d.rho:.4f}")
        assert d.rho < 1.0
        assert np.abs(np.linalg.eigvals(d.Ad)).max() == pytest.approx(1.0, abs=1e-9)  # eqn 15 is
        # marginally stable without control


def test_papers_fast_gains_do_not_stabilize_eqn15(arm):
    """The paper's K1, K2 leave the continuous fast system (eqn 15, at theta(0))
    unstable on this model for every choice of the four mode signs."""
    theta0 = static_equilibrium(arm, [0.55, -0.55]).theta
    A, B = fast_system(arm, theta0)
    m = arm.n_delta
    K1, K2 = np.array(PAPER_K1), np.array(PAPER_K2)
    worst = np.inf
    for signs in itertools.product((1.0, -1.0), repeat=m):
        S = np.diag(signs)
        Acl = A + B @ np.hstack([K2 @ S, K1 @ S])
        worst = min(worst, np.linalg.eigvals(Acl).real.max())
    print(f"least unstable max Re(lambda) over the 16 sign choices: {worst:.4f}")
    assert worst > 0.0


def test_invalid_controller_parameters():
    with pytest.raises(ValueError, match="scheme"):
        ControllerParams(scheme=3)
    with pytest.raises(ValueError, match="k_P"):
        ControllerParams(k_P=0.0)
    with pytest.raises(ValueError, match="T_s"):
        ControllerParams(T_s=0.5)
    with pytest.raises(ValueError, match="together"):
        ControllerParams(K1=PAPER_K1)


def test_torque_limit_clips_and_holds_the_force_integral(arm, plant):
    """tau is clipped to +-tau_max; while it is, the force integral does not wind up."""
    from flexarm.closedloop import initial_plant_state

    x = initial_plant_state(plant)
    x[:2] = [0.0, 0.0]                       # far from the start: a huge demand
    f = np.array([0.0, 0.0])
    free = CompositeController(arm, ControllerParams(tau_max=(1e9, 1e9)))
    lim = CompositeController(arm, ControllerParams(tau_max=(3.0, 2.0)))
    s_free, s_lim = free.initial_state(), lim.initial_state()
    for _ in range(5):
        out_free, s_free = free.step_state(s_free, x, f)
        out_lim, s_lim = lim.step_state(s_lim, x, f)
    assert np.abs(out_free.tau).max() > 40                      # 55 N m asked
    np.testing.assert_array_equal(np.abs(out_lim.tau), [3.0, 2.0])
    assert np.abs(s_free.xi).max() > 0 and np.array_equal(s_lim.xi, np.zeros(2))
    np.testing.assert_array_equal(out_lim.u_s, out_free.u_s)      # the commands, unclipped
    with pytest.raises(ValueError, match="tau_max"):
        ControllerParams(tau_max=(0.0, 1.0))


def test_slow_kinematics_variants_are_the_expansions_of_k(arm):
    """slow_kinematics: "rigid" is k(theta, 0), off the exact tip by O(delta);
    "first_order" k(theta, 0) + J_delta(theta, 0) delta, off by O(delta^2); the rates
    are J(theta, 0) applied to dtheta or to dq."""
    theta = np.array([-1.1, 1.3])
    dq = np.array([0.2, -0.1, 0.03, -0.01, 0.02, 0.005])
    errs = {}
    for kin in ("rigid", "first_order"):
        ctrl = CompositeController(arm, ControllerParams(slow_kinematics=kin))
        for s in (1e-2, 5e-3):
            delta = s * np.array([-1.0, 0.2, -0.5, 0.1])
            full = arm.terms(np.r_[theta, delta], dq)
            rig = arm.overbar_terms(theta, dq[:2])
            p, dp = ctrl._slow_tip(full, rig, delta, dq)
            errs[kin, s] = np.abs(p - full.p).max()
            J0 = rig.J
            np.testing.assert_allclose(dp, J0[:, :2] @ dq[:2] if kin == "rigid" else J0 @ dq)
    assert 1.8 < errs["rigid", 1e-2] / errs["rigid", 5e-3] < 2.2                 # O(delta)
    assert 3.6 < errs["first_order", 1e-2] / errs["first_order", 5e-3] < 4.4     # O(delta^2)
    with pytest.raises(ValueError, match="slow_kinematics"):
        ControllerParams(slow_kinematics="linear")


def test_fast_action_yields_first_under_saturation(arm, plant):
    """While tau would exceed tau_max, u_f is bounded by u_f_share tau_max before tau is
    clipped; unsaturated, u_f is the law's (eqn 19) whatever u_f_share."""
    from flexarm.closedloop import initial_plant_state

    x = initial_plant_state(plant)
    x[plant.arm.n_q + 1] = -8.0              # joint 2 kicked: a large u_f is asked
    f = np.zeros(2)

    def first(**kw):                         # bumpless off: the first sample's u_f asked
        c = CompositeController(arm, ControllerParams(bumpless=False, **kw))
        return c.step_state(c.initial_state(), x, f)[0]

    free = first(tau_max=(1e9, 1e9))
    assert np.abs(free.u_f).max() > 20 and np.abs(free.tau).max() > 20
    for share in (0.25, 1.0):
        out = first(tau_max=(20.0, 20.0), u_f_share=share)
        assert np.all(np.abs(out.u_f) <= share * 20.0 + 1e-12)
        np.testing.assert_array_equal(out.u_s, free.u_s)
        assert np.all(np.abs(out.tau) <= 20.0)
    assert np.all(np.abs(first(tau_max=(1e9, 1e9), u_f_share=0.01).u_f) == np.abs(free.u_f))
    with pytest.raises(ValueError, match="u_f_share"):
        ControllerParams(u_f_share=0.0)
