"""The two FMUs on their own: modelDescription, standalone runs through fmpy, state,
bad input, several instances, step-size independence, self-containment.  (Host
mistakes, status by status, are in test_fmi_misuse.py.)"""
import re
import subprocess
import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

import flexarm
from flexarm import static_equilibrium
from flexarm.cases import case_params
from flexarm.closedloop import contact_equilibrium
from flexarm.control import CompositeController
from orchestrator.master import FmuInstance

pytestmark = pytest.mark.integration

PLANT_OUT = ["theta[1]", "theta[2]", "delta[1]", "delta[2]", "delta[3]", "delta[4]",
             "dtheta[1]", "dtheta[2]", "ddelta[1]", "ddelta[2]", "ddelta[3]", "ddelta[4]",
             "p[1]", "p[2]", "dp[1]", "dp[2]", "f[1]", "f[2]", "energy"]


def _open(path, name="fmu", params=None):
    log = []
    fmu = FmuInstance(path, name, log)
    fmu.set(params or {})
    fmu.slave.setupExperiment(startTime=0.0)
    fmu.slave.enterInitializationMode()
    fmu.slave.exitInitializationMode()
    return fmu, log


def _get(fmu, names):
    return np.array(fmu.slave.getReal([fmu.vr[n] for n in names]))


@pytest.mark.parametrize("name", ["plant_fmu", "controller_fmu"])
def test_validate_and_model_description(request, name):
    path = request.getfixturevalue(name)
    assert validate_fmu(path) == []
    md = read_model_description(path)
    assert md.version == flexarm.__version__
    assert md.defaultExperiment is not None and float(md.defaultExperiment.stopTime) == 10.0
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    units = {u.name for u in md.unitDefinitions}
    for v in md.modelVariables:
        assert v.description, v.name
        if v.type == "Real":
            assert v.unit in units, v.name
    with zipfile.ZipFile(path) as z:
        doc = z.read("documentation/index.html").decode()
        assert "FLEXARM_LIBPYTHON" in doc and "numpy" in doc and "LD_PRELOAD" in doc
        names = z.namelist()
        tag = re.fullmatch(r"resources/flexarm_([0-9a-f]{12})/__init__\.py",
                           next(n for n in names if n.endswith("/__init__.py")
                                and n.count("/") == 2 and "flexarm_fmi" not in n)).group(1)
        assert any(n.startswith(f"resources/flexarm_{tag}/_lib/") for n in names)
        assert f"resources/flexarm_fmi_{tag}/slave.py" in names
        root = ET.fromstring(z.read("modelDescription.xml"))
    # physical bounds reach the XML, Integers included
    bounds = {sv.get("name"): sv[0].attrib for sv in root.iter("ScalarVariable")}
    if name == "plant_fmu":
        assert bounds["k_e"]["min"] == "0.0" and bounds["h_int"]["min"] == "1e-06"
    else:
        assert bounds["T_s"]["min"] == "0.0001" and bounds["T_s"]["max"] == "0.1"
        assert (bounds["scheme"]["min"], bounds["scheme"]["max"]) == ("1", "2")
        assert (bounds["fast_gains"]["min"], bounds["fast_gains"]["max"]) == ("0", "5")
    # every output and calculated parameter is an initial unknown, computed by the FMU
    svs = list(root.iter("ScalarVariable"))
    computed = [i + 1 for i, sv in enumerate(svs)
                if sv.get("causality") in ("output", "calculatedParameter")]
    unknowns = [int(u.get("index")) for u in root.find("ModelStructure/InitialUnknowns")]
    assert unknowns == computed and computed
    assert all(svs[i - 1].get("initial") == "calculated" for i in computed)


@pytest.mark.parametrize("name", ["plant_fmu", "controller_fmu"])
def test_binary_links_no_python(request, name, tmp_path):
    """The native layer loads libpython itself: no DT_NEEDED entry, no undefined
    Python symbol (a C host needs no LD_PRELOAD)."""
    path = request.getfixturevalue(name)
    md = read_model_description(path)
    zipfile.ZipFile(path).extractall(tmp_path)
    so = tmp_path / "binaries" / "linux64" / f"{md.coSimulation.modelIdentifier}.so"
    dyn = subprocess.run(["readelf", "-d", "-W", str(so)], capture_output=True, text=True)
    syms = subprocess.run(["nm", "-D", "--undefined-only", str(so)], capture_output=True,
                          text=True)
    if dyn.returncode or syms.returncode:
        pytest.skip("needs binutils (readelf, nm)")
    assert "libpython" not in dyn.stdout
    assert not [ln for ln in syms.stdout.splitlines() if " Py" in ln or " _Py" in ln]


def test_plant_held_at_static_equilibrium(plant_fmu):
    """simulate_fmu with the gravity-compensating torques as inputs: nothing moves."""
    s = static_equilibrium(flexarm.FlexibleArm(flexarm.ArmParams()), [0.55, -0.55])
    signal = np.array([(0.0, *s.tau), (2.0, *s.tau)],
                      dtype=[("time", float), ("tau[1]", float), ("tau[2]", float)])
    res = simulate_fmu(plant_fmu, stop_time=2.0, output_interval=1e-3, input=signal,
                       output=PLANT_OUT)
    np.testing.assert_allclose(res["theta[1]"], s.theta[0], atol=1e-9)
    np.testing.assert_allclose(res["theta[2]"], s.theta[1], atol=1e-9)
    np.testing.assert_allclose(res["delta[1]"], s.delta[0], atol=1e-9)
    np.testing.assert_allclose(res["p[1]"], 0.55, atol=1e-9)
    np.testing.assert_allclose(res["p[2]"], -0.55, atol=1e-9)
    assert np.ptp(res["energy"]) < 1e-9


def test_controller_outputs_equal_inprocess_law(controller_fmu, plant):
    """Constant measured inputs (an in-contact state): the FMU's held outputs at every
    5 ms sample equal the in-process law stepped with the same inputs."""
    x = contact_equilibrium(plant, (0.6, -0.5), (3.0, 0.0))
    x[6:] = [0.05, -0.02, 0.01, 0.0, -0.003, 0.0]
    f = plant.outputs(x)[2]
    names = ([f"theta[{i}]" for i in (1, 2)] + [f"delta[{i}]" for i in (1, 2, 3, 4)]
             + [f"dtheta[{i}]" for i in (1, 2)] + [f"ddelta[{i}]" for i in (1, 2, 3, 4)]
             + ["f[1]", "f[2]"])
    vals = np.r_[x, f]
    signal = np.array([(0.0, *vals), (1.0, *vals)],
                      dtype=[("time", float)] + [(n, float) for n in names])
    outs = ["tau[1]", "tau[2]", "u_s[1]", "u_s[2]", "u_f[1]", "u_f[2]", "p_d[2]", "f_d[1]"]
    res = simulate_fmu(controller_fmu, stop_time=0.5, output_interval=1e-3, input=signal,
                       output=outs)
    law = CompositeController(plant.arm, case_params(1))
    cs = law.initial_state()
    for k in range(100):
        out, cs = law.step(cs, x[:2], x[6:8], x[2:6], x[8:12], f)
        # fmpy records after each step: the row at t = (5k + j) ms holds sample k
        for j in (1, 3, 5) if k < 99 else (1,):
            row = res[5 * k + j]
            np.testing.assert_allclose(
                [row[n] for n in outs],
                np.r_[out.tau, out.u_s, out.u_f, out.p_d[1], out.f_d[0]], rtol=1e-12,
                atol=1e-12)


def test_state_round_trip_is_bit_identical(plant_fmu, controller_fmu):
    for path, params, inputs in (
            (plant_fmu, {}, {"tau[1]": 2.7, "tau[2]": 1.6}),
            (controller_fmu, {"scheme": 2, "k_D": 22.0},
             {"theta[1]": -1.39, "theta[2]": 1.45, "f[1]": 1.0, "delta[1]": -0.089})):
        fmu, _ = _open(path, params=params)
        outs = fmu.names("output")
        s = fmu.slave
        s.setReal([fmu.vr[n] for n in inputs], list(inputs.values()))
        for i in range(37):
            s.doStep(i * 1e-3, 1e-3)
        state = s.getFMUstate()
        blob = s.serializeFMUstate(state)
        run = []
        for i in range(37, 137):
            s.doStep(i * 1e-3, 1e-3)
            run.append(_get(fmu, outs))
        s.setFMUstate(state)
        again = []
        for i in range(37, 137):
            s.doStep(i * 1e-3, 1e-3)
            again.append(_get(fmu, outs))
        s.setFMUstate(s.deSerializeFMUstate(blob))
        third = []
        for i in range(37, 137):
            s.doStep(i * 1e-3, 1e-3)
            third.append(_get(fmu, outs))
        assert np.array_equal(run, again) and np.array_equal(run, third)
        assert np.abs(np.diff(np.array(run)[:, 0])).max() > 0     # it did move
        s.freeFMUstate(state)
        fmu.free()


def test_bad_parameter_is_an_error_naming_its_range(plant_fmu, controller_fmu):
    """A value outside the declared range is refused by fmi2SetReal; one that is in range
    but physically inconsistent by fmi2ExitInitializationMode; both with fmi2Error and a
    message naming the variable."""
    for path, params, text in ((plant_fmu, {"k_e": -5.0}, "k_e = -5.0 is outside the "
                                "valid range [0.0, inf)"),
                               (controller_fmu, {"T_s": 0.5}, "T_s = 0.5 is outside the "
                                "valid range [0.0001, 0.1]")):
        log = []
        fmu = FmuInstance(path, "bad", log)
        with pytest.raises(FMICallException, match="error"):
            fmu.set(params)
        assert any("[ERROR]" in m and text in m for m in log), log
        fmu.free()
    log = []
    fmu = FmuInstance(plant_fmu, "bad", log)
    fmu.set({"n[1]": 0.6})
    fmu.slave.setupExperiment(startTime=0.0)
    fmu.slave.enterInitializationMode()
    with pytest.raises(FMICallException, match="error"):
        fmu.slave.exitInitializationMode()
    assert any("[ERROR]" in m and "must be a unit vector" in m for m in log), log
    fmu.free()


def test_divergence_is_discarded_at_the_first_bad_step(plant_fmu):
    fmu, log = _open(plant_fmu)                        # 1e6 N m: the arm flies apart
    fmu.slave.setReal([fmu.vr["tau[1]"], fmu.vr["tau[2]"]], [1e6, -1e6])
    with pytest.raises(FMICallException, match="discard"):
        fmu.slave.doStep(0.0, 1e-3)
    assert any("[DISCARD]" in m and "diverged" in m for m in log), log
    fmu.free()
    fmu, log = _open(plant_fmu)                        # 60 N m: a deflection limit
    fmu.slave.setReal([fmu.vr["tau[1]"], fmu.vr["tau[2]"]], [60.0, -60.0])
    steps = 0
    with pytest.raises(FMICallException, match="discard"):
        for steps in range(1, 5000):
            fmu.slave.doStep((steps - 1) * 1e-3, 1e-3)
    assert steps > 1
    assert any("deflected by" in m and "of its length" in m for m in log), log
    w = np.abs(_get(fmu, ["delta[1]", "delta[2]"]))
    assert w.max() < 1.0                                 # stopped near the limit
    fmu.free()


def test_two_instances_are_independent(plant_fmu):
    a, _ = _open(plant_fmu, "a")
    b, _ = _open(plant_fmu, "b", {"k_e": 500.0})
    c, _ = _open(plant_fmu, "c")
    outs = ["theta[1]", "p[1]", "energy"]
    for fmu in (a, b, c):
        fmu.slave.setReal([fmu.vr["tau[1]"], fmu.vr["tau[2]"]], [3.2, 1.5])
    for i in range(300):
        for fmu in (a, b, c):
            fmu.slave.doStep(i * 1e-3, 1e-3)
    ra, rb, rc = (_get(f, outs) for f in (a, b, c))
    assert np.array_equal(ra, rc) and not np.array_equal(ra, rb)
    for f in (a, b, c):
        f.free()
    solo, _ = _open(plant_fmu, "solo")
    solo.slave.setReal([solo.vr["tau[1]"], solo.vr["tau[2]"]], [3.2, 1.5])
    for i in range(300):
        solo.slave.doStep(i * 1e-3, 1e-3)
    assert np.array_equal(_get(solo, outs), ra)
    solo.free()


def test_plant_step_size_independence(plant_fmu):
    """Steps of 1 ms (1 RK4 substep) and of 2.5 ms (ceil(2.5) = 3 substeps of 0.833 ms)
    both land on an accurate reference (DOP853, rtol 1e-12) after 0.2 s: the split of
    a communication step into equal substeps is right, whatever the step."""
    from scipy.integrate import solve_ivp

    fine, _ = _open(plant_fmu, "fine")
    odd, _ = _open(plant_fmu, "odd")
    tau = [3.0, 1.5]
    for fmu in (fine, odd):
        fmu.slave.setReal([fmu.vr["tau[1]"], fmu.vr["tau[2]"]], tau)
    x0 = _get(fine, PLANT_OUT[:12])
    for i in range(200):
        fine.slave.doStep(i * 1e-3, 1e-3)
    for i in range(80):
        odd.slave.doStep(i * 2.5e-3, 2.5e-3)
    a, b = _get(fine, PLANT_OUT[:12]), _get(odd, PLANT_OUT[:12])
    plant = flexarm.Plant()
    ref = solve_ivp(lambda t, x: plant.derivative(x, np.array(tau)), (0.0, 0.2), x0,
                    method="DOP853", rtol=1e-12, atol=1e-12).y[:, -1]
    assert np.abs(a - b).max() > 1e-12                   # two different computations
    # RK4 at 1 ms is within 7.7e-7 of the reference here (the 32 Hz mode), at 0.833 ms
    # within 3.6e-7; a wrong split (a step ending early or late) would be off by 1e-2
    np.testing.assert_allclose(a, ref, atol=5e-6)
    np.testing.assert_allclose(b, ref, atol=5e-6)
    late = solve_ivp(lambda t, x: plant.derivative(x, np.array(tau)), (0.0, 0.2025), x0,
                     method="DOP853", rtol=1e-12, atol=1e-12).y[:, -1]
    assert np.abs(late - ref).max() > 100 * 5e-6
    fine.free()
    odd.free()


def test_controller_samples_at_T_s_whatever_the_master_step(controller_fmu):
    one, _ = _open(controller_fmu, "one_ms")
    five, _ = _open(controller_fmu, "five_ms")
    outs = ["tau[1]", "tau[2]", "u_s[1]", "p_d[2]"]
    x = {"theta[1]": -1.398, "theta[2]": 1.44, "delta[1]": -0.09, "f[1]": 0.5}
    for k in range(200):
        for fmu in (one, five):
            vals = dict(x, **{"theta[1]": -1.398 + 1e-3 * k})
            fmu.slave.setReal([fmu.vr[n] for n in vals], list(vals.values()))
        five.slave.doStep(k * 5e-3, 5e-3)
        held = []
        for j in range(5):
            one.slave.doStep(k * 5e-3 + j * 1e-3, 1e-3)
            held.append(_get(one, outs))
        assert all(np.array_equal(h, held[0]) for h in held)
        assert np.array_equal(held[0], _get(five, outs))
    one.free()
    five.free()


def test_fmu_runs_its_own_bundled_package(plant_fmu):
    """In a fresh interpreter that has imported the host's flexarm (as the orchestrator
    does), the FMU runs the packages it carries, under names of their own, and leaves
    the host's modules, sys.path, environment and signal handlers as they were."""
    code = (
        "import os, signal, sys\n"
        "import flexarm, flexarm_fmi\n"
        "from orchestrator.master import FmuInstance\n"
        "before = (dict(sys.modules), list(sys.path), dict(os.environ),\n"
        "          [signal.getsignal(s) for s in signal.valid_signals() if s < 32])\n"
        f"fmu = FmuInstance({plant_fmu!r}, 'p', [])\n"
        "fmu.slave.setupExperiment(startTime=0.0)\n"
        "fmu.slave.enterInitializationMode(); fmu.slave.exitInitializationMode()\n"
        "fmu.slave.doStep(0.0, 1e-3)\n"
        "mods = [m for n, m in sys.modules.items() if n.startswith('flexarm_')\n"
        "        and not n.startswith('flexarm_fmi') and '.' not in n]\n"
        "print(len(mods), mods[0].__file__, fmu.unzip_dir)\n"
        "fmu.free()\n"
        "after = (dict(sys.modules), list(sys.path), dict(os.environ),\n"
        "         [signal.getsignal(s) for s in signal.valid_signals() if s < 32])\n"
        "print(all(after[0].get(n) is m for n, m in before[0].items()), after[1] == before[1],\n"
        "      after[2] == before[2], after[3] == before[3],\n"
        "      sys.modules['flexarm'] is flexarm, flexarm.__file__.startswith(str(fmu.unzip_dir)))\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stderr
    (n, path, unzip), checks = (ln.split() for ln in res.stdout.splitlines()[-2:])
    assert n == "1" and path.startswith(unzip), (path, unzip)
    assert checks == ["True", "True", "True", "True", "True", "False"], checks


def test_controller_knows_when_it_is_unstable(controller_fmu):
    """rho_goal is published (also in Initialization Mode); above 1 a warning names the
    cause.  scheme = 2 alone takes scheme 2's preset slow gains (k_D = 22)."""
    def run(params):
        log = []
        fmu = FmuInstance(controller_fmu, "c", log)
        fmu.set(params)
        fmu.slave.setupExperiment(startTime=0.0)
        fmu.slave.enterInitializationMode()
        early = fmu.slave.getReal([fmu.vr["rho_goal"]])[0]
        fmu.slave.exitInitializationMode()
        rho, k_D = fmu.slave.getReal([fmu.vr["rho_goal"], fmu.vr["k_D"]])
        fmu.free()
        return early, rho, k_D, [m for m in log if "[WARNING]" in m]

    early, rho, k_D, warn = run({"scheme": 2})
    assert early == rho and rho < 0.9850 and k_D == 22.0 and not warn      # 0.98483
    # set explicitly: kept; with the presets' fast gains the loop is unstable and says so
    _, rho, k_D, warn = run({"scheme": 2, "k_D": 4.0, "fast_gains": 1})
    assert k_D == 4.0 and rho > 1.0 and len(warn) == 1
    assert "--scheme 2 --set controller.k_D=4" in warn[0]
    _, rho, _, warn = run({"fast_gains": 2})
    assert rho > 3.0 and "paper's printed K1, K2" in warn[0]
    _, rho, _, warn = run({})
    assert rho < 0.998 and not warn


def test_controller_checks_the_slow_system_alone(controller_fmu):
    """rho_slow: the slow law alone on the equivalent rigid arm (eqn 13) at the goal,
    worst over k_e_nominal, 20 and 500 N/m (a plane where the goal lies beyond
    reach left out).  The presets keep it stable (scheme 1
    0.9951, scheme 2 0.9767); scheme 1 with k_I = 30 (designed for, so that the loop
    itself holds at the goal on the nominal plane) fails on the stiffest plane
    (1.0003 at k_e = 500; with the previous k_D = 6, 1.0057), and one warning says so."""
    def run(params):
        fmu, log = _open(controller_fmu, "c", params)
        rho_s, rho = fmu.slave.getReal([fmu.vr["rho_slow"], fmu.vr["rho_goal"]])
        fmu.free()
        return rho_s, rho, [m for m in log if "[WARNING]" in m and "slow law alone" in m]

    for params, expected in (({}, 0.9951), ({"scheme": 2}, 0.9767)):
        rho_s, _, warn = run(params)
        assert rho_s == pytest.approx(expected, abs=1e-4) and not warn
    rho_s, rho, warn = run({"k_I": 30.0, "fast_gains": 4})
    assert rho_s == pytest.approx(1.0003, abs=1e-4) and rho < 1.0
    assert len(warn) == 1 and "k_e = 500 N/m (1.0003)" in warn[0]
    # f_goal = 10 N: on k_e = 20 the goal would lie beyond the arm's reach (tip at x =
    # 1.05 m); that plane is left out, not an error (the envelope's f_goal row)
    rho_s, rho, warn = run({"f_goal[1]": 10.0, "fast_gains": 4})
    assert 0.9 < rho_s < 1.0 and rho < 1.0 and not warn


def test_controller_runs_the_task_on_the_model_error_plants(controller_fmu):
    """robust_task: true with the presets; with gains that rho_robust passes (0.997) but
    that lose the task on the plant with link 1 10 % light, link 2 10 % heavy, false,
    and one warning names that plant and the time (the gains of
    tests/test_robust.py::_K_IT2, given as parameters: nothing is designed)."""
    from test_robust import _K_IT2

    fmu, log = _open(controller_fmu, "c")
    ok = fmu.slave.getBoolean([fmu.vr["robust_task"]])[0]
    fmu.free()
    assert ok and not [m for m in log if "is lost on one" in m]
    gains = {f"K{n + 1}[{i + 1},{j + 1}]": _K_IT2[n][i][j]
             for n in (0, 1) for i in (0, 1) for j in range(4)}
    fmu, log = _open(controller_fmu, "c", {"scheme": 2, "k_It": 2.0, "fast_gains": 0,
                                           **gains})
    ok = fmu.slave.getBoolean([fmu.vr["robust_task"]])[0]
    rho_r = fmu.slave.getReal([fmu.vr["rho_robust"]])[0]
    fmu.free()
    warned = [m for m in log if "[WARNING]" in m and "is lost on one" in m]
    assert not ok and rho_r < 1.0
    assert len(warned) == 1 and "rho_1 -10 %, rho_2 +10 %: t = 4.0" in warned[0], log


def test_controller_warns_of_a_task_outside_the_model(controller_fmu):
    """EI = 5 N m^2 told to the controller: on its assumed plane the task's static
    equilibrium already deflects link 1 by 0.167 m, beyond the plant's validity bound;
    one warning says so at initialization (the paper's arm gets none)."""
    def warnings(params):
        fmu, log = _open(controller_fmu, "c", params)
        fmu.free()
        return [m for m in log if "[WARNING]" in m and "outside the plant model" in m]

    warn = warnings({"EI[1]": 5.0, "EI[2]": 5.0})
    assert len(warn) == 1
    assert "k_e_nominal = 50 N/m" in warn[0] and "link 1 is deflected by -0.1666 m" in warn[0]
    assert "fmi2Discard" in warn[0]
    assert warnings({}) == []


def test_plant_with_three_modes_per_link(plant_fmu):
    """modes_per_link = 3: the state has 3 modes per link, the outputs keep the first two
    of each (delta[3] is link 2's first mode), the tip and the energy come from all, and
    the static start holds still."""
    from dataclasses import replace as _replace

    m3 = flexarm.Plant(flexarm.FlexibleArm(_replace(
        flexarm.ArmParams(), link1=flexarm.LinkParams(n_modes=3),
        link2=flexarm.LinkParams(n_modes=3))))
    s = static_equilibrium(m3.arm, [0.55, -0.55])
    fmu, _ = _open(plant_fmu, "m3", {"modes_per_link": 3})
    fmu.slave.setReal([fmu.vr["tau[1]"], fmu.vr["tau[2]"]], list(s.tau))
    for i in range(200):
        fmu.slave.doStep(i * 1e-3, 1e-3)
    out = _get(fmu, ["theta[1]", "delta[1]", "delta[2]", "delta[3]", "p[1]", "p[2]", "k[3]"])
    np.testing.assert_allclose(out[:4], [s.theta[0], s.delta[0], s.delta[1], s.delta[3]],
                               atol=1e-9)
    np.testing.assert_allclose(out[4:6], [0.55, -0.55], atol=1e-9)
    assert out[6] == m3.arm.K[3]                         # link 2's first mode
    assert abs(s.delta[2]) > 1e-6                        # a third mode that is not shown
    fmu.free()


def test_plant_damps_its_unmodelled_modes(plant_fmu):
    """zeta_unmodelled gives the modes beyond the second their damping ratio
    (flexarm.model.with_damping_ratio): the FMU follows the in-process plant built
    from the same values to 1e-9 over 0.2 s from the paper's printed state with tau = 0;
    the energy it reports falls 50 times more than RK4's own drift of the undamped
    plant, and outside [0, 1] the value is refused.  With 2 modes per link it has
    nothing to damp, and the FMU says so."""
    from orchestrator.reference import build_inprocess

    over = {"modes_per_link": 3, "zeta_unmodelled": 0.02, "static_start": False}
    plant, _, x0, _, _ = build_inprocess(over, {}, controller=False)
    assert plant.arm.D[2] > 0.0 and plant.arm.D[5] > 0.0
    bare, *_ = build_inprocess({**over, "zeta_unmodelled": 0.0}, {}, controller=False)
    x_bare = bare.advance(x0, np.zeros(2), 1e-3, 200)
    drift = bare.energy(x0) - bare.energy(x_bare)               # RK4's own: 2e-7 J
    fmu, log = _open(plant_fmu, "z", over)
    assert not [m for m in log if "[WARNING]" in m]
    E = [_get(fmu, ["energy"])[0]]
    x = x0
    for i in range(200):
        fmu.slave.doStep(i * 1e-3, 1e-3)
        x = plant.advance(x, np.zeros(2), 1e-3)
        E.append(_get(fmu, ["energy"])[0])
    np.testing.assert_allclose(_get(fmu, ["theta[1]", "theta[2]", "p[1]", "p[2]"]),
                               np.r_[x[:2], plant.outputs(x)[0]], atol=1e-9)
    assert E[0] - E[-1] > 20 * abs(drift)                       # 1.1e-5 J dissipated
    assert np.abs(plant.outputs(x)[0] - bare.outputs(x_bare)[0]).max() > 1e-7   # 1.2e-6 m
    fmu.free()
    fmu, log = _open(plant_fmu, "z2", {"zeta_unmodelled": 0.02})     # 2 modes: nothing
    warn = [m for m in log if "[WARNING]" in m]                      # to damp, said once
    assert len(warn) == 1 and "no effect" in warn[0] and "modes_per_link = 2" in warn[0]
    fmu.free()
    fmu = FmuInstance(plant_fmu, "bad", [])
    fmu.slave.setupExperiment(startTime=0.0)
    with pytest.raises(FMICallException):
        fmu.slave.setReal([fmu.vr["zeta_unmodelled"]], [-0.1])
    fmu.free()


@pytest.mark.parametrize("name", ["plant_fmu", "controller_fmu"])
def test_getters_after_terminate_give_the_last_step(request, name):
    """docs/fmi.md: in state Terminated get* is allowed; the values are those after the
    last doStep (what a master reads to record the end of the run).  Two instances take
    the same 12 steps (the controller's 5 ms, one sample each); one is read at once, the
    other only after fmi2Terminate: the same outputs."""
    path = request.getfixturevalue(name)
    h = 1e-3 if name == "plant_fmu" else 5e-3
    inputs = ({"tau[1]": 2.7, "tau[2]": 1.6} if name == "plant_fmu" else
              {"theta[1]": -1.39, "theta[2]": 1.45, "f[1]": 1.0, "delta[1]": -0.089})
    got = {}
    for label in ("read_at_once", "read_after_terminate"):
        fmu, _ = _open(path, label)
        outs = fmu.names("output")
        fmu.slave.setReal([fmu.vr[n] for n in inputs], list(inputs.values()))
        for i in range(11):
            fmu.slave.doStep(i * h, h)
        eleven = _get(fmu, outs)
        fmu.slave.doStep(11 * h, h)
        if label == "read_at_once":
            got[label] = _get(fmu, outs)
            assert not np.array_equal(got[label], eleven)       # the last step counts
        fmu.slave.terminate()
        got.setdefault(label, _get(fmu, outs))
        fmu.free()
    np.testing.assert_array_equal(got["read_after_terminate"], got["read_at_once"])


@pytest.mark.parametrize("name", ["plant_fmu", "controller_fmu"])
def test_resume_in_a_new_instance_is_bit_identical(request, name):
    """README: a restored FMU continues bit-identically, also in a new instance.  One
    instance runs 37 steps, serializes its state and runs 100 more; a second instance,
    freshly instantiated (no initialization), deserializes and sets that state and runs
    the same 100 steps with the same inputs: every output of every step is equal."""
    path = request.getfixturevalue(name)
    params = {} if name == "plant_fmu" else {"scheme": 2, "k_D": 22.0}
    inputs = ({"tau[1]": 2.7, "tau[2]": 1.6} if name == "plant_fmu" else
              {"theta[1]": -1.39, "theta[2]": 1.45, "f[1]": 1.0, "delta[1]": -0.089})
    a, _ = _open(path, "a", params)
    outs = a.names("output")
    a.slave.setReal([a.vr[n] for n in inputs], list(inputs.values()))
    for i in range(37):
        a.slave.doStep(i * 1e-3, 1e-3)
    state = a.slave.getFMUstate()
    blob = a.slave.serializeFMUstate(state)
    a.slave.freeFMUstate(state)
    run = []
    for i in range(37, 137):
        a.slave.doStep(i * 1e-3, 1e-3)
        run.append(_get(a, outs))
    a.free()
    log = []
    b = FmuInstance(path, "b", log)                   # a new instance, Instantiated
    b.slave.setFMUstate(b.slave.deSerializeFMUstate(blob))
    b.slave.setReal([b.vr[n] for n in inputs], list(inputs.values()))
    again = []
    for i in range(37, 137):
        b.slave.doStep(i * 1e-3, 1e-3)
        again.append(_get(b, outs))
    b.free()
    assert np.abs(np.diff(np.array(run), axis=0)).max() > 0     # it moved
    np.testing.assert_array_equal(again, run)


def test_plant_ten_1_ms_steps_equal_one_10_ms_step(plant_fmu):
    """README: a communication step h is split into ceil(h / h_int) equal RK4 steps, so
    10 x 1 ms and 1 x 10 ms agree to 1e-9 (the same ten substeps; measured: equal to
    the last bit, over 0.2 s); 1 x 10 ms with h_int = 2 ms (5 substeps) is a different
    computation (1.2e-5 off)."""
    tau = [3.0, 1.5]
    runs = {}
    for label, params, steps in (("10x1", {}, [1e-3] * 10), ("1x10", {}, [1e-2]),
                                 ("coarse", {"h_int": 2e-3}, [1e-2])):
        fmu, _ = _open(plant_fmu, label, params)
        fmu.slave.setReal([fmu.vr["tau[1]"], fmu.vr["tau[2]"]], tau)
        t = 0.0
        for _ in range(20):                            # 0.2 s
            for h in steps:
                fmu.slave.doStep(t, h)
                t += h
        runs[label] = _get(fmu, PLANT_OUT)
        fmu.free()
    print(f"1 x 10 ms vs 10 x 1 ms: {np.abs(runs['1x10'] - runs['10x1']).max():.1e}; "
          f"h_int = 2 ms: {np.abs(runs['coarse'] - runs['10x1']).max():.1e}")
    np.testing.assert_array_equal(runs["1x10"], runs["10x1"])       # 1e-9 claimed, 0 measured
    assert np.abs(runs["coarse"] - runs["10x1"]).max() > 1e-6          # 1.2e-5


def test_python_kernel_gives_the_c_kernels_results(host_binary, extracted, run_fmi):
    """README: FLEXARM_KERNEL=python forces numpy, the reference the C kernel equals to
    round-off.  The plant FMU in the C host, 300 steps of 1 ms with a torque that moves
    the arm, with and without FLEXARM_KERNEL=python: the outputs agree to round-off
    (measured 5.6e-15 at most) and are not the same bits (numpy did the work)."""
    import time

    fmu = extracted["plant"]
    vr = fmu[3]
    outs = PLANT_OUT
    script = ("inst\nsetup 0\nenter\nexit\n"
              f"setr {vr['tau[1]']} 3.0\nsetr {vr['tau[2]']} 1.5\n"
              + "".join(f"step {k * 1e-3!r} 0.001\n" for k in range(300))
              + "getr " + " ".join(str(vr[o]) for o in outs) + "\n")
    vals, secs = {}, {}
    for kernel in ("c", "python"):
        env = {"PATH": "/usr/bin:/bin", **({"FLEXARM_KERNEL": "python"}
                                           if kernel == "python" else {})}
        t0 = time.perf_counter()
        st, v, err, rc = run_fmi(host_binary, fmu, script, env=env)
        secs[kernel] = time.perf_counter() - t0
        assert rc == 0 and set(st) == {0}, err
        vals[kernel] = np.array([float(x) for x in v[-1]])
    np.testing.assert_allclose(vals["python"], vals["c"], rtol=0, atol=5e-14)   # 5.6e-15
    assert not np.array_equal(vals["python"], vals["c"])     # numpy did run: not the C bits
    print(f"FLEXARM_KERNEL=python: {secs['python']:.2f} s, C kernel {secs['c']:.2f} s; "
          f"largest difference {np.abs(vals['python'] - vals['c']).max():.1e}")


def test_plant_after_reset_starts_where_a_new_instance_does(plant_fmu):
    """fmi2Reset, new values, initialization: x(0) is, bit for bit, what a new instance
    computes from the same values: when only the plane changed (the last static
    equilibrium is used again, also after a step moved the state), when p_start or the
    payload changed (solved again) and for an explicit start."""
    from orchestrator.master import open_fmu

    names = ["theta[1]", "theta[2]", "delta[1]", "delta[2]", "delta[3]", "delta[4]"]
    cases = [{"k_e": 50.0}, {"k_e": 200.0}, {"k_e": 200.0, "p_start[2]": -0.5},
             {"static_start": False}, {"k_e": 30.0}, {"m_p": 0.2}]

    def start(fmu, values):
        fmu.set(values)
        fmu.initialize(0.0)
        x0 = fmu.get(names)
        fmu.slave.doStep(0.0, 0.005)           # a run moves the state, not the next x(0)
        return x0

    log: list = []
    fmu = open_fmu(plant_fmu, "plant", log)
    try:
        got = [start(fmu, cases[0])]
        for values in cases[1:]:
            fmu.reset()
            got.append(start(fmu, values))
    finally:
        fmu.free()
    for values, g in zip(cases, got):
        fresh = open_fmu(plant_fmu, "plant", log)
        try:
            assert start(fresh, values) == g, values
        finally:
            fresh.free()
    assert got[1] == got[0] == got[4]          # the plane does not move the static start
    assert got[2] != got[1] and got[3] != got[1] and got[5] != got[4]
