"""The plant FMU's doStep on its two paths: the native stepper (fmi2native.c over the
kernel's flexarm_step_valid) and the Python step (FlexArmPlant.step over Plant.step).
Both split a communication step by the one rule (flexarm.plant.substeps and its C twin),
and a failed step leaves the state where it was: the last valid state, for both kernel
backends."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest
from flexarm import Plant
from flexarm.plant import substeps
from orchestrator.master import FmuInstance

pytestmark = pytest.mark.integration

X_NAMES = ["theta[1]", "theta[2]", "delta[1]", "delta[2]", "delta[3]", "delta[4]",
           "dtheta[1]", "dtheta[2]", "ddelta[1]", "ddelta[2]", "ddelta[3]", "ddelta[4]"]


def _open(path, params=None):
    fmu = FmuInstance(path, "plant", [])
    fmu.set(params or {})
    fmu.slave.setupExperiment(startTime=0.0)
    fmu.slave.enterInitializationMode()
    fmu.slave.exitInitializationMode()
    return fmu


def _x(fmu):
    return np.array(fmu.slave.getReal([fmu.vr[n] for n in X_NAMES]))


def test_substeps_rule():
    assert [substeps(h, 1e-3) for h in (1e-3, 2.5e-3, 5e-3, 1e-3 * (1 + 1e-10), 1e-4)] \
        == [1, 3, 5, 1, 1]
    assert substeps(5e-3, 1e-3 / 3) == 15 and substeps(1e-3 * (1 + 1e-8), 1e-3) == 2


@pytest.mark.parametrize("h", [1e-3, 2.5e-3, 5e-3, 1e-3 * (1 + 1e-10), 7e-3, 1e-4])
def test_native_step_is_plant_step_bit_for_bit(plant_fmu, h):
    """doStep(h) on the native path equals Plant.step(x, tau, h / n, n) with n =
    substeps(h, h_int), bit for bit: the C twin of substeps splits as Python does."""
    fmu = _open(plant_fmu)
    tau = np.array([3.0, 1.5])
    fmu.slave.setReal([fmu.vr["tau[1]"], fmu.vr["tau[2]"]], tau.tolist())
    x = _x(fmu)
    plant = Plant()
    for k in range(20):
        fmu.slave.doStep(k * h, h)
        n = substeps(h, 1e-3)
        assert plant.step(x, tau, h / n, n) == 0
    assert np.array_equal(_x(fmu), x)
    fmu.free()


_DISCARD_SCRIPT = r"""
import json, sys
import numpy as np
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import fmi2LastSuccessfulTime
from orchestrator.master import FmuInstance
names = json.loads(sys.argv[2])
fmu = FmuInstance(sys.argv[1], "plant", [])
fmu.slave.setupExperiment(startTime=0.0)
fmu.slave.enterInitializationMode()
fmu.slave.exitInitializationMode()
fmu.slave.setReal([fmu.vr["tau[1]"], fmu.vr["tau[2]"]], [60.0, -60.0])
get = lambda: fmu.slave.getReal([fmu.vr[n] for n in names])
last, k = get(), 0
try:
    while k < 5000:
        fmu.slave.doStep(k * 1e-3, 1e-3)
        last, k = get(), k + 1
except FMICallException as exc:
    status = exc.status
print(json.dumps({"status": status, "k": k, "last": last, "after": get(),
                  "t_ok": fmu.slave.getRealStatus(fmi2LastSuccessfulTime)}))
"""


def _discard_run(plant_fmu, kernel):
    env = dict(os.environ)
    env.pop("FLEXARM_KERNEL", None)
    if kernel == "python":
        env["FLEXARM_KERNEL"] = "python"
    names = X_NAMES + ["p[1]", "p[2]", "f[1]", "energy"]
    res = subprocess.run([sys.executable, "-c", _DISCARD_SCRIPT, plant_fmu, json.dumps(names)],
                         capture_output=True, text=True, timeout=300, env=env)
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout.splitlines()[-1])


def test_after_discard_the_outputs_are_the_last_valid_state_on_both_kernels(plant_fmu):
    """60 N m on both joints drives link 1's tip past 0.3 of its length: the step that
    crosses it is discarded, and the outputs, and fmi2LastSuccessfulTime, are those of
    the state before it, the same step for the C kernel and for the numpy path."""
    c, py = _discard_run(plant_fmu, "c"), _discard_run(plant_fmu, "python")
    for r in (c, py):
        assert r["status"] == 2 and r["k"] > 1
        assert r["after"] == r["last"]                       # bit for bit: untouched
        assert r["t_ok"] == pytest.approx(r["k"] * 1e-3, abs=1e-12)
    assert c["k"] == py["k"]
    np.testing.assert_allclose(c["after"], py["after"], rtol=1e-9, atol=1e-9)
    # the last valid state is inside the model's validity, the next one would not be
    plant = Plant()
    x = np.array(c["after"][:12])                # 2 modes per link: x is the outputs
    assert plant.invalid_state(x) is None
    assert plant.step(x, [60.0, -60.0], 1e-3) == 3


def test_getters_after_terminate_give_the_final_values(plant_fmu):
    """50 steps with no read in between, then fmi2Terminate: the outputs are those after
    the 50th step (the native steps leave them to be computed on the next read)."""
    fmu = _open(plant_fmu)
    tau = np.array([3.0, 1.5])
    fmu.slave.setReal([fmu.vr["tau[1]"], fmu.vr["tau[2]"]], tau.tolist())
    x = _x(fmu)
    for k in range(50):
        fmu.slave.doStep(k * 1e-3, 1e-3)
    fmu.slave.terminate()
    assert Plant().step(x, tau, 1e-3, 50) == 0
    p, _, f, _ = Plant().observe(x)
    assert np.array_equal(_x(fmu), x)
    assert fmu.slave.getReal([fmu.vr["p[1]"], fmu.vr["p[2]"]]) == p.tolist()
    fmu.free()
