"""A self-contained FMU (``build_fmus.py --self-contained``): it carries numpy and scipy
for the build's Python and runs, copied to a fresh folder, in a C host whose Python has
no access to the build environment and in a Python host that has neither numpy nor
scipy; it writes nothing into its resources."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

pytestmark = pytest.mark.integration

HERE = Path(__file__).resolve().parent


@pytest.fixture(scope="module")
def contained(tmp_path_factory):
    """The plant FMU built self-contained, unzipped in a fresh folder:
    (folder, model, GUID, name -> vr, FMU path)."""
    from fmpy import read_model_description

    from flexarm_fmi.build import FMUS, _slave_scripts_dir, build_fmu

    out = tmp_path_factory.mktemp("contained")
    path = build_fmu("FlexArmPlant", _slave_scripts_dir() / FMUS["FlexArmPlant"][0], out,
                     self_contained=True)
    d = tmp_path_factory.mktemp("fresh") / "copied FMU"
    zipfile.ZipFile(path).extractall(d)
    md = read_model_description(str(path))
    return (str(d), md.coSimulation.modelIdentifier, md.guid,
            {v.name: v.valueReference for v in md.modelVariables}, path)


def test_it_records_what_it_carries(contained):
    import numpy
    import scipy

    req = json.loads(Path(contained[0], "resources", "requirements.json").read_text())
    assert req["bundled"] == {"numpy": numpy.__version__, "scipy": scipy.__version__}
    assert req["bundled_abi"] == sys.implementation.cache_tag
    site = Path(contained[0], "resources", "site-packages")
    assert (site / "numpy" / "__init__.py").exists() and (site / "scipy").is_dir()
    assert not list(site.rglob("tests"))


def test_a_c_host_without_the_build_environment(contained, host_binary, run_fmi):
    """FLEXARM_PYTHONPATH points nowhere (not at the build venv): numpy and scipy come
    from the FMU; a run works and the unzipped FMU is unchanged afterwards."""
    before = sorted(str(p) for p in Path(contained[0]).rglob("*"))
    vr = contained[3]
    st, vals, err, rc = run_fmi(host_binary, contained[:4],
                                f"inst\nsetup 0\nenter\nexit\nstep 0 0.01\n"
                                f"getr {vr['theta[1]']}\nterm\nfree\n",
                                env={"PATH": "/usr/bin:/bin",
                                     "FLEXARM_PYTHONPATH": "/nonexistent"})
    assert rc == 0 and st == [0] * 8, err
    assert sorted(str(p) for p in Path(contained[0]).rglob("*")) == before


_BARE = r"""
import ctypes, sys, time
fmu, model, guid, uri = sys.argv[1:5]
lib = ctypes.CDLL(fmu + "/binaries/linux64/" + model + ".so")
LOG = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int,
                       ctypes.c_char_p, ctypes.c_char_p)
log = LOG(lambda *a: print(a[4].decode(), file=sys.stderr))
class CB(ctypes.Structure):
    _fields_ = [("logger", LOG), ("a", ctypes.c_void_p), ("f", ctypes.c_void_p),
                ("s", ctypes.c_void_p), ("e", ctypes.c_void_p)]
cb = CB(log, None, None, None, None)
lib.fmi2Instantiate.restype = ctypes.c_void_p
t0 = time.perf_counter()
c = lib.fmi2Instantiate(b"p", 1, guid.encode(), uri.encode(), ctypes.byref(cb), 0, 1)
assert c, "instantiate failed"
c = ctypes.c_void_p(c)
d = ctypes.c_double
assert lib.fmi2SetupExperiment(c, 0, d(0), d(0), 0, d(0)) == 0
assert lib.fmi2EnterInitializationMode(c) == 0
assert lib.fmi2ExitInitializationMode(c) == 0
assert lib.fmi2DoStep(c, d(0), d(0.01), 1) == 0
import numpy, scipy
print(numpy.__file__)
print(scipy.__file__)
lib.fmi2FreeInstance(c)
"""


def _system_python_without(package):
    """(Debian's /usr/bin/python3, a bare environment) when it is this Python's version
    and cannot import ``package``; else the test is skipped."""
    exe = "/usr/bin/python3"
    if not os.path.exists(exe):
        pytest.skip("no system Python")
    env = {"PATH": "/usr/bin:/bin"}
    probe = subprocess.run([exe, "-c", "import sys; print('%d.%d' % sys.version_info[:2]);"
                            f"import {package}"], capture_output=True, text=True, env=env)
    if probe.stdout.strip() != "%d.%d" % sys.version_info[:2] or probe.returncode == 0:
        pytest.skip(f"needs a system Python of this version without {package}")
    return exe, env


def test_a_python_host_with_neither_numpy_nor_scipy(contained, tmp_path):
    """Debian's /usr/bin/python3 (same version, no numpy): the FMU imports numpy and
    scipy from its resources under their own names, since the host has none."""
    exe, env = _system_python_without("numpy")
    uri = Path(contained[0], "resources").as_uri()
    res = subprocess.run([exe, "-c", _BARE, contained[0], contained[1], contained[2], uri],
                         capture_output=True, text=True, env=env, timeout=300, cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    site = str(Path(contained[0], "resources", "site-packages"))
    paths = res.stdout.split("\n")[:2]
    assert all(p.startswith(site) for p in paths), paths


def test_a_python_host_with_numpy_but_no_scipy(contained, tmp_path):
    """The host of a user with only fmpy installed has numpy (fmpy needs it) but no
    scipy: the FMU uses the host's numpy and its own scipy, after checking that this
    scipy supports the host's numpy (requirements.json's bundled_requires)."""
    import numpy

    exe, env = _system_python_without("scipy")
    only = tmp_path / "only numpy"
    only.mkdir()
    src = Path(numpy.__file__).resolve().parent
    (only / "numpy").symlink_to(src)
    if (src.parent / "numpy.libs").exists():
        (only / "numpy.libs").symlink_to(src.parent / "numpy.libs")
    req = json.loads(Path(contained[0], "resources", "requirements.json").read_text())
    assert "numpy" in req["bundled_requires"]["scipy"]
    uri = Path(contained[0], "resources").as_uri()
    res = subprocess.run([exe, "-c", _BARE, contained[0], contained[1], contained[2], uri],
                         capture_output=True, text=True, env=dict(env, PYTHONPATH=str(only)),
                         timeout=300, cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    np_file, sp_file = res.stdout.split("\n")[:2]
    assert np_file.startswith(str(only)), np_file
    assert sp_file.startswith(str(Path(contained[0], "resources", "site-packages"))), sp_file
