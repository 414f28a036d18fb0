"""SSP export (python -m orchestrator export-ssp) and the C-host environment command."""
import os
import subprocess
import sys
import zipfile

import numpy as np
import pytest
from fmpy.ssp.ssd import read_ssd

from flexarm.closedloop import simulate_closed_loop
from orchestrator.reference import build_inprocess
from orchestrator.scenarios import scenario

pytestmark = pytest.mark.integration


def _cli(args, cwd, fmu_dir):
    env = dict(os.environ, FLEXARM_FMU_DIR=str(fmu_dir))
    return subprocess.run([sys.executable, "-m", "orchestrator", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def ssp_case1(fmu_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("ssp") / "flexarm_case1.ssp"
    res = _cli(["export-ssp", "case1", "--out", str(out)], out.parent, fmu_dir)
    assert res.returncode == 0, res.stderr
    return out


def test_ssp_passes_schema_and_has_the_system(ssp_case1):
    ssd = read_ssd(str(ssp_case1), validate=True)
    names = [c.name for c in ssd.system.elements]
    assert names == ["plant", "controller"]
    assert len(ssd.system.connections) == 16              # 14 measurements + 2 torques
    with zipfile.ZipFile(ssp_case1) as z:
        assert {"resources/FlexArmPlant.fmu", "resources/CompositeController.fmu"} <= \
            set(z.namelist())
        text = z.read("SystemStructure.ssd").decode()
    assert 'StepSizeHint value="0.005"' in text
    assert 'FixedStepAlgorithm baseStepSize="0.001"' in text
    assert "FixedStepMaster" in text and 'name="scheme"' in text


def test_ssp_runs_in_libcosim(ssp_case1):
    """libcosim steps the controller at 5 ms in parallel with the plant (1 ms) and
    exchanges values when both are done: the plant gets each new torque one whole
    sample late.  The in-process loop with that delay reproduces the run, and the
    steady state is the one of eqns 25-26, as with our master."""
    pytest.importorskip("libcosimpy")
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.ERROR)
    ex = CosimExecution.from_ssp_file(str(ssp_case1))
    ip = ex.slave_index_from_instance_name("plant")
    refs = {v.name.decode(): v.reference for v in ex.slave_variables(ip)}
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    vr = [refs[n] for n in ("f[1]", "p[1]", "p[2]")]
    got = []
    for _ in range(2000):
        assert ex.step(5)
        got.append(obs.last_real_values(ip, vr))
    got = np.array(got)

    p_set, c_set = scenario("case1")
    plant, ctrl, x0, _, _ = build_inprocess(p_set, c_set)
    ref = simulate_closed_loop(plant, ctrl, 10.0, x0=x0, delay=5)   # one sample late
    assert ref.error is None
    d = np.abs(got - np.column_stack([ref.f[1:, 0], ref.p[1:]]))
    print(f"libcosim (SSP) vs in-process with one sample of delay: force {d[:, 0].max():.2e} "
          f"N, tip {d[:, 1:].max():.2e} m")
    np.testing.assert_allclose(got[-1], [5.0, 0.65, -0.35], atol=1e-4)   # 1.1e-5 N off at 10 s
    assert d.max() < 1e-8                  # the same loop, to round-off


def test_fmu_env_prints_a_usable_environment(tmp_path, fmu_dir, host_binary, extracted,
                                             run_fmi):
    """The printed variables point the native layer at this Python: with them and
    nothing else (a wrong recorded home would fail), the C host runs the plant."""
    res = _cli(["fmu-env"], tmp_path, fmu_dir)
    assert res.returncode == 0, res.stderr
    env = dict(line.split(" ", 1)[1].split("=", 1) for line in res.stdout.splitlines()
               if line.startswith("export "))
    assert set(env) == {"FLEXARM_LIBPYTHON", "FLEXARM_PYTHONHOME", "FLEXARM_PYTHONPATH"}
    assert os.path.exists(env["FLEXARM_LIBPYTHON"]) and "libpython3" in env["FLEXARM_LIBPYTHON"]
    assert any(os.path.exists(os.path.join(p, "numpy"))
               for p in env["FLEXARM_PYTHONPATH"].split(":"))
    st, _, err, rc = run_fmi(host_binary, extracted["plant"],
                             "inst\nsetup 0\nenter\nexit\nstep 0 0.01\n",
                             env={"PATH": "/usr/bin:/bin", **env})
    assert rc == 0 and st == [0] * 5, err


def test_fmpy_simulate_ssp_runs_the_exported_case(tmp_path, fmu_dir):
    """fmpy's own SSP simulation starts every connector at 0 (the controller's first
    sample sees theta = 0 and asks for about -270 N m); with the torque limit the plant
    should survive that and the loop reach eqn 25's equilibrium."""
    from fmpy.ssp.simulation import simulate_ssp

    res = _cli(["export-ssp", "case1", "--out", str(tmp_path / "c1.ssp")], tmp_path, fmu_dir)
    assert res.returncode == 0, res.stderr
    out = simulate_ssp(str(tmp_path / "c1.ssp"), stop_time=10.0, step_size=1e-3)
    assert out["controller.tau[1]"][0] == -20.0                     # saturated at the start
    np.testing.assert_allclose([out["plant.f[1]"][-1], out["plant.p[1]"][-1],
                                out["plant.p[2]"][-1]], [5.0, 0.65, -0.35], atol=3e-3)
