"""The closed loop in another master: OSP libcosim (libcosimpy), fixed-step algorithm.

libcosim steps all FMUs over [t, t + h) in parallel and exchanges values afterwards, so
each new controller output reaches the plant one base step (h = 1 ms) later than under
our controller-first master.  The test reproduces exactly that delay in-process and
requires agreement to round-off, then checks the physics (eqns 25-26).
"""
import numpy as np
import pytest

libcosim = pytest.importorskip("libcosimpy")
from fmpy import read_model_description                      # noqa: E402
from libcosimpy.CosimExecution import CosimExecution       # noqa: E402
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level  # noqa: E402
from libcosimpy.CosimObserver import CosimObserver         # noqa: E402
from libcosimpy.CosimSlave import CosimLocalSlave          # noqa: E402

from flexarm.closedloop import simulate_closed_loop         # noqa: E402
from orchestrator.reference import build_inprocess          # noqa: E402
from orchestrator.scenarios import scenario                 # noqa: E402

pytestmark = pytest.mark.integration


def _libcosim_run(plant_fmu, controller_fmu, ctrl_params, t_end):
    log_output_level(CosimLogLevel.ERROR)
    ex = CosimExecution.from_step_size(step_size=1_000_000)             # 1 ms in ns
    ip = ex.add_local_slave(CosimLocalSlave(fmu_path=plant_fmu, instance_name="plant"))
    ic = ex.add_local_slave(CosimLocalSlave(fmu_path=controller_fmu,
                                            instance_name="controller"))
    vp = {v.name: v.valueReference for v in read_model_description(plant_fmu).modelVariables}
    md = read_model_description(controller_fmu)
    vc = {v.name: v for v in md.modelVariables}
    for v in md.modelVariables:                                         # name to name
        if v.causality == "input":
            ex.connect_real_variables(ip, vp[v.name], ic, v.valueReference)
    for n in ("tau[1]", "tau[2]"):
        ex.connect_real_variables(ic, vc[n].valueReference, ip, vp[n])
    for name, value in ctrl_params.items():
        if vc[name].type == "Integer":
            ex.integer_initial_value(ic, vc[name].valueReference, int(value))
        else:
            ex.real_initial_value(ic, vc[name].valueReference, float(value))
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    refs = [vp[n] for n in ("f[1]", "f[2]", "p[1]", "p[2]")]
    rows = []
    for _ in range(int(round(t_end / 0.005))):
        assert ex.step(5)
        rows.append(obs.last_real_values(ip, refs))
    return np.array(rows)


@pytest.mark.parametrize("case", ["case1", "case2"])
def test_libcosim_closed_loop(plant_fmu, controller_fmu, case):
    p_set, c_set = scenario(case)
    got = _libcosim_run(plant_fmu, controller_fmu, c_set, 10.0)
    # the same loop in-process, each new torque applied one 1 ms step late
    plant, ctrl, x0, _, _ = build_inprocess(p_set, c_set)
    ref = simulate_closed_loop(plant, ctrl, 10.0, x0=x0, delay=1)
    assert ref.error is None
    np.testing.assert_allclose(got[:, :2], ref.f[1:], atol=1e-8)
    np.testing.assert_allclose(got[:, 2:], ref.p[1:], atol=1e-8)
    # physics: the equilibrium of eqns 25-26 does not depend on the delay
    np.testing.assert_allclose(got[-1, :2], [5.0, 0.0], atol=3e-3)   # 1.0e-3 N off at 10 s
    np.testing.assert_allclose(got[-1, 2:], [0.65, -0.35], atol=1e-4)
