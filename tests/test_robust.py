"""A wrong model (issue 21): the integral along the plane and the robustness margin.
Plants from flexarm.design.checks (MODEL_ERROR, CORNERS), in process, 10-s runs
(benchmarks/robust_model.py runs the whole sample)."""
import numpy as np
import pytest

from flexarm import ArmParams, ContactParams, FlexibleArm, Plant
from flexarm.cases import case_params
from flexarm.closedloop import simulate_closed_loop
from flexarm.control import CompositeController
from flexarm.design.checks import CORNERS, perturbed_arm, robust_radius

GOAL = np.array([0.65, -0.35])


def _run(case, factors, **prm):
    arm = FlexibleArm(ArmParams())
    plant = Plant(FlexibleArm(perturbed_arm(ArmParams(), factors)), ContactParams(k_e=50.0))
    ctrl = CompositeController(arm, case_params(case, **prm))
    r = simulate_closed_loop(plant, ctrl, 10.0)
    n = plant.arm.n_q
    p_hat = arm.terms(r.x[-1][:n], np.zeros(n)).p          # the tip as the controller sees it
    return r, p_hat


@pytest.mark.parametrize("case", [1, 2])
def test_integral_along_the_plane_removes_the_static_error(case):
    """Every parameter 10 % light (lengths 2 % short): without k_It the tip the
    controller sees rests 2.5 mm (scheme 1) / 4.7 mm (scheme 2) off along the plane
    (its gravity compensation is wrong); with k_It = 2 1/s it rests on p_d, what is
    left is only its kinematic model's error, and the force still settles."""
    f = CORNERS["everything -10 %"]
    r0, p0 = _run(case, f)
    r1, p1 = _run(case, f, k_It=2.0)
    assert r0.error is None and r1.error is None
    assert abs(p0[1] - GOAL[1]) > 2e-3
    assert abs(p1[1] - GOAL[1]) < 2e-5
    last = r1.t >= 9.0
    assert np.abs(r1.f[last, 0] - 5.0).max() < 0.01 * 5.0


@pytest.mark.parametrize("case", [1, 2])
def test_the_margin_says_the_presets_hold_the_declared_model_error(case):
    """rho_robust of the presets, computed, is below 1 (0.99676 / 0.99067: their fast
    gains are designed over the model error), and the corner that moves link 1's first
    mode the most (link 1 10 % lighter, link 2 10 % heavier), inside the declared set,
    settles with the default controller: force within 1 % and the tip at rest (moving
    less than 0.01 mm) over the last second.  The presets before k_D = 8 / k_V = 7 fail
    both: rho_robust 1.0165 / 1.0131, and scheme 1 diverged on that plant at 1.105 s."""
    ctrl = CompositeController(FlexibleArm(ArmParams()), case_params(case))
    assert robust_radius(ctrl, stored=False) < 1.0
    r, _ = _run(case, CORNERS["rho_1 -10 %, rho_2 +10 %"])
    assert r.error is None
    last = r.t >= 9.0
    assert np.abs(r.f[last, 0] - 5.0).max() < 0.01 * 5.0
    assert np.ptp(r.p[last], axis=0).max() < 1e-5


@pytest.mark.parametrize("case", [1, 2])
def test_stored_margin_at_the_presets_is_the_computed_one(case):
    """robust_radius at a preset point returns ROBUST_AT_PRESETS; computed, the same."""
    ctrl = CompositeController(FlexibleArm(ArmParams()), case_params(case))
    assert robust_radius(ctrl) == pytest.approx(robust_radius(ctrl, stored=False), rel=1e-9)


@pytest.mark.integration
@pytest.mark.parametrize("case, k_It", [(1, 0.0), (2, 0.0), (1, 1.0), (2, 2.0)])
def test_robust_sample_settles(case, k_It):
    """A short sample of benchmarks/robust_model.py (the three corners and the first
    three seeded draws) with the default controller (the presets, bumpless; k_It = 0 by
    default): no run diverges, the force is within 1 % over the last second, and the
    margin agrees with the outcome (the radius at the path's start and goal below 1 on
    every plant).  With the integral along the plane (k_It = 1 / 2 1/s) the tip error
    along the plane is its kinematic model's alone (the rest below 0.1 mm; without it
    up to 2.5 / 4.7 mm on "everything -10 %").  With the previous presets (k_D = 6 /
    k_V = 5, no bumpless) the first corner diverges (at 1.105 s / 0.46 s)."""
    import sys
    from pathlib import Path
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import robust_model
    for label, factors in robust_model.plants(3, 21):
        row = robust_model.evaluate(case, label, factors, 10.0, k_It)
        assert row["diverged"] is None, label
        assert row["force_error"] < 0.01, label
        assert max(row["rho"]) < 1.0, label        # the margin agrees with the outcome
        if k_It:
            assert abs(row["tip_rest"]) < 1e-4, label


def test_the_loop_keeps_every_component_of_the_plane_integral_it_integrates():
    """The sampled loop's reduction drops eta's normal component only when the law does
    not integrate it (P_t n = 0: the goal force along the plane's normal); in a
    free-space task (f_goal = 0, P_t = I) both components are kept."""
    from dataclasses import replace

    from flexarm.closedloop import SampledLoop

    arm = FlexibleArm(ArmParams())
    plant = Plant(arm, ContactParams(k_e=50.0))
    base = case_params(1, k_It=1.0)
    m, nx = arm.n_delta, plant.n_x
    eta = (nx + 6 + 2 * m, nx + 7 + 2 * m)                  # (normal, tangential)
    _, keep = SampledLoop(plant, CompositeController(arm, base)).reduction()
    assert eta[1] in keep and eta[0] not in keep
    free = replace(base, trajectory=replace(base.trajectory, f_goal=(0.0, 0.0)))
    _, keep = SampledLoop(plant, CompositeController(arm, free)).reduction()
    assert eta[0] in keep and eta[1] in keep
    _, keep = SampledLoop(plant, CompositeController(arm, replace(base, k_It=0.0))).reduction()
    assert not set(eta) & set(keep)


@pytest.mark.parametrize("case", [1, 2])
def test_bumpless_takes_only_a_consistent_first_sample(case):
    """bumpless starts the washouts at the first sample's z_f, dz_f/dt_f only when its
    tip lies within BUMPLESS_TIP_TOLERANCE of the path's start: from a wrong plant's
    static equilibrium at the start (everything 10 % light, its tip 16 mm off as the
    controller sees it) u_f starts at 0; from a master's zero first sample (case 1:
    theta = 0, the tip 0.71 m away) the sample is the one without bumpless.  The
    compiled law and the reference agree."""
    from dataclasses import replace

    from flexarm.closedloop import initial_plant_state
    from flexarm.control import BUMPLESS_TIP_TOLERANCE

    arm = FlexibleArm(ArmParams())
    plant = Plant(FlexibleArm(perturbed_arm(ArmParams(), CORNERS["everything -10 %"])),
                  ContactParams(k_e=50.0))
    x = initial_plant_state(plant)
    n = plant.arm.n_q
    start = (x[:2], x[n:n + 2], x[2:n], x[n + 2:], np.zeros(2))
    on, off = (CompositeController(arm, case_params(case, bumpless=b)) for b in (True, False))
    assert on.backend == "c"
    p_hat = arm.terms(x[:n], np.zeros(n)).p
    assert 5e-3 < np.linalg.norm(p_hat - (0.55, -0.55)) < BUMPLESS_TIP_TOLERANCE
    for step in ("step", "step_reference"):
        out, nxt = getattr(on, step)(on.initial_state(), *start)
        out0, _ = getattr(off, step)(off.initial_state(), *start)
        np.testing.assert_array_equal(out.u_f, 0.0)
        assert np.abs(out0.u_f).max() > 0.1                 # the kick it removes
        assert not nxt.first
    if case == 1:
        zero = (np.zeros(2), np.zeros(2), np.zeros(4), np.zeros(4), np.zeros(2))
        for step in ("step", "step_reference"):
            (a, sa), (b, sb) = (getattr(c, step)(c.initial_state(), *zero) for c in (on, off))
            for u, v in zip(a + sa[1:7], b + sb[1:7]):
                np.testing.assert_array_equal(u, v)
    # just inside and just outside the tolerance along x, the same in both laws
    th = np.array([-1.4, 1.45])
    for d in (0.99, 1.01):
        p = arm.terms(np.concatenate([th, np.zeros(4)]), np.zeros(6)).p
        prm = case_params(case, bumpless=True)
        tr = replace(prm.trajectory, p_start=tuple(p + (d * BUMPLESS_TIP_TOLERANCE, 0.0)))
        c = CompositeController(arm, replace(prm, trajectory=tr))
        meas = (th, np.zeros(2), np.zeros(4), np.zeros(4), np.zeros(2))
        (a, _), (b, _) = c.step(c.initial_state(), *meas), c.step_reference(c.initial_state(), *meas)
        np.testing.assert_allclose(a.u_f, b.u_f, rtol=1e-12, atol=1e-12)
        assert (np.abs(a.u_f).max() == 0.0) == (d < 1.0)


#: K1, K2 the quick design gives case 2 with k_It = 2 1/s (flexarm.gains.controller_for,
#: fast_gains "quick"; 5 s to design, so kept here): stable at every equilibrium of the
#: path on the model-error plants, lost during the motion on one of them
_K_IT2 = (((1.0199227916130318, 0.08678065794906929, 0.43674870101893576,
            -0.0450930776115254),
           (0.1930301359797496, -0.021095851998242963, 0.12086124453573323,
            -0.001337150368969905)),
          ((3.162976407997863, 0.2680836716748643, 4.182447902368187, 0.44797055835590316),
           (0.029698812818630127, -0.14546698061348334, 1.1706323701670205,
            -0.13813473249404923)))


def test_the_task_check_sees_what_the_margin_cannot():
    """rho_robust linearizes at the path's start and goal: with the gains above it says
    0.99698, stable, yet on the plant with link 1 10 % light and link 2 10 % heavy the
    task is lost at 4.055 s, during the motion.  robust_task runs the task on each plant
    of UNCERTAINTY_SET and names that one; the presets' stored result (every run goes
    through) is the computed one."""
    from flexarm.design.checks import ROBUST_TASK_AT_PRESETS, robust_task

    arm = FlexibleArm(ArmParams())
    ctrl = CompositeController(arm, case_params(2, k_It=2.0, K1=_K_IT2[0], K2=_K_IT2[1]))
    assert robust_radius(ctrl) < 1.0
    lost = robust_task(ctrl)
    assert lost is not None and str(lost).startswith("rho_1 -10 %, rho_2 +10 %: t = 4.0"), lost
    r, _ = _run(2, CORNERS["rho_1 -10 %, rho_2 +10 %"], k_It=2.0, K1=_K_IT2[0], K2=_K_IT2[1])
    assert r.error is not None                      # the CLI's run on that plant: lost too
    for case in (1, 2):
        ctrl = CompositeController(arm, case_params(case))
        assert robust_task(ctrl) is None
        assert robust_task(ctrl, stored=False) == ROBUST_TASK_AT_PRESETS[case]
