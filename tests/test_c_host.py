"""A non-Python FMI host runs the plant FMU with nothing prepared: a clean environment
(PATH only), no LD_PRELOAD, no PYTHONHOME or PYTHONPATH; the FMU finds the Python it was
built with.  tests/c_host/fmi2_host.c runs a script of FMI calls (see
tests/test_fmi_misuse.py for the misuse cases); here it must reproduce fmpy exactly, and
the process must return from main normally."""
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import flexarm
from flexarm import static_equilibrium

pytestmark = pytest.mark.integration


def _script(vr, tau, outs, n=200, h=1e-3):
    lines = ["inst", "setup 0", "enter", "exit",
             f"setr {vr['tau[1]']} {float(tau[0])!r}", f"setr {vr['tau[2]']} {float(tau[1])!r}"]
    lines += [f"step {k * h!r} {h!r}" for k in range(n)]
    lines += ["getr " + " ".join(str(vr[o]) for o in outs), "term", "free"]
    return "\n".join(lines) + "\n"


def test_c_host_runs_the_plant_fmu_like_fmpy(host_binary, extracted, run_fmi):
    fmu = extracted["plant"]
    vr = fmu[3]
    s = static_equilibrium(flexarm.FlexibleArm(flexarm.ArmParams()), [0.55, -0.55])
    tau = s.tau + [0.3, -0.1]                       # the arm moves: a real check
    outs = ["theta[1]", "theta[2]", "delta[1]", "p[1]", "p[2]", "energy"]
    script = _script(vr, tau, outs)
    st_c, val_c, err_c, rc_c = run_fmi(host_binary, fmu, script)
    st_py, val_py, err_py, rc_py = run_fmi("fmpy", fmu, script)
    assert rc_c == 0 and rc_py == 0, err_c + err_py
    assert set(st_c) == {0} and st_c == st_py, err_c
    got = np.array([float(x) for x in val_c[-3]])
    ref = np.array([float(x) for x in val_py[-3]])
    assert abs(got[0] - s.theta[0]) > 1e-4          # it moved
    np.testing.assert_array_equal(got, ref)


def test_a_process_with_python_built_in_uses_its_interpreter(tmp_path, extracted):
    """Debian's /usr/bin/python3 contains libpython statically: the FMU must use that
    interpreter and never load a second libpython into the process."""
    exe = "/usr/bin/python3"
    if not os.path.exists(exe):
        pytest.skip("no system Python")
    probe = subprocess.run([exe, "-c", "import sys; print('libpython' in open('/proc/self/"
                            "maps').read(), '%d.%d' % sys.version_info[:2])"],
                           capture_output=True, text=True)
    loaded, version = probe.stdout.split()
    if loaded != "False" or version != f"{sys.version_info[0]}.{sys.version_info[1]}":
        pytest.skip("needs a system Python of this version with libpython built in")
    fmu = extracted["plant"]
    code = (
        "import ctypes, sys\n"
        f"lib = ctypes.CDLL({fmu[0] + '/binaries/linux64/' + fmu[1] + '.so'!r})\n"
        "LOG = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int,"
        " ctypes.c_char_p, ctypes.c_char_p)\n"
        "log = LOG(lambda *a: print(a[4].decode(), file=sys.stderr))\n"
        "class CB(ctypes.Structure):\n"
        "    _fields_ = [('logger', LOG), ('a', ctypes.c_void_p), ('f', ctypes.c_void_p),"
        " ('s', ctypes.c_void_p), ('e', ctypes.c_void_p)]\n"
        "cb = CB(log, None, None, None, None)\n"
        "lib.fmi2Instantiate.restype = ctypes.c_void_p\n"
        f"uri = {Path(fmu[0], 'resources').as_uri()!r}.encode()\n"
        f"c = lib.fmi2Instantiate(b'p', 1, {fmu[2]!r}.encode(), uri, ctypes.byref(cb), 0, 1)\n"
        "assert c, 'instantiate failed'\n"
        "c = ctypes.c_void_p(c)\n"
        "assert lib.fmi2SetupExperiment(c, 0, ctypes.c_double(0), ctypes.c_double(0), 0,"
        " ctypes.c_double(0)) == 0\n"
        "assert lib.fmi2EnterInitializationMode(c) == 0\n"
        "assert lib.fmi2ExitInitializationMode(c) == 0\n"
        "assert lib.fmi2DoStep(c, ctypes.c_double(0), ctypes.c_double(0.01), 1) == 0\n"
        "maps = open('/proc/self/maps').read()\n"
        "print('libpython' in maps, 'numpy' in sys.modules)\n"
        "lib.fmi2FreeInstance(c)\n")
    # without numpy in that Python: NULL and a message naming numpy and what to do (the
    # FMU does not reach into the build's environment behind a Python host's back)
    env = {"PATH": "/usr/bin:/bin"}
    bare = subprocess.run([exe, "-c", "import numpy"], capture_output=True, env=env)
    if bare.returncode != 0:
        res = subprocess.run([exe, "-c", code], capture_output=True, text=True, env=env,
                             timeout=120, cwd=tmp_path)
        assert res.returncode != 0 and "instantiate failed" in res.stderr
        assert "numpy is not importable in /usr/bin/python3 (Python 3." in res.stderr
        assert "this FMU needs numpy>=1.26,<3 (built and tested with numpy " in res.stderr
        assert "install it into the environment of the Python that runs this host" \
            in res.stderr, res.stderr
    # numpy and scipy of this environment (same Python version, same ABI) on PYTHONPATH
    import numpy
    site = str(Path(numpy.__file__).resolve().parents[1])
    res = subprocess.run([exe, "-c", code], capture_output=True, text=True,
                         env=dict(env, PYTHONPATH=site), timeout=120, cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert res.stdout.split() == ["False", "True"], res.stdout + res.stderr
