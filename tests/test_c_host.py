"""A non-Python FMI host runs the plant FMU with the environment of `fmu-env`.

tests/c_host/fmi2_host.c is a minimal C co-simulation host (dlopen, no Python).  It is
compiled here, run in a clean environment plus what `python -m orchestrator fmu-env`
prints, and must reproduce fmpy's results exactly.
"""
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description

import fmpy
import flexarm
from flexarm import static_equilibrium
from orchestrator.master import FmuInstance

HERE = Path(__file__).resolve().parent


@pytest.mark.skipif(shutil.which("cc") is None or not sys.platform.startswith("linux"),
                    reason="needs a C compiler on Linux")
def test_c_host_runs_the_plant_fmu(plant_fmu, tmp_path):
    host = tmp_path / "fmi2_host"
    inc = Path(fmpy.__file__).parent / "c-code"
    subprocess.run(["cc", "-O1", "-I", str(inc), str(HERE / "c_host" / "fmi2_host.c"),
                    "-o", str(host), "-ldl"], check=True)
    unzip = tmp_path / "plant"
    zipfile.ZipFile(plant_fmu).extractall(unzip)
    md = read_model_description(plant_fmu)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    s = static_equilibrium(flexarm.FlexibleArm(flexarm.ArmParams()), [0.55, -0.55])
    tau = s.tau + [0.3, -0.1]                       # the arm moves: a real check
    outs = ["theta[1]", "theta[2]", "delta[1]", "p[1]", "p[2]", "energy"]

    env_lines = subprocess.run([sys.executable, "-m", "orchestrator", "fmu-env"],
                               capture_output=True, text=True, check=True).stdout
    env = {"PATH": "/usr/bin:/bin"}                 # nothing inherited from this Python
    for line in env_lines.splitlines():
        if line.startswith("export "):
            key, value = line[len("export "):].split("=", 1)
            env[key] = value
    args = [str(host), str(unzip), md.coSimulation.modelIdentifier, md.guid, "0.001", "200",
            f"{vr['tau[1]']}={float(tau[0])!r}", f"{vr['tau[2]']}={float(tau[1])!r}", "--",
            *(str(vr[n]) for n in outs)]
    res = subprocess.run(args, env=env, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    got = np.array([float(x) for x in res.stdout.split()])

    fmu = FmuInstance(plant_fmu, "fmpy", [])
    fmu.slave.setupExperiment(startTime=0.0)
    fmu.slave.enterInitializationMode()
    fmu.slave.exitInitializationMode()
    fmu.slave.setReal([vr["tau[1]"], vr["tau[2]"]], list(tau))
    for k in range(200):
        fmu.slave.doStep(k * 1e-3, 1e-3)
    ref = np.array(fmu.slave.getReal([vr[n] for n in outs]))
    fmu.free()
    assert abs(got[0] - s.theta[0]) > 1e-4          # it moved
    np.testing.assert_array_equal(got, ref)
