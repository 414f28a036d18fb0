"""FMUs that carry what they need: two builds of different sources and the host's own
flexarm in one process, each running its own code."""
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def mars_plant(tmp_path_factory):
    """The plant FMU built from a copy of the sources whose default gravity is Mars's
    (g0 = 3.71 m/s^2): another build, with another source tag."""
    base = tmp_path_factory.mktemp("mars")
    src = base / "src"
    shutil.copytree(ROOT / "fmus", src / "fmus",
                    ignore=shutil.ignore_patterns("__pycache__", "_lib"))
    shutil.copy2(ROOT / "build_fmus.py", src / "build_fmus.py")
    params = src / "fmus/common/flexarm/params.py"
    text = params.read_text()
    assert text.count("g0: float = bounded(9.81") == 1
    params.write_text(text.replace("g0: float = bounded(9.81", "g0: float = bounded(3.71"))
    pkgs = base / "pkgs"
    pkgs.mkdir()
    (pkgs / "flexarm").symlink_to(src / "fmus/common/flexarm")
    (pkgs / "flexarm_fmi").symlink_to(src / "fmus/fmi")
    env = dict(os.environ, PYTHONPATH=str(pkgs))
    out = base / "dist"
    res = subprocess.run([sys.executable, str(src / "build_fmus.py"), "--out", str(out)],
                         capture_output=True, text=True, timeout=600, env=env, cwd=base)
    assert res.returncode == 0, res.stderr
    return str(out / "FlexArmPlant.fmu")


_SCRIPT = r"""
import sys
import numpy as np
import flexarm
from flexarm import ArmParams, FlexibleArm, static_equilibrium
from orchestrator.master import FmuInstance

out = {}
for label, path in (("earth", sys.argv[1]), ("mars", sys.argv[2])):
    fmu = FmuInstance(path, label, [])
    fmu.slave.setupExperiment(startTime=0.0)
    fmu.slave.enterInitializationMode()
    fmu.slave.exitInitializationMode()
    out[label] = fmu.slave.getReal([fmu.vr[n] for n in ("delta[1]", "g0")])
    fmu.slave.doStep(0.0, 1e-3)
    fmu.free()
tags = sorted(n for n in sys.modules if n.startswith("flexarm_") and "." not in n
              and not n.startswith("flexarm_fmi"))
for label, (d1, g0) in out.items():
    ref = static_equilibrium(FlexibleArm(ArmParams(g0=g0)), (0.55, -0.55)).delta[0]
    print(label, g0, d1, ref)
print("tags", len(tags), sys.modules["flexarm"] is flexarm, ArmParams().g0)
"""


def test_two_builds_and_the_hosts_package_in_one_process(plant_fmu, mars_plant):
    """Each FMU starts at its own static equilibrium (its own gravity), equal to the
    host package's reference for that gravity; the process holds both builds' copies
    under their own names, and the host's flexarm is untouched (Earth's gravity)."""
    res = subprocess.run([sys.executable, "-c", _SCRIPT, plant_fmu, mars_plant],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    rows = {ln.split()[0]: ln.split()[1:] for ln in res.stdout.splitlines()}
    for label, g in (("earth", 9.81), ("mars", 3.71)):
        g0, d1, ref = map(float, rows[label])
        assert g0 == g
        assert abs(d1 - ref) <= 1e-12 * max(1.0, abs(ref)), (label, d1, ref)
    assert abs(float(rows["earth"][1]) - float(rows["mars"][1])) > 1e-3   # they differ
    assert rows["tags"] == ["2", "True", "9.81"]
