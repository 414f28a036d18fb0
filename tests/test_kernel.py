"""The compiled kernel equals the numpy reference (model.py, plant.py) to round-off."""
import ctypes

import numpy as np
import pytest

from flexarm import ArmParams, ContactParams, FlexibleArm, LinkParams, Plant, _ckernel
from conftest import random_states

pytestmark = pytest.mark.skipif(_ckernel.load_kernel() is None,
                                reason="no C compiler: numpy path only")


def _c_derivative(plant, x, tau, f_ext=(0.0, 0.0)):
    dx = np.empty_like(x)
    u = np.r_[tau, f_ext].astype(float)            # the kernel's inputs [tau, f_ext]
    err = plant._lib.flexarm_derivative(ctypes.byref(plant._struct), x.ctypes.data,
                                        u.ctypes.data, dx.ctypes.data)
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
    with pytest.raises(FloatingPointError, match="diverged: non-finite state"):
        plant.advance(x, [0.0, 0.0], 1e-3, 1)


def _backends(plant):
    return plant, Plant(FlexibleArm(plant.arm.params, use_kernel=False), plant.contact,
                        use_kernel=False)


@pytest.mark.parametrize("tau, n, status", [
    ([2.7, 1.7], 50, 0),           # a valid step
    ([60.0, -60.0], 400, 3),       # link tip beyond 0.3 of its length (validity)
    ([1e6, -1e6], 5, 2),           # the arm flies apart: deflections so large that B
])                                 # (affine in delta) loses positive definiteness
def test_one_stepper_one_contract(plant, tau, n, status):
    """Plant.step on both backends: the same status, and on failure the state exactly as
    it was (the last valid state); on success the two agree to round-off."""
    x0 = np.r_[-1.4, 1.45, -0.09, 0.002, -0.008, 0.0, np.zeros(6)]
    out = []
    for p in _backends(plant):
        x = x0.copy()
        assert p.step(x, tau, 1e-3, n) == status, p.backend
        if status:
            assert np.array_equal(x, x0), p.backend
            assert {2: "not positive definite", 3: "deflected by"}[status] in \
                p.why(status, x, tau, 1e-3, n)
        out.append(x)
    np.testing.assert_allclose(out[0], out[1], rtol=1e-9, atol=1e-11)


def test_a_non_finite_state_is_status_1_on_both_backends(plant):
    for p in _backends(plant):
        x = np.r_[np.nan, np.zeros(plant.n_x - 1)]
        assert p.step(x, [0.0, 0.0], 1e-3) == 1, p.backend
        assert np.isnan(x[0]) and not x[1:].any()


def test_advance_is_step_on_a_copy_without_the_validity_check(plant):
    x0 = np.r_[-1.4, 1.45, -0.09, 0.002, -0.008, 0.0, np.zeros(6)]
    y = plant.advance(x0, [60.0, -60.0], 1e-3, 400)          # beyond 0.3 l: no check
    assert plant.invalid_state(y) is not None
    x = x0.copy()
    assert plant.step(x, [60.0, -60.0], 1e-3, 400, check=False) == 0
    assert np.array_equal(x, y)
    assert np.array_equal(x0, np.r_[-1.4, 1.45, -0.09, 0.002, -0.008, 0.0, np.zeros(6)])


def test_native_stepper_is_the_kernels_step(plant):
    """The function a native caller gets (Plant.native_stepper) is Plant.step with the
    check, status for status and bit for bit."""
    fn, model = plant.native_stepper()
    proto = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p,
                             ctypes.c_double, ctypes.c_int)(fn)
    x0 = np.r_[-1.4, 1.45, -0.09, 0.002, -0.008, 0.0, np.zeros(6)]
    for tau, n in (([2.7, 1.7], 7), ([60.0, -60.0], 400)):
        u = np.r_[tau, 0.0, 0.0]                      # u = [tau, f_ext]
        a, b = x0.copy(), x0.copy()
        assert proto(model, a.ctypes.data, u.ctypes.data, 1e-3, n) == plant.step(b, tau, 1e-3, n)
        assert np.array_equal(a, b)


def test_step_takes_only_float64_buffers(plant):
    with pytest.raises(ValueError, match="float64"):
        plant.step(np.zeros(plant.n_x, dtype=np.float32), [0.0, 0.0], 1e-3)


def test_terms_match_reference():
    arm = FlexibleArm(ArmParams(link1=LinkParams(n_modes=3), J_h2_rotor=0.2))
    assert arm._kernel is not None
    for q, dq in random_states(arm, 30, seed=9):
        fast, ref = arm.terms(q, dq), arm.terms_reference(q, dq)
        for a, b, name in zip(fast, ref, fast._fields):
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * max(1.0, np.abs(b).max()),
                                       err_msg=name)


def _law_samples(arm, count, seed):
    """(controller state, measurements) drawn around the cases' configuration."""
    from flexarm.control import ControllerState
    rng = np.random.default_rng(seed)
    m = arm.n_delta
    for _ in range(count):
        st = ControllerState(int(rng.integers(0, 2000)), rng.normal(0, 0.1, 2),
                             rng.normal(0, 0.01, 2), rng.normal(0, 0.01, 2),
                             rng.normal(0, 1, m), rng.normal(0, 1, m),
                             rng.normal(0, 0.01, 2), bool(rng.integers(0, 2)))
        meas = (np.array([-1.4, 1.45]) + rng.normal(0, 0.1, 2), rng.normal(0, 0.3, 2),
                rng.normal(0, 0.02, m), rng.normal(0, 0.05, m), rng.uniform(0, 6, 2))
        yield st, meas


def _law_variants():
    from flexarm.cases import case_params
    yield "case 1", case_params(1)
    yield "case 2", case_params(2)
    yield "case 1, no fast control", case_params(1, fast_control=False)
    yield "case 2, z_s at delta = 0", case_params(2, z_s_at_state=False)
    yield "case 1, rigid kinematics", case_params(1, slow_kinematics="rigid")
    yield "case 2, first-order kinematics", case_params(2, slow_kinematics="first_order")
    yield "case 1, no washouts", case_params(1, tau_w=0.0, tau_v=0.0)
    yield "case 2, saturating", case_params(2, tau_max=(2.0, 1.5), u_f_share=0.5)
    yield "case 1, saturating", case_params(1, tau_max=(2.5, 1.0))
    yield "case 1, paper's gains", case_params(1, paper=True)
    yield "case 1, integral along the plane", case_params(1, k_It=2.0)
    yield "case 2, integral along the plane", case_params(2, k_It=2.0)
    yield "case 2, integral, saturating", case_params(2, k_It=2.0, tau_max=(2.0, 1.5))
    yield "case 1, bumpless washouts", case_params(1, bumpless=True)
    yield "case 2, bumpless, saturating", case_params(2, bumpless=True, tau_max=(2.0, 1.5))
    from flexarm.trajectory import Trajectory
    yield "case 1, integral, free space", case_params(1, k_It=2.0, trajectory=Trajectory(
        f_goal=(0.0, 0.0)))
    yield "case 1, integral, tilted goal force", case_params(1, k_It=2.0, trajectory=Trajectory(
        f_goal=(4.0, -3.0)))


@pytest.mark.parametrize("label, prm", list(_law_variants()), ids=lambda v: str(v)[:30])
def test_control_law_matches_reference(label, prm):
    """The compiled sample (flexarm_control_step) against CompositeController's numpy
    reference on random states, measurements and controller states: outputs and next
    state equal to round-off, in both schemes, with and without the actuator limit."""
    from flexarm.control import CompositeController
    arm = FlexibleArm(ArmParams())
    ctrl = CompositeController(arm, prm)
    assert ctrl.backend == "c"
    saturated = 0
    for st, meas in _law_samples(arm, 100, seed=11):
        (out, nxt), (ref, nref) = ctrl.step(st, *meas), ctrl.step_reference(st, *meas)
        saturated += bool(np.any(np.abs(ref.tau) >= np.array(prm.tau_max)))
        for a, b, name in zip(out, ref, ref._fields):
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12, err_msg=name)
        assert nxt.k == nref.k == st.k + 1
        for a, b, name in zip(nxt[1:], nref[1:], nref._fields[1:]):
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12, err_msg=name)
    # both branches of the actuator limit are taken where the variant is about it
    assert saturated > 10 if "saturating" in label else saturated < 100


def test_control_law_on_a_three_mode_arm_and_at_a_singularity():
    from flexarm.cases import case_params
    from flexarm.control import CompositeController
    from flexarm.gains import controller_for
    arm3 = FlexibleArm(ArmParams(link1=LinkParams(n_modes=3), link2=LinkParams(n_modes=3)))
    ctrl = CompositeController(arm3, case_params(1, fast_gains="lq"))
    st = ctrl.initial_state()
    meas = (np.array([-1.4, 1.45]), np.array([0.1, -0.2]), np.full(6, 0.01), np.full(6, 0.1),
            np.array([3.0, 0.0]))
    (a, _), (b, _) = ctrl.step(st, *meas), ctrl.step_reference(st, *meas)
    np.testing.assert_allclose(np.concatenate(a), np.concatenate(b), rtol=1e-12, atol=1e-12)
    # theta_2 = 0 (arm stretched): J_theta singular; the kernel declines, the reference
    # raises as before
    ctrl2 = controller_for(FlexibleArm(ArmParams()), case_params(2))
    meas = (np.array([-1.0, 0.0]), np.zeros(2), np.zeros(4), np.zeros(4), np.zeros(2))
    with pytest.raises(np.linalg.LinAlgError):
        ctrl2.step(ctrl2.initial_state(), *meas)


@pytest.mark.parametrize("label, prm", list(_law_variants())[:6], ids=lambda v: str(v)[:30])
def test_fast_variables_match_reference(label, prm):
    """The compiled fast variables (flexarm_fast_variables, what the design's
    linearization reads) against the numpy reference, u_f on or off."""
    from flexarm.control import CompositeController
    arm = FlexibleArm(ArmParams())
    ctrl = CompositeController(arm, prm)
    for st, meas in _law_samples(arm, 50, seed=12):
        for a, b in zip(ctrl.fast_variables(st, *meas),
                        ctrl.fast_variables_reference(st, *meas)):
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)


def test_rigid_equivalent_step_matches_reference():
    """flexarm_rigid_step (eqn 13 on a plane, what rho_slow integrates) against the numpy
    RK4 of RigidEquivalent, in contact and in free space."""
    from flexarm.design import RigidEquivalent
    arm = FlexibleArm(ArmParams())
    for contact in (ContactParams(k_e=500.0), ContactParams(k_e=0.0),
                    ContactParams(k_e=50.0, n=(0.6, 0.8), p_o=(0.3, -0.2))):
        rig = RigidEquivalent(arm, contact)
        rng = np.random.default_rng(4)
        for _ in range(20):
            y = np.r_[np.array([-1.2, 1.5]) + rng.normal(0, 0.2, 2), rng.normal(0, 1, 2)]
            tau = rng.uniform(-3, 3, 2)
            ref = y.copy()
            for _ in range(5):
                ref = rig.rk4_step(ref, tau, 1e-3)
            np.testing.assert_allclose(rig.advance(y, tau, 1e-3, 5), ref, rtol=1e-12,
                                       atol=1e-13)


@pytest.mark.parametrize("label, prm", [v for v in _law_variants() if v[0] in (
    "case 1", "case 2", "case 1, integral along the plane", "case 2, saturating",
    "case 1, no fast control")], ids=lambda v: str(v)[:30])
def test_sampled_loop_map_and_jacobian_are_the_reference(label, prm):
    """flexarm_loop_jacobian (the design's linearization in one kernel call) against
    SampledLoop's Python path on random loop states: Phi and its central-difference
    Jacobian equal bit for bit (the same kernel calls in the same order), with the torque
    at once, 1 ms and a sample late, on the controller's own arm and on a plant with a
    third mode per link the controller does not model."""
    from flexarm.cases import case_params
    from flexarm.closedloop import SampledLoop
    from flexarm.control import CompositeController
    from flexarm.design.points import nominal_plant, path_equilibria

    arm = FlexibleArm(ArmParams())
    ctrl = CompositeController(arm, prm)
    three = FlexibleArm(ArmParams(link1=LinkParams(n_modes=3), link2=LinkParams(n_modes=3)))
    rng = np.random.default_rng(5)
    for plant in (nominal_plant(arm, prm), Plant(three, nominal_plant(arm, prm).contact)):
        for delay in (0, 1, 5):
            loop = SampledLoop(plant, ctrl, delay=delay)
            pt = path_equilibria()[4]
            X0 = SampledLoop(nominal_plant(arm, prm), CompositeController(
                arm, case_params(prm.scheme))).case_fixed_point(pt.p, pt.f)  # unsaturated
            n = plant.arm.n_q
            x = np.zeros(plant.n_x)
            x[:2], x[n:n + 2] = X0[:2], X0[6:8]              # the rigid part of the fixed point
            X = np.concatenate([x, X0[12:], [0.3, -0.2] if delay else []])
            X = X + 1e-3 * rng.normal(size=X.size) * np.maximum(1.0, np.abs(X))
            assert loop._kernel(X) is not None and loop._kernel(X, np.ones(X.size)) is not None
            np.testing.assert_array_equal(loop(X), loop.call_reference(X))
            np.testing.assert_array_equal(loop.jacobian(X), loop.jacobian_reference(X))


def test_the_compiled_closed_loop_is_the_python_loop():
    """simulate_closed_loop in one kernel call (flexarm_closed_loop) against every sample
    taken in Python (compiled=False): every recorded array and the error the same bits,
    with delays, a tip-force pulse, first inputs, a torque pulse, a divergence stopped by
    the validity guard, an unmodelled third mode, and a 0-s run."""
    from flexarm.cases import case_params
    from flexarm.closedloop import TipForce, simulate_closed_loop
    from flexarm.gains import controller_for

    arm = FlexibleArm(ArmParams())
    three = FlexibleArm(ArmParams(link1=LinkParams(n_modes=3, damping=(0.0,) * 3),
                                  link2=LinkParams(n_modes=3, damping=(0.0,) * 3)))
    # link densities 30 % apart: beyond the model error the presets hold (10 %), stopped
    # by the validity guard at 0.37 s (10 % apart they settle since the presets of issue 21)
    wrong = FlexibleArm(ArmParams(link1=LinkParams(rho=0.7), link2=LinkParams(rho=1.3)))
    zero = (np.zeros(2), np.zeros(2), np.zeros(4), np.zeros(4), np.zeros(2))
    runs = [(1, arm, 2.0, {}), (2, arm, 2.0, {}), (1, arm, 1.0, {"delay": 1}),
            (2, arm, 1.0, {"delay": 5}), (1, arm, 0.0, {}),
            (2, arm, 6.5, {"disturbance": [TipForce(6.0, (0.0, 5.0), 0.05)]}),
            (1, arm, 0.5, {"first_inputs": zero}),
            (2, arm, 0.5, {"tau_pulse": (np.array([3.0, 1.0]), 4)}),
            (1, three, 1.0, {}), (1, wrong, 1.5, {})]
    errors = 0
    for scheme, plant_arm, T, kw in runs:
        ctrl = controller_for(arm, case_params(scheme))
        plant = Plant(plant_arm, ContactParams())
        a = simulate_closed_loop(plant, ctrl, T, **kw)
        b = simulate_closed_loop(plant, ctrl, T, compiled=False, **kw)
        assert a.error == b.error, (scheme, kw)
        errors += a.error is not None
        for name in ("t", "x", "f", "p", "tau", "u_s", "u_f", "p_d", "f_d", "f_ext"):
            x, y = getattr(a, name), getattr(b, name)
            assert (x is None and y is None) or np.array_equal(x, y, equal_nan=True), name
    assert errors == 2            # the pulse in scheme 2 and the wrong densities diverge
