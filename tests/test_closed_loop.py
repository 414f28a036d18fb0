"""The paper's case studies in-process (controller at 5 ms, plant RK4 at 1 ms), 10 s.

Physics checked against section 6 and eqns 25-26.  Measured figures are printed
(pytest -s) and quoted in the README.
"""
from dataclasses import replace

import numpy as np
import pytest

from flexarm import PAPER_DELTA0, PAPER_THETA0
from flexarm.cases import case_params
from flexarm.closedloop import SampledLoop, above, simulate_closed_loop
from flexarm.control import CompositeController

P_EQ = np.array([0.65, -0.35])        # eqn 25: (I - n n^T) p_d + n n^T (f_d / k_e + p_o)


def _at(r, t):
    return int(np.searchsorted(r.t, t - 1e-9))


@pytest.fixture(scope="module")
def runs(plant):
    out = {}
    for case in (1, 2):
        ctrl = CompositeController(plant.arm, case_params(case))
        out[case] = simulate_closed_loop(plant, ctrl, 10.0)
    return out


def test_case1_regulation(runs):
    r = runs[1]
    assert r.error is None
    k7 = _at(r, 7.0)
    f_err = np.abs(r.f[k7:, 0] - 5.0).max() / 5.0
    p_err = np.abs(r.p[k7:] - P_EQ).max()
    ufn = np.linalg.norm(r.u_f, axis=1)
    uf6 = ufn[_at(r, 6.0):].max() / ufn.max()
    print(f"case 1 from 7 s: force error {f_err:.2e} (relative), tip error {p_err:.2e} m; "
          f"max |u_f| after 6 s = {uf6:.2e} of its peak {ufn.max():.3f} N m")
    # measured with the presets designed over the model error (k_D = 8); the previous
    # ones (k_D = 6) settled faster on the nominal plant: 1.8e-5, 1.8e-6 m, 0.64 %
    assert f_err < 2e-4                                   # measured 6.9e-5
    assert p_err < 2e-5                                   # 6.9e-6 m
    assert uf6 < 0.03                                     # 1.27 % (from rest, no transient)
    # deflections settle: rates die out (by about 8 times a second from 8 s on),
    # deflections reach their static values
    n = 6
    assert np.abs(r.x[-1, n + 2:]).max() < 1e-6                  # 2.4e-7 (k_D = 6: 8.0e-9)
    assert np.abs(r.x[-1, 2:n] - r.x[-41, 2:n]).max() < 2e-7     # 4.3e-8 m over 0.2 s


@pytest.mark.parametrize("case", [1, 2])
def test_force_along_a_tilted_planes_normal(plant, case):
    """A plane tilted by 0.15 rad (n = (cos, sin), through (0.55, -0.45)) and f_goal =
    5 N along n: from 7 s the force is f_d (both components, f_2 = 0.75 N), and the tip
    rests at eqn 25's equilibrium of that plane (measured 4.0e-4 N and 8.2e-6 m in case
    1, 5.8e-6 N and 1.3e-7 m in case 2; the previous presets, k_D = 6 and k_V = 5,
    4.5e-5 N and 9.2e-7 m, 3.2e-6 N and 7.5e-8 m).  The parallel law needs no knowledge of the
    plane: a controller that regulated only f[1], or the tip along x, would miss."""
    from flexarm import ContactParams, Plant
    from flexarm.closedloop import equilibrium_eqn25

    a = 0.15
    n = np.array([np.cos(a), np.sin(a)])
    tilted = Plant(plant.arm, ContactParams(n=tuple(n), p_o=(0.55, -0.45)))
    prm = case_params(case)
    prm = replace(prm, trajectory=replace(prm.trajectory, f_goal=tuple(5.0 * n)))
    r = simulate_closed_loop(tilted, CompositeController(plant.arm, prm), 10.0)
    assert r.error is None
    p_inf, f_inf = equilibrium_eqn25(tilted.contact, prm.trajectory.p_goal, prm.trajectory.f_goal)
    np.testing.assert_allclose(f_inf, 5.0 * n, rtol=1e-12)
    k7 = _at(r, 7.0)
    f_err, p_err = np.abs(r.f[k7:] - f_inf).max(), np.abs(r.p[k7:] - p_inf).max()
    print(f"case {case} on the tilted plane from 7 s: force error {f_err:.2e} N, "
          f"tip error {p_err:.2e} m")
    assert f_err < (1e-3 if case == 1 else 3e-5)
    assert p_err < (2e-5 if case == 1 else 5e-7)


def test_case2_tracking_reaches_force_sooner_and_tracks_better(runs):
    r1, r2 = runs[1], runs[2]
    assert r2.error is None
    f_err = np.abs(r2.f[_at(r2, 3.5):, 0] - 5.0).max() / 5.0
    p_err = np.abs(r2.p[_at(r2, 7.0):] - P_EQ).max()
    y1 = np.abs(r1.p[:_at(r1, 5.0) + 1, 1] - r1.p_d[:_at(r1, 5.0) + 1, 1]).max()
    y2 = np.abs(r2.p[:_at(r2, 5.0) + 1, 1] - r2.p_d[:_at(r2, 5.0) + 1, 1]).max()
    e1 = abs(r1.p[_at(r1, 5.0), 1] - P_EQ[1])
    e2 = abs(r2.p[_at(r2, 5.0), 1] - P_EQ[1])
    print(f"case 2: force error from 3.5 s {f_err:.2e}; tip error from 7 s {p_err:.2e} m; "
          f"max y tracking error during the motion: case 1 {y1 * 1e3:.2f} mm, case 2 "
          f"{y2 * 1e3:.2f} mm; y error at 5 s: case 1 {e1 * 1e3:.3f} mm, case 2 {e2 * 1e3:.3f} mm")
    assert f_err < 5e-4                                   # 6.8e-5
    assert p_err < 5e-7                                   # 8.7e-8 m
    # the paper's claim (Figs 11-12) is about the motion: 1.0 mm against 5.3 mm.  At 5 s,
    # the end of the motion, scheme 1's stiffer preset (k_P = 300) is nearer its goal
    # (0.011 mm against 0.040 mm; with k_P = 150 it was the other way round)
    assert y2 < y1 / 2
    assert e1 < 1e-3 and e2 < 1e-3


@pytest.mark.parametrize("case", [1, 2])
def test_final_equilibrium_spectral_radius(plant, case):
    ctrl = CompositeController(plant.arm, case_params(case))
    L = SampledLoop(plant, ctrl)
    rho = np.abs(L.eigenvalues(L.case_fixed_point(P_EQ, (5.0, 0.0)))).max()
    print(f"case {case}: spectral radius of the sampled loop at the final equilibrium "
          f"{rho:.4f}")
    assert rho < 1.0


@pytest.mark.parametrize("case", [1, 2])
def test_without_fast_control_the_loop_is_unstable(plant, case):
    """Section 6, last remark: the slow laws alone are unstable."""
    prm = replace(case_params(case), fast_control=False)
    ctrl = CompositeController(plant.arm, prm)
    L = SampledLoop(plant, ctrl)
    rho = np.abs(L.eigenvalues(L.case_fixed_point(P_EQ, (5.0, 0.0)))).max()
    r = simulate_closed_loop(plant, ctrl, 10.0)
    print(f"case {case} without u_f: spectral radius {rho:.4f}; run: {r.error or 'finished'}")
    assert rho > 1.0
    assert r.error is not None or np.abs(r.f[-200:, 0] - 5.0).max() > 0.5


@pytest.fixture(scope="module")
def paper_state_runs(plant):
    """Each case for 10 s from the paper's printed theta(0), delta(0)."""
    x0 = np.r_[PAPER_THETA0, PAPER_DELTA0, np.zeros(plant.arm.n_q)]
    return {case: simulate_closed_loop(plant, CompositeController(plant.arm, case_params(case)),
                                       10.0, x0=x0) for case in (1, 2)}


@pytest.mark.parametrize("case", [1, 2])
def test_from_papers_printed_state(paper_state_runs, case):
    """The paper's theta(0), delta(0) are not an equilibrium of this model (the tip is
    6 mm off the plane): the loop recovers from that initial transient."""
    r = paper_state_runs[case]
    assert r.error is None
    ufn = np.linalg.norm(r.u_f, axis=1)
    uf1 = ufn[_at(r, 1.0):].max() / ufn.max()
    print(f"case {case} from the paper's state: |u_f| peak {ufn.max():.3f} N m at "
          f"t = {r.t[ufn.argmax()]:.3f} s; after 1 s at most {uf1:.1%} of it")
    # measured 3.4e-4 N, 6.8e-6 m (case 1); 4.0e-6 N, 1.2e-7 m (case 2)
    assert np.abs(r.f[_at(r, 7.0):, 0] - 5.0).max() < (5e-4 if case == 1 else 1e-5)
    assert np.abs(r.p[_at(r, 7.0):] - P_EQ).max() < (1e-5 if case == 1 else 5e-7)


@pytest.mark.parametrize("case", [1, 2])
def test_fast_torque_dies_out_from_papers_state(paper_state_runs, case):
    """Paper, Figs 10 and 18: u_f dies out much faster than u.  From the paper's printed
    state (an initial transient, as in the paper) |u_f| stays below 1 % of its peak
    from 6 s on in both cases (measured 0.09 % and 0.07 %).  The 1-s mark, 10 %, neither
    case reaches with the presets designed over the model error: case 2 16.6 % (the
    previous presets, k_V = 5 with gains designed for the nominal arm only, 5.6 %; its
    gains now carry more of the links' vibration, next test), case 1 26.6 % (previous
    24.6 %): after 1 s its u_f is mostly the mirror image of the slow law's reaction to
    the links' vibration (next test), which u_f must cancel and can drop only as fast
    as the vibration decays; designs that damp it faster on the nominal plane reach
    10.4 % at the cost of robustness (benchmarks/u_f_content.py, docs/controller.md)."""
    r = paper_state_runs[case]
    ufn = np.linalg.norm(r.u_f, axis=1)
    uf1, uf6 = (ufn[_at(r, t):].max() / ufn.max() for t in (1.0, 6.0))
    print(f"case {case}: after 1 s |u_f| <= {uf1:.1%} of its peak, after 6 s {uf6:.2%}")
    assert uf6 < 0.01
    assert uf1 < (0.35 if case == 1 else 0.25)


def test_scheme1_fast_torque_mirrors_the_slow_laws_vibration(paper_state_runs):
    """Why case 1 misses the 1-s mark (docs/controller.md, benchmarks/u_f_content.py).
    From 1 s on, above 1 Hz: in case 1 eqn 20 reacts to the links' vibration (it
    measures the vibrating tip and hub rates) and u_f cancels that reaction, so u_s and
    u_f each carry it and their sum is several times smaller (measured 0.942, 0.883,
    0.217 N m); in case 2 u_f carries a fifth of it (0.234, 0.051, 0.252; the previous
    presets a tenth, 0.325, 0.034, 0.298)."""
    peaks = {}
    for case, r in paper_state_runs.items():
        k1 = _at(r, 1.0)
        hp = lambda u: np.linalg.norm(above(u, r.t[1] - r.t[0])[k1:], axis=1).max()
        peaks[case] = hp(r.u_s), hp(r.u_f), hp(r.u_s + r.u_f)
        print(f"case {case} above 1 Hz from 1 s on: u_s {peaks[case][0]:.3f}, u_f "
              f"{peaks[case][1]:.3f}, u_s + u_f {peaks[case][2]:.3f} N m")
    us, uf, both = peaks[1]
    assert uf > 0.5 * us and both < 0.3 * min(us, uf)
    us, uf, both = peaks[2]
    assert uf < 0.25 * us and both > 0.7 * us


@pytest.mark.parametrize("case", [1, 2])
@pytest.mark.parametrize("delay", [1, 5])
def test_delayed_torque_is_tolerated(plant, case, delay):
    """A master that steps the FMUs in parallel and exchanges values afterwards (OSP
    libcosim) hands each new torque to the plant one base step (1 ms) or, with the
    controller stepped at 5 ms, one whole sample late; the designed gains keep the loop
    stable with either."""
    ctrl = CompositeController(plant.arm, case_params(case))
    r = simulate_closed_loop(plant, ctrl, 10.0, delay=delay)
    assert r.error is None
    # measured, 1 and 5 steps late: 9.0e-5 and 9.1e-5 N, 1.8e-6 m (case 1); 1.8e-6 N,
    # 8.4e-8 and 7.3e-8 m (case 2)
    assert np.abs(r.f[_at(r, 7.0):, 0] - 5.0).max() < (5e-4 if case == 1 else 1e-5)
    assert np.abs(r.p[_at(r, 7.0):] - P_EQ).max() < (1e-5 if case == 1 else 5e-7)


def _zero_first_sample(plant, prm, t_end=10.0):
    """A master that starts every connector at 0 (fmpy's simulate_ssp): the first sample
    sees theta = delta = f = 0, later ones the plant one 1 ms step late.  Returns (tau of
    the first sample, final tip p, final f); p is None if the run stopped early."""
    zero, m = np.zeros(2), plant.arm.n_delta
    r = simulate_closed_loop(plant, CompositeController(plant.arm, prm), t_end, delay=1,
                             first_inputs=(zero, zero, np.zeros(m), np.zeros(m), zero))
    return r.tau[0], (None if r.error else r.p[-1]), r.f[-1]


@pytest.mark.parametrize("tau_max", [(20.0, 20.0), (20.0, 10.0), (10.0, 10.0)])
def test_recovers_from_a_zero_first_sample(plant, tau_max):
    """Case 1 from a master's zero first sample (about -270 N m asked, clipped for 5 ms:
    joint 2 leaves at -3.4 rad/s) settles at eqn 25's equilibrium.  (With scheme 1's
    previous slow gains, whose slow system was unstable on stiff planes, it needed the
    fast action bounded to a quarter of the actuator limit, u_f_share = 0.25: unbounded,
    u_f overturned the saturated slow law.  The preset is now 1, tau only clipped.)"""
    tau0, p, f = _zero_first_sample(plant, case_params(1, tau_max=tau_max))
    np.testing.assert_array_equal(tau0, -np.array(tau_max))
    assert p is not None
    np.testing.assert_allclose(p, [0.65, -0.35], atol=5e-8)     # 5.2e-9 m at most
    assert abs(f[0] - 5.0) < 2.5e-7                              # 2.5e-8 N at most


