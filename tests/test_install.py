"""The package installed like any other: a wheel built from this checkout, installed
(not editable) into a fresh virtual environment, runs case 1 from a temporary folder
with the FMUs built into the user cache, and the flexarm console script works."""
import json
import os
import subprocess
import zipfile
import sys
import sysconfig
from pathlib import Path

import pytest

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[1]


def test_wheel_installs_and_runs_case1_from_anywhere(tmp_path):
    wheels = tmp_path / "wheels"
    res = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w",
                          str(wheels), str(ROOT)], capture_output=True, text=True,
                         timeout=600)
    assert res.returncode == 0, res.stderr
    wheel = next(wheels.glob("flexarm-*.whl"))
    with zipfile.ZipFile(wheel) as z:                 # the licence travels with it
        meta = z.read(next(n for n in z.namelist() if n.endswith(".dist-info/METADATA")))
        assert b"License-Expression: MIT" in meta
        assert any(n.endswith("licenses/LICENSE") for n in z.namelist())
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=300)
    py = venv / "bin" / "python"
    # the dependencies come from this environment (no network needed); flexarm itself
    # only from the wheel
    site = Path(subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig."
                                "get_paths()['purelib'])"], capture_output=True, text=True,
                               check=True).stdout.strip())
    deps = sysconfig.get_paths()["purelib"]
    (site / "_deps_from_test_env.pth").write_text(deps + "\n")
    subprocess.run([str(py), "-m", "pip", "install", "--no-deps", "-q", str(wheel)],
                   check=True, timeout=300)
    run_dir = tmp_path / "elsewhere"
    run_dir.mkdir()
    env = {"PATH": f"{venv / 'bin'}:/usr/bin:/bin", "HOME": str(tmp_path / "home"),
           "FLEXARM_CACHE": str(tmp_path / "cache")}
    where = subprocess.run([str(py), "-c", "import flexarm, flexarm_fmi, orchestrator; "
                            "print(flexarm.__file__, flexarm_fmi.__file__, "
                            "orchestrator.__file__)"], cwd=run_dir, env=env,
                           capture_output=True, text=True, check=True).stdout.split()
    assert all(w.startswith(str(site)) for w in where), where
    res = subprocess.run([str(py), "-m", "orchestrator", "run", "case1", "--t-end", "2",
                          "--out", "c1"], cwd=run_dir, env=env, capture_output=True,
                         text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    s = json.loads((run_dir / "c1" / "summary.json").read_text())
    assert s["completed"] and s["versions"]["flexarm"]
    fmus = list((tmp_path / "cache" / "fmus").glob("*/FlexArmPlant.fmu"))
    assert len(fmus) == 1                              # built into the cache
    res = subprocess.run([str(venv / "bin" / "flexarm"), "export-ssp", "case1"], cwd=run_dir,
                         env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr                # into the user's folder, not the
    assert (run_dir / "flexarm_case1.ssp").is_file()      # cache of FMUs
    assert not list((tmp_path / "cache").rglob("*.ssp"))
    res = subprocess.run([str(venv / "bin" / "flexarm"), "params", "plant"], cwd=run_dir,
                         env=env, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0 and "k_e" in res.stdout, res.stderr
    res = subprocess.run([str(venv / "bin" / "flexarm"), "run", "--set", "plant.EI_1=5"],
                         cwd=run_dir, env=env, capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and "EI[1]" in res.stderr


def test_numpy_fallback_without_a_compiler(tmp_path):
    """No compiler and no prebuilt kernel: the plant takes the numpy path, with a
    warning saying why."""
    code = ("import warnings\n"
            "with warnings.catch_warnings(record=True) as w:\n"
            "    warnings.simplefilter('always')\n"
            "    from flexarm import Plant\n"
            "    p = Plant()\n"
            "print(p.backend, any('compiled kernel unavailable' in str(x.message) for x in w))\n")
    env = dict(os.environ, CC=str(tmp_path / "no-such-cc"), FLEXARM_CACHE=str(tmp_path / "c"))
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=env, timeout=120, cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert res.stdout.split() == ["numpy", "True"]
