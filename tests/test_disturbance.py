"""An external force at the tip, f_ext (issue 21, item 5): the plant's input on both
kernel backends and both FMU paths, the disturbance the master and the in-process loop
apply (the same bits), the CLI option, and the settled arm's recovery from a pulse in
both schemes."""
import ctypes
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from flexarm import ArmParams, ContactParams, FlexibleArm, LinkParams, Plant, _ckernel
from flexarm.cases import case_params
from flexarm.closedloop import (TipForce, equilibrium_eqn25, recovery, settled,
                                simulate_closed_loop, tip_force_schedule)
from flexarm.control import CompositeController
from conftest import random_states

needs_kernel = pytest.mark.skipif(_ckernel.load_kernel() is None,
                                  reason="no C compiler: numpy path only")
X0 = np.r_[-1.4, 1.45, -0.09, 0.002, -0.008, 0.0, 0.5, -0.3, 0.1, 0.0, 0.0, 0.0]


def _numpy(plant):
    return Plant(FlexibleArm(plant.arm.params, use_kernel=False), plant.contact,
                 use_kernel=False)


# ------------------------------------------------------------------ the plant's input
def test_f_ext_enters_as_J_transpose(plant):
    """B (ddq(f_ext) - ddq(0)) = J^T f_ext: the generalized force of a tip force, on every
    coordinate (joints and modes), as the contact force enters eqn 5."""
    ref = _numpy(plant)
    n = plant.arm.n_q
    f_ext = np.array([1.5, -4.0])
    for q, dq in random_states(plant.arm, 10, seed=3):
        x = np.r_[q, dq]
        d = ref.derivative(x, [0.3, -0.2], f_ext) - ref.derivative(x, [0.3, -0.2])
        t = plant.arm.terms_reference(q, dq)
        np.testing.assert_allclose(t.B @ d[n:], t.J.T @ f_ext, rtol=1e-9, atol=1e-10)
        assert np.all(d[:n] == 0.0)


@needs_kernel
@pytest.mark.parametrize("arm_params, contact", [
    (ArmParams(), ContactParams()),
    (ArmParams(link1=LinkParams(n_modes=3, damping=0.2), link2=LinkParams(n_modes=1),
               J_h2_rotor=0.3, g0=3.0), ContactParams(k_e=300.0, n=(0.6, 0.8), p_o=(0.2, -0.1))),
])
def test_kernel_derivative_with_f_ext_matches_reference(arm_params, contact):
    plant = Plant(FlexibleArm(arm_params), contact)
    ref = _numpy(plant)
    rng = np.random.default_rng(8)
    for q, dq in random_states(plant.arm, 30, seed=4):
        x = np.r_[q, dq]
        u = rng.uniform(-5, 5, 4)                      # [tau, f_ext]
        dx = np.empty_like(x)
        assert plant._lib.flexarm_derivative(ctypes.byref(plant._struct), x.ctypes.data,
                                             u.ctypes.data, dx.ctypes.data) == 0
        want = ref.derivative(x, u[:2], u[2:])
        np.testing.assert_allclose(dx, want, rtol=1e-11, atol=1e-11 * np.abs(want).max())


@pytest.mark.parametrize("backend", ["c", "numpy"])
def test_zero_f_ext_is_bit_identical_and_a_force_moves_the_arm(plant, backend):
    p = plant if backend == "c" else _numpy(plant)
    if backend == "c" and p.backend != "c":
        pytest.skip("no C compiler")
    a, b, c = X0.copy(), X0.copy(), X0.copy()
    assert p.step(a, [2.7, 1.7], 1e-3, 50) == 0
    assert p.step(b, [2.7, 1.7], 1e-3, 50, f_ext=[0.0, 0.0]) == 0
    assert p.step(c, [2.7, 1.7], 1e-3, 50, f_ext=[0.0, -5.0]) == 0
    assert np.array_equal(a, b)
    assert np.abs(c - a).max() > 1e-3


@needs_kernel
def test_both_backends_agree_with_f_ext(plant):
    xc = plant.advance(X0, [2.7, 1.7], 1e-3, 200, f_ext=[3.0, -2.0])
    xp = _numpy(plant).advance(X0, [2.7, 1.7], 1e-3, 200, f_ext=[3.0, -2.0])
    np.testing.assert_allclose(xc, xp, rtol=1e-9, atol=1e-11)


@needs_kernel
def test_native_stepper_takes_u_tau_f_ext(plant):
    """The native stepper's u = [tau, f_ext] is Plant.step's tau and f_ext, bit for bit."""
    fn, model = plant.native_stepper()
    proto = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p,
                             ctypes.c_double, ctypes.c_int)(fn)
    u = np.array([2.7, 1.7, -1.0, 4.0])
    a, b = X0.copy(), X0.copy()
    assert proto(model, a.ctypes.data, u.ctypes.data, 1e-3, 9) == 0
    assert plant.step(b, u[:2], 1e-3, 9, f_ext=u[2:]) == 0
    assert np.array_equal(a, b)


# ------------------------------------------------------------------ the disturbance
def test_tip_force_parse_and_spec():
    d = TipForce.parse("pulse:t=6,dt=0.05,fx=0,fy=-5")
    assert (d.kind, d.t, d.dt, d.f) == ("pulse", 6.0, 0.05, (0.0, -5.0))
    assert TipForce.parse(d.spec()) == d
    s = TipForce.parse("step:t=6,fx=2")
    assert (s.kind, s.f, s.t_end) == ("step", (2.0, 0.0), np.inf)


@pytest.mark.parametrize("spec, text", [
    ("kick:t=1", "expected pulse:"), ("pulse:t=6,fy=-5", "pulse needs dt"),
    ("step:t=6,dt=1", "a step takes t, fx, fy"), ("pulse:t=x,dt=1", "is not a number"),
    ("pulse:t=1,dt=1,fx=1,fx=2", "repeated"), ("step:t=-1", "must be finite and >= 0"),
    ("pulse:t=6,dt=0", "dt = 0.0 s must be > 0"), ("pulse:t=6,dt=inf", "must be finite"),
    ("step:t=1,fy=nan", "must be finite"), ("step:t", "expected KEY=VALUE"),
])
def test_tip_force_parse_errors(spec, text):
    with pytest.raises(ValueError, match=text) as exc:
        TipForce.parse(spec)
    assert "\n" not in str(exc.value) and spec in str(exc.value)


def test_schedule_acts_on_whole_plant_steps():
    F = tip_force_schedule([TipForce(0.005, (1.0, -2.0), 0.003), TipForce(0.006, (0.5, 0.0))],
                           1e-3, 10)
    want = np.zeros((10, 2))
    want[5:8] += [1.0, -2.0]
    want[6:] += [0.5, 0.0]
    assert np.array_equal(F, want)
    with pytest.raises(ValueError, match="t = 0.0005 s is not a multiple of the plant step"):
        tip_force_schedule([TipForce(0.0005, (1.0, 0.0), 0.001)], 1e-3, 10)
    with pytest.raises(ValueError, match="dt = 0.0015 s is not a multiple"):
        tip_force_schedule([TipForce(0.001, (1.0, 0.0), 0.0015)], 1e-3, 10)


def test_recovery_window():
    t = np.arange(11) * 0.1
    f = np.tile([5.0, 0.0], (11, 1))
    p = np.tile([0.65, -0.35], (11, 1))
    p[3:6, 1] += 0.01                                   # off by 1 cm over [0.3, 0.6)
    r = recovery(t, f, p, np.array([0.65, -0.35]), np.array([5.0, 0.0]), 0.2, 0.25)
    assert r.peak_position == pytest.approx(0.01) and r.peak_force == 0.0
    assert r.time == pytest.approx(0.6 - 0.25)
    p[-1, 1] += 0.01                                    # still off at the end: not back
    assert recovery(t, f, p, np.array([0.65, -0.35]), np.array([5.0, 0.0]), 0.2,
                    0.25).time is None
    assert recovery(t, f, p, np.array([0.65, -0.35]), np.array([5.0, 0.0]), 0.2, 0.25,
                    t_until=0.95).time == pytest.approx(0.35)


# (case, pulse): the brief's pulse in scheme 1; scheme 2 loses the arm (link 1 beyond 0.3
# of its length) after tangential pulses of 5 N over 50 ms (benchmarks/disturbance.py;
# with the presets before k_V = 7 already after 2 N along +y), so it is held to a 2 N one
PULSES = [(1, TipForce(6.0, (0.0, -5.0), 0.05)), (2, TipForce(6.0, (0.0, -2.0), 0.05))]


@pytest.mark.parametrize("case, pulse", PULSES)
def test_settled_arm_recovers_from_a_pulse(case, pulse):
    """In process: settled before the pulse, knocked off by it, settled again (force
    within 1 %, tip within 1 mm of eqn 25: flexarm.closedloop.settled) and to the end."""
    plant = Plant(FlexibleArm(ArmParams()), ContactParams())
    ctrl = CompositeController(plant.arm, case_params(case))
    r = simulate_closed_loop(plant, ctrl, 10.0, disturbance=[pulse])
    assert r.error is None
    p_inf, f_inf = equilibrium_eqn25(plant.contact, r.p_d[-1], r.f_d[-1])
    before = (r.t >= pulse.t - 1.0) & (r.t < pulse.t)
    assert settled(np.abs(r.f[before] - f_inf).max(), np.abs(r.p[before] - p_inf).max(),
                   f_inf)
    rec = recovery(r.t, r.f, r.p, p_inf, f_inf, pulse.t, pulse.t_end)
    print(f"case {case}, {pulse.spec()}: peak deviation {rec.peak_force:.3f} N, "
          f"{rec.peak_position * 1e3:.2f} mm; settled again {rec.time:.3f} s after it")
    assert rec.peak_position > 3e-3                     # the pulse does knock it off
    assert rec.time is not None and rec.time < 2.5      # measured 1.60 s / 0.61 s
    assert r.steady_state(plant.contact).settled
    assert np.array_equal(r.f_ext[(r.t >= 6.0) & (r.t < 6.05)],
                          np.tile(pulse.f, (10, 1)))
    assert not r.f_ext[(r.t < 6.0) | (r.t >= 6.05)].any()


def test_disturbance_needs_the_default_integrator(plant):
    ctrl = CompositeController(plant.arm, case_params(1))
    with pytest.raises(ValueError, match="default integrator"):
        simulate_closed_loop(plant, ctrl, 0.1, advance=lambda x, tau: x,
                             disturbance=[TipForce(0.0, (1.0, 0.0))])


# ------------------------------------------------------------------ through the FMUs
@pytest.mark.integration
def test_plant_fmu_declares_f_ext(plant_fmu):
    from fmpy import read_model_description
    v = {x.name: x for x in read_model_description(plant_fmu).modelVariables}
    for n in ("f_ext[1]", "f_ext[2]"):
        assert (v[n].causality, v[n].variability, v[n].unit, float(v[n].start)) == \
            ("input", "continuous", "N", 0.0)


@pytest.mark.integration
def test_plant_fmu_native_and_python_paths_take_f_ext(plant_fmu):
    """doStep with f_ext set: the native stepper equals Plant.step bit for bit; a step
    that fails goes to the Python path, which repeats it with the same f_ext and names
    it in its message (fmi2Discard)."""
    from fmpy.fmi1 import FMICallException
    from orchestrator.master import FmuInstance
    names = ["theta[1]", "theta[2]", "delta[1]", "delta[2]", "delta[3]", "delta[4]",
             "dtheta[1]", "dtheta[2]", "ddelta[1]", "ddelta[2]", "ddelta[3]", "ddelta[4]"]
    log = []
    fmu = FmuInstance(plant_fmu, "plant", log)
    fmu.slave.setupExperiment(startTime=0.0)
    fmu.slave.enterInitializationMode()
    fmu.slave.exitInitializationMode()
    x = np.array(fmu.slave.getReal([fmu.vr[n] for n in names]))
    vrs = [fmu.vr[n] for n in ("tau[1]", "tau[2]", "f_ext[1]", "f_ext[2]")]
    plant = Plant()
    for k, u in enumerate(([3.0, 1.5, 0.0, -5.0], [3.0, 1.5, 2.0, 0.0])):
        fmu.slave.setReal(vrs, u)
        fmu.slave.doStep(k * 2e-3, 2e-3)
        assert plant.step(x, u[:2], 1e-3, 2, f_ext=u[2:]) == 0
    assert np.array_equal(np.array(fmu.slave.getReal([fmu.vr[n] for n in names])), x)
    fmu.slave.setReal(vrs, [0.0, 0.0, 0.0, -400.0])
    with pytest.raises(FMICallException) as exc:
        for k in range(2, 2000):
            fmu.slave.doStep(k * 2e-3, 2e-3)
    assert exc.value.status == 2
    assert any("f_ext = [0.0, -400.0] N" in m and "deflected by" in m for m in log), log
    fmu.free()


@pytest.mark.integration
def test_cosimulation_with_disturbances_equals_inprocess(plant_fmu, controller_fmu):
    """A pulse and a step through the master (a Source on the plant's f_ext) and in
    process: the same bits, f_ext recorded alike."""
    from orchestrator.master import CoSimulation
    from orchestrator.reference import build_inprocess
    from orchestrator.scenarios import scenario
    dist = [TipForce(2.0, (0.0, -2.0), 0.05), TipForce(2.5, (1.0, 0.5))]
    p, c = scenario("case1")
    with CoSimulation(plant_fmu, controller_fmu, p, c) as sim:
        co = sim.run(3.0, disturbance=dist)
    plant, ctrl, x0, pv, _ = build_inprocess(p, c)
    ref = simulate_closed_loop(plant, ctrl, 3.0, h_int=pv["h_int"], x0=x0, disturbance=dist)
    assert co.error is None and ref.error is None
    np.testing.assert_array_equal(co.vector("plant.f", 2), ref.f)
    np.testing.assert_array_equal(co.vector("plant.p", 2), ref.p)
    np.testing.assert_array_equal(co.vector("controller.tau", 2), ref.tau)
    np.testing.assert_array_equal(co.vector("plant.f_ext", 2), ref.f_ext)
    assert co.units["plant.f_ext[1]"] == "N" and co.disturbance == tuple(dist)
    assert np.abs(ref.f_ext).max() == 2.0


def _cli(args, cwd, fmu_dir):
    env = dict(os.environ, FLEXARM_FMU_DIR=str(fmu_dir))
    return subprocess.run([sys.executable, "-m", "orchestrator", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)


@pytest.mark.parametrize("args, text", [
    (["--disturbance", "pulse:t=6,fy=-5"], "pulse needs dt"),
    (["--disturbance", "step:t=1", "--disturbance", "shove:t=1"], "expected pulse:"),
    (["--disturbance", "pulse:t=6.0005,dt=0.05,fy=-5"], "not a multiple of the plant step"),
    (["--t-end", "5", "--disturbance", "pulse:t=6,dt=0.05,fy=-5"], "after the run's end"),
])
def test_cli_refuses_a_bad_disturbance(tmp_path, args, text):
    res = _cli(["run", "case1", *args], tmp_path, tmp_path / "no_fmus_needed")
    assert res.returncode == 2
    assert len(res.stderr.strip().splitlines()) == 1 and text in res.stderr, res.stderr
    assert not (tmp_path / "no_fmus_needed").exists()   # refused before building


@pytest.mark.integration
def test_cli_run_with_a_pulse(tmp_path, fmu_dir):
    res = _cli(["run", "case1", "--t-end", "9", "--out", "d", "--disturbance",
                "pulse:t=6,dt=0.05,fx=0,fy=-5"], tmp_path, fmu_dir)
    assert res.returncode == 0, res.stderr
    assert "pulse:t=6,dt=0.05,fx=0,fy=-5: peak deviation from eqn 25" in res.stdout
    out = tmp_path / "d"
    header = (out / "results.csv").read_text().splitlines()[0].split(",")
    data = np.loadtxt(out / "results.csv", delimiter=",", skiprows=1)
    t, fy = data[:, 0], data[:, header.index('"plant.f_ext[2]"')]
    assert np.array_equal(fy, np.where((t >= 6.0 - 1e-9) & (t < 6.05 - 1e-9), -5.0, 0.0))
    units = json.loads((out / "results_units.json").read_text())
    assert units["plant.f_ext[2]"] == "N"
    d, = json.loads((out / "summary.json").read_text())["disturbance"]
    assert (d["kind"], d["t"], d["dt"], d["f"]) == ("pulse", 6.0, 0.05, [0.0, -5.0])
    assert d["peak_position_deviation"] > 3e-3 and 0 < d["recovered_after"] < 2.5


@pytest.mark.integration
def test_ssp_leaves_the_undriven_f_ext_out(tmp_path, plant_fmu, controller_fmu):
    """f_ext is no connector of the exported plant (it holds its start 0): fmpy's
    simulate_ssp wires an unconnected input to the source of the input before it."""
    from fmpy.ssp.ssd import read_ssd
    from orchestrator.scenarios import scenario
    from orchestrator.ssp import export_ssp
    p, c = scenario("case1")
    out = export_ssp(tmp_path / "c1.ssp", plant_fmu, controller_fmu, p, c)
    ssd = read_ssd(str(out), validate=True)
    plant = next(e for e in ssd.system.elements if e.name == "plant")
    names = {k.name for k in plant.connectors}
    assert {"tau[1]", "tau[2]", "p[1]"} <= names and not {"f_ext[1]", "f_ext[2]"} & names
    assert len(ssd.system.connections) == 16
