"""A sample of the operating envelope (benchmarks/envelope.py has the whole grid):
10-s runs in-process, each settling as the envelope counts it: over the last second
|f - f_d| < 1 % of f_d and the tip within 1 mm of eqn 25."""
from dataclasses import replace

import numpy as np
import pytest

from flexarm import ArmParams, FlexibleArm, LinkParams
from flexarm.cases import case_params
from flexarm.closedloop import simulate_closed_loop
from flexarm.control import CompositeController
from flexarm.gains import controller_for
from flexarm.params import ContactParams
from flexarm.plant import Plant


def settles(plant_arm, ctrl_arm, case, k_e):
    plant = Plant(plant_arm, ContactParams(k_e=k_e))
    r = simulate_closed_loop(plant, CompositeController(ctrl_arm, case_params(case)), 10.0)
    assert r.error is None, r.error
    s = r.steady_state(plant.contact)            # eqn 25: p_inf = (0.55 + 5 / k_e, -0.35)
    print(f"case {case}, k_e = {k_e}: force error {s.force_error:.2e} N, tip error "
          f"{s.position_error:.2e} m")
    return s.settled


@pytest.mark.parametrize("case", [1, 2])
@pytest.mark.parametrize("k_e", [30.0, 200.0, 500.0])
def test_environment_the_controller_is_not_told(arm, case, k_e):
    """The plant's k_e from 30 to 500 N/m; the controller keeps its presets (it assumes
    k_e_nominal = 50 and needs no model of the environment)."""
    assert settles(arm, arm, case, k_e)


@pytest.mark.parametrize("case", [1, 2])
def test_ten_percent_stiffer_links_than_the_controller_knows(arm, case):
    """EI 11 N m^2 in the plant, 10 in the controller: with the washout (tau_w) u_f
    vanishes at rest, so the mismatch leaves no tip bias."""
    stiff = FlexibleArm(replace(ArmParams(), link1=LinkParams(EI=11.0),
                                link2=LinkParams(EI=11.0)))
    assert settles(stiff, arm, case, 50.0)


def test_the_washout_removes_the_mismatch_bias(arm):
    """The same mismatch (scheme 2) with tau_w = 0, eqn 19 as printed and the same
    gains: the standing u_f moves the tip along the plane, where the slow law has no
    integral action (measured 1.0 mm; with the washout 4.5e-11 m)."""
    stiff = FlexibleArm(replace(ArmParams(), link1=LinkParams(EI=11.0),
                                link2=LinkParams(EI=11.0)))
    plant = Plant(stiff, ContactParams(k_e=50.0))
    err = {}
    for tau_w in (0.0, 0.1):
        r = simulate_closed_loop(plant, CompositeController(arm, case_params(2, tau_w=tau_w)),
                                 10.0)
        assert r.error is None
        err[tau_w] = np.abs(r.p[-1] - [0.65, -0.35]).max()
    print(f"tip error without washout {err[0.0]:.2e} m, with {err[0.1]:.2e} m")
    assert err[0.0] > 1e-4 and err[0.1] < 1e-3 * err[0.0]


@pytest.mark.integration
def test_the_loop_stops_where_the_plant_fmu_stops(arm):
    """Case 1 with tau_max = (20, 10) N m after both torques held at +tau_max for 20 ms
    (one of the large disturbances of benchmarks/kick_recovery.py, the torque one plant
    step late): link 1 passes 0.3 of its length at 0.31 s, and the in-process loop stops
    there, with the plant FMU's guard (Plant.invalid_state).  Without the guard it runs
    on, on a model outside its validity (0.55 m).  (With the presets before k_D = 8 the
    same pulse at (20, 20) N m was lost too; now it is recovered.)"""
    plant = Plant(arm, ContactParams(k_e=50.0))
    prm = case_params(1, tau_max=(20.0, 10.0))
    kick = dict(delay=1, tau_pulse=(np.multiply((1, 1), prm.tau_max), 4))
    r = simulate_closed_loop(plant, CompositeController(arm, prm), 10.0, **kick)
    assert r.error is not None and "link 1 is deflected" in r.error
    assert 0.25 < r.t[-1] < 0.4
    assert np.abs([plant.tip_deflections(x) for x in r.x]).max() <= 0.15   # up to the stop
    r = simulate_closed_loop(plant, CompositeController(arm, prm), 2.0, guard=False, **kick)
    assert r.error is None
    assert np.abs([plant.tip_deflections(x) for x in r.x]).max() > 0.15


@pytest.mark.integration
@pytest.mark.parametrize("case, slow, lost", [(2, {}, False), (1, {"k_D": 6.0}, False),
                                              (1, {}, True)])
def test_soft_links_on_a_stiff_plane(case, slow, lost):
    """EI = 5 N m^2 (told, quick design) on k_e = 500: the force ramp's transient
    deflects link 1 to the model's bound (0.3 L = 0.15 m).  Case 2 settles; case 1 with
    the previous k_D = 6 peaks at 0.148 m and settles, with the preset k_D = 8 it passes
    0.3 L at 0.785 s and the run stops there (the envelope's one case-1 row lost:
    docs/robustness.md).  (With the slow gains before those it passed 0.3 L at 0.815 s.)"""
    soft = FlexibleArm(replace(ArmParams(), link1=LinkParams(EI=5.0), link2=LinkParams(EI=5.0)))
    plant = Plant(soft, ContactParams(k_e=500.0))
    r = simulate_closed_loop(plant, controller_for(soft, case_params(case, fast_gains="quick",
                                                                     **slow)), 10.0)
    peak = np.abs([plant.tip_deflections(x) for x in r.x]).max()
    if lost:
        assert r.error is not None and "link 1 is deflected" in r.error
        assert 0.7 < r.t[-1] < 0.9 and 0.14 < peak <= 0.15
    else:
        assert r.error is None and r.steady_state(plant.contact).settled
        assert peak > 0.12


@pytest.mark.integration
@pytest.mark.parametrize("case", [1, 2])
@pytest.mark.parametrize("k_e", [20.0, 50.0])
def test_unmodelled_undamped_third_modes(arm, case, k_e):
    """Spillover: the plant with 3 undamped modes per link, the controller designed on
    2 (it measures the first two of each link; the tip and the force come from all
    three).  With the torque at once both cases settle (the linearization at the goal
    on k_e = 50: 0.9984 and 0.9996, docs/envelope/envelope.md)."""
    arm3 = FlexibleArm(replace(ArmParams(), link1=LinkParams(n_modes=3),
                               link2=LinkParams(n_modes=3)))
    assert settles(arm3, arm, case, k_e)
