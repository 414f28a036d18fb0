"""The fast-gain design on the sampled closed loop (flexarm.design) and its presets."""
import numpy as np
import pytest

from flexarm.cases import case_params
from flexarm.closedloop import SampledLoop
from flexarm.control import CompositeController
from flexarm.design import (design_structured_gains, loop_matrices, path_equilibria,
                            spectral_radius)
from flexarm.presets import DESIGNED_GAINS


@pytest.fixture(scope="module")
def mats(plant):
    return {case: [loop_matrices(plant, case_params(case), pt) for pt in path_equilibria()]
            for case in (1, 2)}


@pytest.mark.parametrize("case", [1, 2])
def test_affine_decomposition_matches_direct_linearization(plant, mats, case):
    """A0 + B_u [K1 K2] C has the eigenvalues of the loop linearized with the gains in."""
    prm = case_params(case)
    ctrl = CompositeController(plant.arm, prm)
    L = SampledLoop(plant, ctrl)
    direct = np.abs(L.eigenvalues(L.case_fixed_point((0.65, -0.35), (5.0, 0.0)))).max()
    affine = spectral_radius([mats[case][4]], *DESIGNED_GAINS[case])[0]   # final point
    assert affine == pytest.approx(direct, abs=1e-6)


@pytest.mark.parametrize("case", [1, 2])
def test_presets_stable_at_every_design_point(mats, case):
    rho = spectral_radius(mats[case], *DESIGNED_GAINS[case])
    print(f"case {case}: spectral radius at the {len(rho)} design points "
          f"{np.round(rho, 4).tolist()}")
    assert rho.max() < 1.0
    zero = np.zeros((2, 4))
    assert spectral_radius(mats[case], zero, zero).max() > 1.0


def test_papers_gains_unstable_on_this_model(plant):
    """Paper's slow gains with its K1, K2: far from stable (sampled loop at the end)."""
    for case in (1, 2):
        L = SampledLoop(plant, CompositeController(plant.arm, case_params(case, paper=True)))
        rho = np.abs(L.eigenvalues(L.case_fixed_point((0.65, -0.35), (5.0, 0.0)))).max()
        print(f"case {case}, paper's gains and K1, K2: spectral radius {rho:.3f}")
        assert rho > 1.5


def test_design_improves_on_zero_gains(mats):
    """One random start at the final point of case 2 already stabilizes."""
    m = [mats[2][4]]
    K1, K2, rho = design_structured_gains(m, n_starts=1, seed=3)
    assert rho[0] < 1.0 < spectral_radius(m, 0 * K1, 0 * K2)[0]


def test_eqn15_alone_is_not_the_judge(plant, mats):
    """On this arm the fast system (eqn 15) is neither sufficient nor necessary:
    LQ gains that stabilize eqn 15 leave the sampled loop unstable, and the designed
    gains that stabilize the loop do not stabilize eqn 15 alone."""
    from flexarm import static_equilibrium
    from flexarm.control import design_fast_gains

    theta0 = static_equilibrium(plant.arm, [0.55, -0.55]).theta
    lq = design_fast_gains(plant.arm, theta0, 0.005, 0.0, 100.0, 1.0)
    loop_lq = spectral_radius(mats[1], lq.K1, lq.K2).max()
    K1, K2 = (np.array(k) for k in DESIGNED_GAINS[1])
    fast_designed = np.abs(np.linalg.eigvals(lq.Ad + lq.Bd @ np.hstack([K2, K1]))).max()
    loop_designed = spectral_radius(mats[1], K1, K2).max()
    print(f"LQ on eqn 15: eqn 15 {lq.rho:.4f}, sampled loop {loop_lq:.4f}; designed: "
          f"eqn 15 {fast_designed:.3f}, sampled loop {loop_designed:.4f}")
    assert lq.rho < 1.0 < loop_lq
    assert loop_designed < 1.0 < fast_designed


def test_goal_self_check_tells_stable_from_unstable(arm):
    """The controller's self-check (rho_goal): the presets are stable at the goal with
    the torque at once, 1 ms and one sample late; the paper's K1, K2 and the slow law
    alone are not, and the cause names what to change."""
    from dataclasses import replace as _replace

    from flexarm.control import CompositeController
    from flexarm.cases import case_params
    from flexarm.design import goal_spectral_radius, instability_cause

    for case, worst in ((1, 0.9925), (2, 0.9850)):     # measured 0.99242, 0.98483
        r = goal_spectral_radius(CompositeController(arm, case_params(case)))
        assert r.shape == (3,) and r.max() < worst
    paper = case_params(1, paper=True)
    assert goal_spectral_radius(CompositeController(arm, paper)).max() > 3.0
    assert "paper's printed K1, K2" in instability_cause(paper)
    off = _replace(case_params(1), fast_control=False)
    assert goal_spectral_radius(CompositeController(arm, off)).max() > 1.005    # 1.2676
    assert "fast control is off" in instability_cause(off)
    odd = _replace(case_params(2), k_D=4.0)
    assert goal_spectral_radius(CompositeController(arm, odd)).max() > 1.0
    cause = instability_cause(odd)
    assert "--scheme 2 --set controller.k_D=4" in cause
    from flexarm.design.cli import resolve                  # the command it names works
    items = cause.split("--scheme 2 ", 1)[1].split("--set ")[1:]
    assert resolve([i.strip() for i in items], 2)[1].k_D == 4.0


def test_task_validity_names_equilibria_outside_the_model():
    """The task's own static equilibria (tip on the plane pressing f_goal along the
    path) must lie inside the plant model.  EI = 5 N m^2 on both links pressing 5 N on
    k_e = 50: link 1's tip deflects 0.167 m at the path's start, beyond 0.3 of its
    0.5 m (any controller must cross the plant's guard); on k_e = 500 the tip rests
    0.09 m nearer the base and the worst point deflects 0.142 m (inside).  10 N on k_e
    = 20 puts the tip at x = 1.05 m, beyond the 1 m arm."""
    from dataclasses import replace as _replace

    from flexarm import ArmParams, ContactParams, FlexibleArm, LinkParams, Plant
    from flexarm.closedloop import contact_equilibrium
    from flexarm.design import task_validity
    from flexarm.trajectory import Trajectory

    soft = FlexibleArm(_replace(ArmParams(), link1=LinkParams(EI=5.0), link2=LinkParams(EI=5.0)))
    why = task_validity(Plant(soft, ContactParams(k_e=50.0)), Trajectory())
    assert why is not None and "0% of the path" in why and "link 1" in why
    x = contact_equilibrium(Plant(soft, ContactParams(k_e=50.0)), (0.65, -0.55), (5.0, 0.0))
    w1 = Plant(soft).tip_deflections(x)[0]
    assert abs(w1) > 0.15 and f"{w1:.4g} m" in why                       # -0.1666
    assert task_validity(Plant(soft, ContactParams(k_e=500.0)), Trajectory()) is None
    assert task_validity(Plant(soft, ContactParams(k_e=0.0)), Trajectory()) is None
    paper = FlexibleArm(ArmParams())
    for k_e in (20.0, 50.0, 500.0):
        assert task_validity(Plant(paper, ContactParams(k_e=k_e)), Trajectory()) is None
    far = task_validity(Plant(paper, ContactParams(k_e=20.0)), Trajectory(f_goal=(10.0, 0.0)))
    assert far is not None and "beyond the arm's reach" in far and "(1.05, -0.55)" in far


@pytest.mark.integration
def test_quick_design_repairs_stiffer_links():
    """EI = 20 N m^2 on both links, scheme 1: the preset gains are unstable at the goal
    (1.16); the quick design (seconds, warm-started from them) gives a stable loop at
    every design point (the task on k_e_nominal, the goal on every k_e of K_E_SET), and
    the controller built with fast_gains='quick' uses exactly those gains."""
    import time
    from dataclasses import replace as _replace

    from flexarm import ArmParams, FlexibleArm, LinkParams
    from flexarm.control import CompositeController
    from flexarm.cases import case_params
    from flexarm.design import goal_spectral_radius, quick_design
    from flexarm.gains import controller_for

    arm = FlexibleArm(_replace(ArmParams(), link1=LinkParams(EI=20.0),
                               link2=LinkParams(EI=20.0)))
    prm = case_params(1)
    assert goal_spectral_radius(CompositeController(arm, prm)).max() > 1.1
    t0 = time.perf_counter()
    K1, K2, rho = quick_design(arm, prm)
    print(f"quick design: {time.perf_counter() - t0:.1f} s, worst rho {rho.max():.5f}")
    assert rho.size == 27 + 4 * 3 and rho.max() < 1.0
    ctrl = controller_for(arm, _replace(prm, fast_gains="quick"))
    np.testing.assert_array_equal(ctrl.K1, K1)
    assert goal_spectral_radius(ctrl).max() < 1.0


@pytest.mark.integration
def test_quick_design_falls_back_to_zero_gains(monkeypatch):
    """Scheme 1 from a warm start far from any stable gains (K0 = 20 x the presets):
    the continuation ends unstable (5.87 over the quick design points); run again from
    zero gains it is stable (0.99109), and the
    controller's self-check agrees at the goal.  (With scheme 1's previous presets the
    warm start itself ended unstable at T_s = 10 ms, 1.006, and the fallback gave
    0.9915; the present presets give 0.9883 there from the warm start.)"""
    from dataclasses import replace as _replace

    from flexarm import ArmParams, FlexibleArm
    from flexarm.control import CompositeController
    from flexarm.cases import case_params
    from flexarm.design import QUICK_ZERO_FALLBACK, goal_spectral_radius, quick_design

    import re

    arm = FlexibleArm(ArmParams())
    prm = case_params(1)
    K0 = tuple(20.0 * np.array(K) for K in DESIGNED_GAINS[1])
    monkeypatch.setitem(QUICK_ZERO_FALLBACK, 1, True)
    log = []
    K1, K2, rho = quick_design(arm, prm, K0=K0, progress=log.append)
    print(f"quick design from 20 x the presets, with the fallback: {rho.max():.5f}")
    radius = lambda label: [float(m.group(1)) for line in log if f"({label})" in line
                            for m in [re.search(r"radius ([0-9.]+)", line)]]
    # the warm start's continuation ends unstable (5.87), so it runs from zero gains
    assert radius("warm start")[-1] > 1.0 and radius("from zero gains")
    assert rho.max() < 0.999
    ctrl = CompositeController(arm, _replace(prm, K1=tuple(map(tuple, K1)),
                                             K2=tuple(map(tuple, K2))))
    assert goal_spectral_radius(ctrl).max() < 1.0


def test_linearization_predicts_spillover_into_unmodelled_modes():
    """The sampled loop with a 3-mode-per-link plant (undamped, as the paper's links)
    and the 2-mode controller (it measures the first two modes of each link), at the
    goal on k_e = 50: with the torque at once or 1 ms late both presets hold it (the
    envelope's undamped 3-mode runs settle; scheme 1's previous presets, whose slow
    system was unstable on stiff planes, did not: 1.009, diverging at 8.6 s); with the
    torque one whole sample late (a parallel master with the controller stepped at
    T_s) link 1's third mode grows in both schemes (1.0047 and 1.0075)."""
    from dataclasses import replace as _replace

    from flexarm import ArmParams, FlexibleArm, LinkParams
    from flexarm.params import ContactParams
    from flexarm.plant import Plant

    arm2 = FlexibleArm(ArmParams())
    arm3 = FlexibleArm(_replace(ArmParams(), link1=LinkParams(n_modes=3),
                                link2=LinkParams(n_modes=3)))
    plant3 = Plant(arm3, ContactParams(k_e=50.0))
    rho = {(c, d): spectral_radius([loop_matrices(plant3, case_params(c), path_equilibria(
        delays=(d,))[4], ctrl_arm=arm2)], *DESIGNED_GAINS[c])[0]
        for c in (1, 2) for d in (0, 1, 5)}
    print(f"3 modes per link in the plant: spectral radius at the goal (case, delay) {rho}")
    assert all(rho[c, d] < 1.0 for c in (1, 2) for d in (0, 1))
    assert all(rho[c, 5] > 1.003 for c in (1, 2))
    with pytest.raises(ValueError, match="modes per link"):
        loop_matrices(Plant(arm2), case_params(1), path_equilibria()[4], ctrl_arm=arm3)


@pytest.mark.parametrize("beta", [30.0, 3000.0])
def test_design_objective_gradient_matches_finite_differences(mats, beta):
    """The log-sum-exp bound on the spectral radius and its gradient in K (one matrix
    product per design point, from the eigenvector sensitivities) agree with central
    differences, and the bound lies within log(N) / beta above the true maximum."""
    from flexarm.design import _lse

    M = mats[2][:4]
    lead = np.array([0.0, 0.004, 0.0, 0.002])
    K = np.hstack(DESIGNED_GAINS[2]).ravel()
    f, g = _lse(K, M, beta, 1e-5, 4, lead)
    eps = 1e-7
    fd = np.array([(_lse(K + eps * e, M, beta, 1e-5, 4, lead)[0]
                    - _lse(K - eps * e, M, beta, 1e-5, 4, lead)[0]) / (2 * eps)
                   for e in np.eye(K.size)])
    np.testing.assert_allclose(g, fd, rtol=1e-4, atol=1e-6 * np.abs(fd).max())
    top = (spectral_radius(M, *DESIGNED_GAINS[2]) + lead).max()
    n = sum(m.A0.shape[0] for m in M)
    assert top <= f - 1e-5 * K @ K <= top + np.log(n) / beta + 1e-12


def test_design_lead_holds_points_below_the_others():
    """``lead``: max_j (rho_j + lead_j) is minimized.  Two scalar loops whose radii
    |0.9 + k| and |0.9 - k| pull the gain k (K1[0, 0]) apart: without a lead the
    minimax is k = 0 (both 0.9); with lead d on the first, k = -d / 2, radii 0.9 - d / 2
    and 0.9 + d / 2 (closed form), so the first point is held d below the second."""
    from flexarm.design import LoopMatrices

    B = np.array([[1.0, 0.0]])
    mats = [LoopMatrices(np.array([[0.9]]), B, np.array([[c], [0.0]]), np.zeros(1))
            for c in (1.0, -1.0)]
    for d in (0.0, 0.02):
        K1, K2, rho = design_structured_gains(mats, n_starts=0, mu=1e-9, lead=[d, 0.0])
        np.testing.assert_allclose(K1[0, 0], -d / 2, atol=1e-4)
        np.testing.assert_allclose(rho, [0.9 - d / 2, 0.9 + d / 2], atol=1e-4)


def test_slow_system_closed_forms():
    """The sampled slow system alone (eqn 13 with the slow law; flexarm.design.
    slow_system_eigenvalues) against its closed forms.  Scheme 2's inverse dynamics
    make the tip obey s^2 + k_D s + k_P whatever the force, so along the plane normal
    the slow loop factors as (s^2 + k_D s + k_P)(k_A s^2 + k_V s + k_e): both pairs,
    sampled as exp(s T_s), are among its eigenvalues to the hold's error, O(T_s^2):
    with k_V = 7 7.3e-4 for the compliance at k_e = 20, 8.9e-4 at 100, 1.9e-3 for the
    position pair, each about a quarter of it at half T_s.  Scheme 1's force integral,
    slow beside the position loop for a small k_I, is the real pole
    s = -k_I k_e / (k_P + k_F k_e)."""
    from dataclasses import replace as _replace

    from flexarm import ArmParams, FlexibleArm
    from flexarm.design import DesignPoint, slow_system_eigenvalues

    arm = FlexibleArm(ArmParams())

    def misses(prm, k_e):
        lam = slow_system_eigenvalues(arm, prm, DesignPoint((0.55 + 5.0 / k_e, -0.35),
                                                            (5.0, 0.0)), k_e)
        return [max(np.abs(lam - np.exp(s * prm.T_s)).min() for s in np.roots(poly))
                for poly in ([prm.k_A, prm.k_V, k_e], [1.0, prm.k_D, prm.k_P])]

    prm = case_params(2)
    for k_e in (20.0, 100.0):
        full, half = misses(prm, k_e), misses(_replace(prm, T_s=prm.T_s / 2), k_e)
        assert full[0] < 1.5e-3 and full[1] < 3e-3
        for a, b in zip(full, half):
            assert 3.5 < a / b < 4.5                        # the hold's error, O(T_s^2)
    for k_I, k_F, k_e in ((0.1, 0.0, 20.0), (0.1, 1.0, 100.0)):
        prm = case_params(1, k_P=150.0, k_D=4.0, k_I=k_I, k_F=k_F)
        lam = slow_system_eigenvalues(arm, prm, DesignPoint((0.55 + 5.0 / k_e, -0.35),
                                                            (5.0, 0.0)), k_e)
        s = -k_I * k_e / (prm.k_P + k_F * k_e)
        s_loop = np.log(lam[np.argmin(np.abs(lam - np.exp(s * prm.T_s)))]).real / prm.T_s
        assert s_loop == pytest.approx(s, rel=0.01)


def test_unmodelled_matrices_are_the_spillover_points():
    """flexarm.design.unmodelled_matrices (the design command's --unmodelled): a plant
    with one undamped mode more per link, the task's nine points with the torque at
    once and 1 ms late.  At the goal, A0 + B_u [K1 K2] C with the presets has the
    eigenvalues of the sampled loop itself (SampledLoop, linearized by differences with
    the gains in) of the 3-mode plant under the 2-mode controller (radius 0.99915 at
    once, 0.99931 1 ms late, the same to 1e-8; every modulus to 1.5e-6)."""
    from dataclasses import replace as _replace

    from flexarm import ArmParams, ContactParams, FlexibleArm, LinkParams, Plant
    from flexarm.design import unmodelled_matrices

    arm2 = FlexibleArm(ArmParams())
    prm = case_params(1)
    mats, tags = unmodelled_matrices(arm2, prm, (50.0,))
    assert len(mats) == 18 and [t[1].delay for t in tags] == [0] * 9 + [1] * 9
    assert all(t[2] == "unmodelled mode" for t in tags)
    arm3 = FlexibleArm(_replace(ArmParams(), link1=LinkParams(n_modes=3),
                                link2=LinkParams(n_modes=3)))
    K = np.hstack([np.array(k) for k in DESIGNED_GAINS[1]])
    for delay in (0, 1):
        m = mats[4 + 9 * delay]
        assert tags[4 + 9 * delay][1][:2] == ((0.65, -0.35), (5.0, 0.0))      # the goal
        L = SampledLoop(Plant(arm3, ContactParams(k_e=50.0)),
                        CompositeController(arm2, prm), delay=delay)
        lam = L.eigenvalues(L.case_fixed_point((0.65, -0.35), (5.0, 0.0)))
        affine = np.linalg.eigvals(m.A0 + m.B_u @ K @ m.C)
        assert affine.size == lam.size == 25 + 2 * delay
        assert np.abs(affine).max() == pytest.approx(np.abs(lam).max(), abs=1e-6)
        # every modulus, to the differences' error (1.5e-6 at most)
        np.testing.assert_allclose(np.sort(np.abs(affine)), np.sort(np.abs(lam)), atol=1e-5)


def test_nominal_lead_picks_the_nominal_plane():
    """nominal_lead gives the lead to the points on k_e_nominal with u_f unscaled and
    the plant modelled, and 0 to the other planes, the gain margin and the unmodelled
    points."""
    from flexarm.design import DesignPoint, nominal_lead

    prm = case_params(2)
    pt = DesignPoint((0.65, -0.35), (5.0, 0.0))
    tags = [(prm.k_e_nominal, pt), (20.0, pt), (prm.k_e_nominal, pt._replace(gain=1.4)),
            (prm.k_e_nominal, pt, "unmodelled mode"), (prm.k_e_nominal, pt._replace(delay=5))]
    np.testing.assert_array_equal(nominal_lead(prm, tags, 0.01), [0.01, 0, 0, 0, 0.01])


@pytest.mark.parametrize("bad", [["--nominal-lead", "-0.01"], ["--nominal-lead", "0.5"],
                                 ["--set", "k_P=-1"]])
def test_design_command_refuses_bad_values(bad, capsys):
    """python -m flexarm.design: a bad value ends with exit status 2 and one line, before
    anything is designed."""
    from flexarm.design import main

    assert main(["--quick"] + bad) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:"), err


def test_slow_goal_radius_leaves_out_planes_beyond_reach(arm):
    """f_goal = 10 N: on k_e = 20 N/m the goal's tip would rest at x = 1.05 m, beyond the
    arm's reach (1 m); that plane is left out (k_e_nominal 50 and 500 remain), and on
    the nominal plane an unreachable goal is still an error."""
    from dataclasses import replace

    from flexarm.design import slow_goal_radius

    prm = case_params(1)
    far = replace(prm, trajectory=replace(prm.trajectory, f_goal=(10.0, 0.0)))
    rho, kes = slow_goal_radius(CompositeController(arm, far))
    np.testing.assert_array_equal(kes, [50.0, 500.0])
    assert np.all(rho < 1.0)
    with pytest.raises(ValueError, match="outside the workspace"):
        slow_goal_radius(CompositeController(arm, replace(far, k_e_nominal=20.0)))


def test_slow_system_designs_no_fast_gains(arm, monkeypatch):
    """The slow system alone has no u_f, so it must not design K1, K2: a controller with
    fast_gains = 'quick' (the FMU's fast_gains = 4) once ran three quick designs more
    for rho_slow (16 s instead of 20 ms)."""
    import copy
    from dataclasses import replace

    import flexarm.design as design
    import flexarm.gains

    prm = case_params(1)
    ctrl = CompositeController(arm, prm)
    monkeypatch.setattr(flexarm.gains, "quick_design",     # where controller_for finds it
                        lambda *a, **k: pytest.fail("the slow system designed fast gains"))
    quick = copy.copy(ctrl)          # as if its K1, K2 had been designed at initialization
    object.__setattr__(quick, "params", replace(prm, fast_gains="quick"))
    rho, _ = design.slow_goal_radius(quick)
    np.testing.assert_allclose(rho, design.slow_goal_radius(ctrl)[0], rtol=0, atol=0)


@pytest.mark.parametrize("scheme", [1, 2])
def test_stored_preset_self_checks_are_the_computed_ones(arm, scheme):
    """flexarm.presets.PRESET_CHECKS (what the controller FMU publishes at a preset point
    without computing it) against the checks computed: equal to 1e-12; off the preset
    point (one gain changed) nothing stored is used."""
    from dataclasses import replace as _replace

    from flexarm.cases import case_params as _case
    from flexarm.design import self_checks, task_check
    from flexarm.gains import controller_for
    from flexarm.presets import PRESET_CHECKS

    ctrl = controller_for(arm, _case(scheme))
    stored, computed = self_checks(ctrl), self_checks(ctrl, stored=False)
    for a, b, name in zip(stored, computed, stored._fields):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=0, err_msg=f"{name}: {b.tolist()!r}")
    assert task_check(arm, ctrl.params) is None
    assert task_check(arm, ctrl.params, stored=False) == PRESET_CHECKS[scheme]["validity"]
    off = controller_for(arm, _replace(_case(scheme), k_D=_case(scheme).k_D * 1.01))
    assert self_checks(off).rho_goal[0] != stored.rho_goal[0]


def test_shared_linearization_is_the_same():
    """robust_matrices shares each equilibrium's fixed point and C over its delays: the
    matrices are those of linearizing every delay on its own, bit for bit."""
    from flexarm import ArmParams, FlexibleArm
    from flexarm.design import robust_matrices

    arm, prm = FlexibleArm(ArmParams()), case_params(1, k_P=200.0)
    a, ta = robust_matrices(arm, prm, (50.0,), quick=True, shared=False)
    b, tb = robust_matrices(arm, prm, (50.0,), quick=True)
    assert ta == tb and len(a) == 27
    for M, N in zip(a, b):
        for x, y in zip(M, N):
            np.testing.assert_array_equal(x, y)


def test_batched_objective_is_the_per_matrix_one(mats):
    """The design objective batched over the points (_stack) equals the one evaluated a
    matrix at a time, value and gradient, to round-off."""
    from flexarm.design.optimize import _lse, _stack

    M = mats[1] + [m._replace(A0=m.A0[:-1, :-1], B_u=m.B_u[:-1], C=m.C[:, :-1])
                   for m in mats[1][:3]]          # two sizes, as with delayed points
    K = np.hstack(DESIGNED_GAINS[1]).ravel()
    lead = np.linspace(0.0, 0.01, len(M))
    for beta in (100.0, 3000.0):
        f1, g1 = _lse(K, M, beta, 1e-5, 4, lead)
        f2, g2 = _lse(K, _stack(M), beta, 1e-5, 4, lead)
        assert abs(f1 - f2) < 1e-13
        np.testing.assert_allclose(g2, g1, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("case", [1, 2])
def test_acting_part_has_the_loops_eigenvalues(mats, case):
    """The part of a loop the gains act on (acting_part) and the eigenvalues fixed on the
    rest are the whole loop's, at random gains, with the same derivatives in K: the
    objective on the reduced stack equals the per-matrix one (value and gradient).  The
    rest is the poles of the controller's first-order filters, exp(-T_s/tau_w) and
    exp(-T_s/tau_v) (both 0.9512 at the presets): 6 states in scheme 1, 7 or 8 in
    scheme 2 (at these points, the torque at once)."""
    from flexarm.design import acting_part
    from flexarm.design.optimize import _lse, _stack

    M = mats[case]
    prm = case_params(case)
    rng = np.random.default_rng(3)
    for L in M:
        P = acting_part(L)
        assert P.fixed.size == L.A0.shape[0] - P.A0.shape[0] in {1: (6,), 2: (7, 8)}[case]
        np.testing.assert_allclose(P.fixed, np.exp(-prm.T_s / prm.tau_w), rtol=1e-8)  # a cluster
        for K in rng.normal(0.0, 0.5, (3, 2, 8)):
            whole = np.sort(np.abs(np.linalg.eigvals(L.A0 + L.B_u @ K @ L.C)))
            part = np.sort(np.concatenate([
                np.abs(np.linalg.eigvals(P.A0 + P.B_u @ K @ P.C)), P.fixed]))
            np.testing.assert_allclose(part, whole, rtol=0, atol=1e-8)  # the cluster: 3e-9
            assert abs(part[-1] - whole[-1]) < 1e-11 * whole[-1]
    K = np.hstack(DESIGNED_GAINS[case]).ravel()
    lead = np.linspace(0.0, 0.01, len(M))
    for beta in (100.0, 3000.0):
        f1, g1 = _lse(K, M, beta, 1e-5, 4, lead)
        f2, g2 = _lse(K, _stack(M, reduce=True, chunk=4), beta, 1e-5, 4, lead)
        assert abs(f1 - f2) < 1e-11
        np.testing.assert_allclose(g2, g1, rtol=1e-7, atol=1e-9 * np.abs(g1).max())


@pytest.mark.parametrize("scheme, change", [(1, {}), (2, {}), (2, {"tau_w": 0.3}),
                                            (2, {"tau_v": 1.0})])
def test_acting_part_reduces_every_quick_design_point(arm, scheme, change):
    """Over the quick design's points and the undamped third-mode points: no point falls
    back to the whole loop (a lost speed-up would show here), and what is fixed is the
    filters' poles, also when tau_w or tau_v differ from each other."""
    from flexarm.design import acting_part, robust_matrices, unmodelled_matrices

    prm = case_params(scheme, **change)
    mats, _ = robust_matrices(arm, prm, quick=True)
    more, _ = unmodelled_matrices(arm, prm, (prm.k_e_nominal,), (0, 1, 5))
    poles = np.exp(-prm.T_s / np.array([prm.tau_w, prm.tau_v]))
    for L in mats + more:
        P = acting_part(L, DESIGNED_GAINS[scheme])
        assert P.fixed.size > 0
        assert np.abs(P.fixed[:, None] - poles[None, :]).min(axis=1).max() < 1e-8


def test_acting_part_keeps_the_loop_when_a_reduction_is_wrong(mats, monkeypatch):
    """A reduction that drops a part the gains do act on (here: rank decisions far too
    coarse) changes the eigenvalues, and acting_part then returns the whole loop."""
    from flexarm.design import optimize

    L = mats[1][0]
    monkeypatch.setattr(optimize, "_REDUCE_TOL", 0.3)
    assert optimize._reachable(L.A0, L.B_u).shape[1] < L.A0.shape[0] - 6   # too coarse
    P = optimize.acting_part(L)
    assert P.fixed.size == 0
    for x, y in zip(P[:3], L[:3]):
        assert x is y


def test_quick_design_threads_change_nothing():
    """The quick design's objective on one thread or on two gives the same gains, bit
    for bit (fixed groups; the threads only share them)."""
    from flexarm import ArmParams, FlexibleArm
    from flexarm.design import quick_design
    from flexarm.design.optimize import QUICK

    arm = FlexibleArm(ArmParams())
    prm = case_params(1, k_P=60.0)
    quick = QUICK._replace(betas=(1000.0, 3000.0), iterations=8)   # short: the same path
    one = quick_design(arm, prm, settings=quick, threads=1)
    two = quick_design(arm, prm, settings=quick, threads=2)
    for a, b in zip(one, two):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("scheme", [1, 2])
def test_auto_uses_the_presets_at_their_point_only(arm, scheme):
    """fast_gains = "auto" (the controller FMU's default): the presets, bit for bit and
    with the case's own params (so the stored self-checks apply), at the preset point
    and for changes the presets do not depend on; a design for a changed slow gain,
    T_s, task, k_e_nominal or arm."""
    from dataclasses import replace

    from flexarm import ArmParams
    from flexarm.gains import controller_for, off_preset_point, resolved
    from flexarm.trajectory import Trajectory

    auto = case_params(scheme, fast_gains="auto")
    ctrl = controller_for(arm, auto)
    assert ctrl.params == case_params(scheme)
    for K, P in zip((ctrl.K1, ctrl.K2), DESIGNED_GAINS[scheme]):
        np.testing.assert_array_equal(K, np.array(P))
    for same in (dict(tau_max=(10.0, 10.0)), dict(u_f_share=0.5), dict(q_z=3.0)):
        assert resolved(arm, replace(auto, **same)).fast_gains == "designed", same
    assert resolved(arm, replace(auto, k_P=50.0, fast_control=False)).fast_gains == "designed"
    for other in (dict(k_P=50.0), dict(T_s=0.01), dict(k_e_nominal=100.0),
                  dict(trajectory=replace(Trajectory(), p_goal=(0.55, -0.415)))):
        assert resolved(arm, replace(auto, **other)).fast_gains == "quick", other
        assert off_preset_point(ArmParams(), replace(auto, **other)) == [next(iter(other))]
    heavy = replace(ArmParams(), m_p=0.3)
    assert off_preset_point(heavy, auto) == ["arm"]
    from flexarm import FlexibleArm
    assert resolved(FlexibleArm(heavy), auto).fast_gains == "quick"
    assert resolved(arm, replace(auto, fast_gains="designed", k_P=50.0)).fast_gains \
        == "designed"                                    # explicit presets stay presets


def test_design_cache_designs_once_and_redoes_a_bad_entry(arm, tmp_path, monkeypatch):
    """A second request for the same design reads the cache; a corrupt entry is ignored,
    designed again and replaced; the key is the content (not fast_gains), and another
    parameter is another entry."""
    from dataclasses import replace

    import flexarm.gains
    from flexarm.design import cache
    from flexarm.design.optimize import QUICK

    calls = []

    def fake(arm_, prm_, progress=None):
        calls.append(prm_.k_P)
        return (np.full((2, 4), prm_.k_P), np.full((2, 4), -1.0), np.array([0.99, 0.98]))

    monkeypatch.setattr(flexarm.gains, "quick_design", fake)
    prm = case_params(1, k_P=50.0, fast_gains="auto")
    log = []
    K1, _ = flexarm.gains.fast_gains(arm, prm, tmp_path, log.append)
    K1b, _ = flexarm.gains.fast_gains(arm, replace(prm, fast_gains="quick"), tmp_path,
                                      log.append)
    assert calls == [50.0] and np.array_equal(K1, K1b) and "design cache" in log[-1]
    key = cache.design_key(arm.params, prm, QUICK)
    assert key == cache.design_key(arm.params, replace(prm, fast_gains="quick"), QUICK)
    assert key != cache.design_key(arm.params, replace(prm, k_P=51.0), QUICK)
    assert key != cache.design_key(arm.params, prm, QUICK._replace(iterations=61))
    entry = tmp_path / f"{key}.json"
    for bad in ('{"key": "' + key + '", "K1": [[1, 2]]', '{"key": "' + key
                + '", "K1": [[1,2,3,4],[1,2,3,4]], "K2": [[0,0,0,0],[0,0,0,0]], "rho": []}',
                "\x00garbage"):
        entry.write_text(bad)
        assert cache.load(tmp_path, key, 4) is None
        flexarm.gains.fast_gains(arm, prm, tmp_path)
        assert cache.load(tmp_path, key, 4) is not None
    assert calls == [50.0] * 4
    flexarm.gains.fast_gains(arm, replace(prm, k_P=60.0), tmp_path)
    assert calls[-1] == 60.0 and len(list(tmp_path.glob("*.json"))) == 2
    assert not list(tmp_path.glob(".*.tmp"))                  # no temporary file left


def test_self_checks_are_computed_once_per_content(arm, tmp_path, monkeypatch):
    """checks_for keeps rho_goal, rho_slow, rho_robust and robust_task on disk: a second controller
    with the same content reads them (the same values, nothing computed); other gains or
    another parameter are another entry; a corrupt entry is computed again; a preset
    point uses its stored values and writes nothing."""
    from dataclasses import replace

    import flexarm.design.checks as checks
    from flexarm.design import cache
    from flexarm.gains import controller_for

    prm = case_params(1, k_P=120.0, fast_gains="designed")
    ctrl = controller_for(arm, prm)
    first, rho_r, task = checks.checks_for(ctrl, tmp_path)
    direct = checks.self_checks(ctrl), checks.robust_radius(ctrl), checks.robust_task(ctrl)
    for a, b in zip(first, direct[0]):
        np.testing.assert_array_equal(a, b)
    assert (rho_r, task) == direct[1:] and len(list(tmp_path.glob("*.json"))) == 1

    calls = []
    real_self, real_robust, real_task = checks.self_checks, checks.robust_radius, \
        checks.robust_task
    monkeypatch.setattr(checks, "self_checks", lambda *a: calls.append("s") or real_self(*a))
    monkeypatch.setattr(checks, "robust_radius",
                        lambda *a: calls.append("r") or real_robust(*a))
    monkeypatch.setattr(checks, "robust_task", lambda *a: calls.append("t") or real_task(*a))
    again, rho_again, task_again = checks.checks_for(controller_for(arm, prm), tmp_path)
    assert calls == [] and rho_again == rho_r and task_again == task
    for a, b in zip(again, first):
        np.testing.assert_array_equal(a, b)
    key = cache.checks_key(arm.params, ctrl.params, ctrl.K1, ctrl.K2, 1e-3)
    assert key != cache.checks_key(arm.params, ctrl.params, ctrl.K1 * 1.01, ctrl.K2, 1e-3)
    assert key != cache.checks_key(arm.params, replace(ctrl.params, k_D=5.0), ctrl.K1,
                                   ctrl.K2, 1e-3)
    (tmp_path / f"{key}.json").write_text('{"key": "' + key + '", "rho_goal": [1, 2]}')
    checks.checks_for(controller_for(arm, prm), tmp_path)
    assert calls == ["s", "r", "t"] and cache.load_checks(tmp_path, key) is not None
    checks.checks_for(controller_for(arm, case_params(1)), tmp_path)   # the preset point
    assert len(list(tmp_path.glob("*.json"))) == 1 and not list(tmp_path.glob(".*.tmp"))


def test_design_cache_is_safe_under_concurrent_workers(tmp_path):
    """Writers replacing one entry while readers read it: every read is the whole entry
    (os.replace of a temporary file), never part of one."""
    import subprocess
    import sys

    from flexarm.design import cache

    key = "ab" * 32
    code = ("import sys, numpy as np\nfrom flexarm.design import cache\n"
            "for i in range(200):\n"
            "    cache.store(sys.argv[1], sys.argv[2], np.full((2, 4), float(i % 7)), "
            "np.zeros((2, 4)), np.full(50, 0.99))\n")
    writers = [subprocess.Popen([sys.executable, "-c", code, str(tmp_path), key])
               for _ in range(2)]
    seen = 0
    while any(w.poll() is None for w in writers):
        got = cache.load(tmp_path, key, 4)
        if got is not None:
            seen += 1
            assert np.all(got[0] == got[0][0, 0]) and got[2].size == 50
    assert all(w.wait() == 0 for w in writers)
    assert cache.load(tmp_path, key, 4) is not None and seen > 0
    assert not list(tmp_path.glob(".*.tmp"))


@pytest.mark.integration
def test_controller_fmu_designs_itself_without_the_cli(fmu_dir, design_cache):
    """Our master without the CLI (what fmpy or any host does): the controller FMU's
    default (fast_gains = 5) designs K1, K2 when the host sets k_P = 50 (it diverged
    with the presets at 5.2 s), logging each stage, and the 10-s run settles; a second
    instance with the same parameters reads the design from the cache; default
    parameters keep the presets bit for bit and design nothing."""
    from flexarm.closedloop import equilibrium_eqn25, steady_state
    from flexarm.params import ContactParams
    from orchestrator.master import CoSimulation

    names = [f"K{k}[{i},{j}]" for k in (1, 2) for i in (1, 2) for j in (1, 2, 3, 4)]
    presets = [v for K in DESIGNED_GAINS[1] for row in K for v in row]
    plant, ctrl = str(fmu_dir / "FlexArmPlant.fmu"), str(fmu_dir / "CompositeController.fmu")
    for n, params in enumerate(({"k_P": 50.0}, {"k_P": 50.0}, {})):
        with CoSimulation(plant, ctrl, {}, params) as sim:
            K = sim.controller.get(names)
            res = sim.run(10.0 if n == 0 else 0.1)
        text = "\n".join(res.log)
        assert res.error is None, text
        if n == 0:
            assert "designing K1, K2: quick design (holding the undamped modes)" in text, text
            f, p = res.vector("plant.f", 2), res.vector("plant.p", 2)
            eq = equilibrium_eqn25(ContactParams(), (0.55, -0.35), (5.0, 0.0))
            assert steady_state(res.time, f, p, *eq).settled
            designed = K
        elif n == 1:
            assert "fast gains from the design cache" in text, text
            assert K == designed
        else:
            assert "designing" not in text and [K[k] for k in names] == presets
    assert [designed[k] for k in names] != presets and \
        list((design_cache / "designs").glob("*.json"))        # designs/ in $FLEXARM_CACHE


def test_design_threads_from_the_environment(monkeypatch):
    """$FLEXARM_DESIGN_THREADS sets the design's threads; a value that is not 1-64 is a
    ValueError naming the variable, before anything is designed."""
    from flexarm import ArmParams, FlexibleArm
    from flexarm.design import design_threads, quick_design

    monkeypatch.setenv("FLEXARM_DESIGN_THREADS", "1")
    assert design_threads() == 1
    monkeypatch.setenv("FLEXARM_DESIGN_THREADS", "3")
    assert design_threads() == 3
    for bad in ("0", "-2", "two", "100"):
        monkeypatch.setenv("FLEXARM_DESIGN_THREADS", bad)
        with pytest.raises(ValueError, match="FLEXARM_DESIGN_THREADS"):
            quick_design(FlexibleArm(ArmParams()), case_params(1, k_P=60.0))
    monkeypatch.delenv("FLEXARM_DESIGN_THREADS")
    assert 1 <= design_threads() <= 4


def test_cpu_quota_of_a_container(tmp_path, monkeypatch):
    """cpu_quota reads a container's CPU limit (cgroup v2 cpu.max, v1 cfs quota over
    period; none: None), and design_threads stays within it."""
    from flexarm.design import optimize

    def root(files):
        d = tmp_path / str(len(list(tmp_path.iterdir())))
        for name, text in files.items():
            (d / name).parent.mkdir(parents=True, exist_ok=True)
            (d / name).write_text(text)
        return str(d)

    assert optimize.cpu_quota(root({"cpu.max": "max 100000\n"})) is None
    assert optimize.cpu_quota(root({"cpu.max": "150000 100000\n"})) == 1.5
    assert optimize.cpu_quota(root({"cpu/cpu.cfs_quota_us": "-1\n",
                                    "cpu/cpu.cfs_period_us": "100000\n"})) is None
    assert optimize.cpu_quota(root({"cpu/cpu.cfs_quota_us": "50000\n",
                                    "cpu/cpu.cfs_period_us": "100000\n"})) == 0.5
    assert optimize.cpu_quota(root({})) is None
    monkeypatch.delenv("FLEXARM_DESIGN_THREADS", raising=False)
    monkeypatch.setattr(optimize, "cpu_quota", lambda: 0.5)
    assert optimize.design_threads() == 1
    monkeypatch.setattr(optimize, "cpu_quota", lambda: 1.5)
    assert optimize.design_threads() <= 2
