"""The boundary between an FMU and the process that loads it (issue 24): the FMU changes
nothing of its host, writes nothing into its resources, refuses a folder that is not its
own, starts from many threads at once and runs bit-identically in threads and serially,
and a broken Python environment gives NULL with a message instead of ending the host."""
from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

pytestmark = pytest.mark.integration

HERE = Path(__file__).resolve().parent


@pytest.fixture(scope="module")
def threads_binary(tmp_path_factory):
    from conftest import compile_c_host

    return compile_c_host("fmi2_threads", tmp_path_factory.mktemp("threads"), ["-pthread"])


def _fresh(path, tmp_path, name):
    d = tmp_path / name
    zipfile.ZipFile(path).extractall(d)
    from fmpy import read_model_description

    md = read_model_description(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    return str(d), md.coSimulation.modelIdentifier, md.guid, vr


_SNAPSHOT = r"""
import os, signal, sys
def snapshot():
    sigs = {s: signal.getsignal(s) for s in signal.valid_signals()
            if s not in (signal.SIGKILL, signal.SIGSTOP)}
    return (list(sys.path), list(sys.meta_path), list(sys.path_hooks), dict(os.environ),
            sigs, dict(sys.modules), sys.dont_write_bytecode, sys.flags)
import flexarm, numpy, scipy, orchestrator.master, threading
before = snapshot()
from orchestrator.master import CoSimulation
sim = CoSimulation(sys.argv[1], sys.argv[2])
sim.run(0.05)
sim.free()
after = snapshot()
names = ("sys.path", "sys.meta_path", "sys.path_hooks", "os.environ", "signal handlers")
for name, a, b in zip(names, before, after):
    assert a == b, (name, a, b)
mods_a, mods_b = before[5], after[5]
changed = [k for k in mods_a if mods_b.get(k) is not mods_a[k]]
assert not changed, changed
new_top = sorted({k.split(".")[0] for k in mods_b if k not in mods_a})
assert before[6:] == after[6:]
print(" ".join(new_top))
"""


def test_the_fmu_changes_nothing_of_its_host(plant_fmu, controller_fmu):
    """A Python host that imported flexarm: after loading, running and freeing both FMUs
    its sys.path, meta path, path hooks, environment, signal handlers, flags and every
    sys.modules entry it had are the same objects; the new top-level modules are the
    FMUs' own (named with their build tag) and what their code imports (stdlib)."""
    res = subprocess.run([sys.executable, "-c", _SNAPSHOT, plant_fmu, controller_fmu],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    new = res.stdout.split()
    from flexarm_fmi.build import source_tag

    tag = source_tag()
    ours = {f"flexarm_{tag}", f"flexarm_fmi_{tag}", f"FlexArmPlant_{tag}",
            f"CompositeController_{tag}", f"_flexarm_fmi_boot_FlexArmPlant_{tag}",
            f"_flexarm_fmi_boot_CompositeController_{tag}"}
    assert ours <= set(new), new
    assert not [m for m in new if m.startswith("flexarm") and m not in ours], new


def test_nothing_is_written_into_the_resources(plant_fmu, controller_fmu, host_binary,
                                               run_fmi, tmp_path):
    """C host (Python started by the FMU) and fmpy: after a run the unzipped FMU holds
    exactly the files of the archive (no __pycache__)."""
    for host in (host_binary, "fmpy"):
        for path, name in ((plant_fmu, "p"), (controller_fmu, "c")):
            fmu = _fresh(path, tmp_path, f"{name}{len(host)}")
            before = sorted(str(p) for p in Path(fmu[0]).rglob("*"))
            st, _, err, rc = run_fmi(host, fmu, "inst\nsetup 0\nenter\nexit\nstep 0 0.005\n"
                                     "term\nfree\n")
            assert rc == 0 and st == [0] * 7, err
            after = sorted(str(p) for p in Path(fmu[0]).rglob("*"))
            assert after == before, set(after) - set(before)


def test_a_folder_that_is_not_the_fmus_resources_is_refused(plant_fmu, host_binary,
                                                            run_fmi, tmp_path):
    """Also once the FMU's module is loaded in the process: fmi2Instantiate with an
    fmuResourceLocation that does not exist, or is another folder, returns NULL with a
    message naming the folder; the right one still works afterwards."""
    fmu = _fresh(plant_fmu, tmp_path, "ok")
    other = tmp_path / "empty dir"
    other.mkdir()
    for host in (host_binary, "fmpy"):
        st, _, err, rc = run_fmi(host, fmu, f"inst\nfree\ninst_uri {other.as_uri()}\n"
                                 "inst_uri file:///nonexistent/resources\ninst\nfree\n")
        assert rc == 0 and st == [0, 0, 3, 3, 0, 0], err
        assert "is not the resources folder of this FMU" in err
        assert "empty dir" in err and "/nonexistent/resources" in err


def test_first_instantiation_from_eight_threads_and_concurrent_steps(threads_binary,
                                                                     plant_fmu, tmp_path):
    """A C host: 8 threads make the process's first fmi2Instantiate at once (Python is
    started by one of them), then each steps its own instance 200 times; every thread
    ends with the same outputs, bit for bit, as a run with one thread."""
    d, model, guid, vr = _fresh(plant_fmu, tmp_path, "threads")
    outs = [str(vr[n]) for n in ("theta[1]", "theta[2]", "delta[1]", "p[1]", "p[2]", "energy")]
    args = [threads_binary, d, model, guid]
    tail = ["200", "0.001", str(vr["tau[1]"]), "0.5", *outs]
    env = {"PATH": "/usr/bin:/bin"}
    serial = subprocess.run(args + ["1"] + tail, capture_output=True, text=True,
                            timeout=300, env=env)
    assert serial.returncode == 0, serial.stdout + serial.stderr
    ref = serial.stdout.split("\n")[0]
    for _ in range(3):
        par = subprocess.run(args + ["8"] + tail, capture_output=True, text=True,
                             timeout=300, env=env)
        assert par.returncode == 0, par.stdout + par.stderr
        lines = par.stdout.splitlines()
        assert lines == [ref] * 8, (lines, ref)


_PAIRS = r"""
import sys, threading
import numpy as np
from orchestrator.master import CoSimulation
plant, ctrl, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
def run(out, i):
    sim = CoSimulation(plant, ctrl)
    r = sim.run(0.3)
    out[i] = np.concatenate([r[k] for k in ("plant.p[1]", "plant.p[2]", "plant.f[1]", "controller.tau[1]", "controller.u_f[1]")])
    sim.free()
serial = {}
run(serial, 0)
res = {}
ts = [threading.Thread(target=run, args=(res, i)) for i in range(n)]
for t in ts: t.start()
for t in ts: t.join()
assert len(res) == n
print(all(np.array_equal(res[i], serial[0]) for i in range(n)), serial[0].size)
"""


def test_eight_instance_pairs_stepped_from_eight_threads(plant_fmu, controller_fmu):
    """A Python host: 8 plant/controller pairs, each co-simulated in its own thread at
    once, give results bit-identical to a serial run."""
    res = subprocess.run([sys.executable, "-c", _PAIRS, plant_fmu, controller_fmu, "8"],
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    same, size = res.stdout.split()
    assert same == "True" and int(size) > 100, res.stdout


def _bad_home(host_binary, fmu, home, extra_env=None):
    env = {"PATH": "/usr/bin:/bin", "PYTHONHOME": str(home), **(extra_env or {})}
    res = subprocess.run([host_binary, fmu[0], fmu[1], fmu[2]],
                         input="inst\ninst\n", capture_output=True, text=True, timeout=120,
                         env=env)
    return res


def test_a_bad_python_home_gives_null_and_a_message(host_binary, plant_fmu, tmp_path):
    """PYTHONHOME set to a folder without the standard library (a stale or another
    Python): fmi2Instantiate returns NULL with a message naming the home and what to do,
    twice (nothing cached), and the host process ends normally; FLEXARM_PYTHONHOME set to
    the right home overrides it and the same process instantiates."""
    fmu = _fresh(plant_fmu, tmp_path, "home")
    stale = tmp_path / "old python"
    (stale / "lib").mkdir(parents=True)
    res = _bad_home(host_binary, fmu, stale)
    assert res.returncode == 0, res.stderr
    assert res.stdout.split() == ["inst", "3", "inst", "3"], res.stdout + res.stderr
    assert res.stderr.count("has no standard library of Python 3.") == 2, res.stderr
    assert "old python" in res.stderr and "FLEXARM_PYTHONHOME" in res.stderr
    res = _bad_home(host_binary, fmu, stale, {"FLEXARM_PYTHONHOME": sys.base_prefix})
    assert res.returncode == 0 and res.stdout.split() == ["inst", "0", "inst", "0"], \
        res.stdout + res.stderr
    # fixed in the same process: the next fmi2Instantiate retries and works
    env = {"PATH": "/usr/bin:/bin", "PYTHONHOME": str(stale)}
    script = "inst\nunsetenv PYTHONHOME\ninst\nsetup 0\nenter\nexit\nstep 0 0.001\n"
    res = subprocess.run([host_binary, fmu[0], fmu[1], fmu[2]], input=script,
                         capture_output=True, text=True, timeout=120, env=env)
    assert res.returncode == 0, res.stderr
    assert [int(x) for x in res.stdout.split()[1::2]] == [3, 0, 0, 0, 0, 0, 0], res.stdout


def test_a_missing_libpython_gives_null_and_a_message(host_binary, plant_fmu, tmp_path):
    fmu = _fresh(plant_fmu, tmp_path, "nolib")
    env = {"PATH": "/usr/bin:/bin", "FLEXARM_LIBPYTHON": "/nonexistent/libpython3.11.so"}
    res = subprocess.run([host_binary, fmu[0], fmu[1], fmu[2]], input="inst\n",
                         capture_output=True, text=True, timeout=120, env=env)
    assert res.returncode == 0 and res.stdout.split() == ["inst", "3"], res.stderr
    assert "cannot load libpython '/nonexistent/libpython3.11.so'" in res.stderr


def test_requirements_are_recorded_in_the_fmu(plant_fmu, controller_fmu):
    """resources/requirements.json: what the FMU's Python code needs (the project's
    dependency ranges) and what the build had; the documentation names them too."""
    import json

    import numpy
    import scipy

    for path in (plant_fmu, controller_fmu):
        z = zipfile.ZipFile(path)
        req = json.loads(z.read("resources/requirements.json"))
        assert req["requires"] == {"python": ">=3.11", "numpy": ">=1.26,<3",
                                   "scipy": ">=1.11,<2"}
        assert req["built_with"]["numpy"] == numpy.__version__
        assert req["built_with"]["scipy"] == scipy.__version__
        assert len(req["load"]) == 3
        doc = z.read("documentation/index.html").decode()
        assert "numpy&gt;=1.26,&lt;3" in doc and numpy.__version__ in doc


_BROKEN = r"""
import gc, sys
from fmpy import read_model_description, extract
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
path = sys.argv[1]
md = read_model_description(path)
s = FMU2Slave(guid=md.guid, unzipDirectory=extract(path),
              modelIdentifier=md.coSimulation.modelIdentifier, instanceName="x")
s.instantiate()
s.setupExperiment(startTime=0.0)
s.enterInitializationMode()
s.exitInitializationMode()
slave = next(o for o in gc.get_objects() if type(o).__name__ == "FlexArmPlant"
             and hasattr(o, "fmi_reset"))
def interrupted():
    raise KeyboardInterrupt
def broken():
    raise SystemExit(7)
slave.fmi_reset = interrupted
try:
    s.reset()
    print("reset returned")
except KeyboardInterrupt:
    print("KeyboardInterrupt")
except FMICallException as e:
    print("status", e.status)
slave.fmi_reset = broken
for call in (s.reset, lambda: s.doStep(0.0, 1e-3), lambda: s.getReal([0])):
    try:
        call()
        print("ok")
    except FMICallException as e:
        print("status", e.status)
s.freeInstance()
print("freed")
"""


def test_an_interpreter_failure_under_an_instance_is_fatal(plant_fmu):
    """Ctrl-C while the slave's Python runs: fmi2Error and the KeyboardInterrupt reaches
    the Python host as the call returns (not swallowed as an "internal error"); an
    exception that escapes the slave's error handling (here SystemExit): fmi2Fatal, then
    every call returns fmi2Fatal, and fmi2FreeInstance still frees it."""
    res = subprocess.run([sys.executable, "-c", _BROKEN, plant_fmu], capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    lines = [ln for ln in res.stdout.splitlines() if not ln.startswith("[")]  # fmpy's log
    assert lines == ["KeyboardInterrupt", "status 4", "status 4", "status 4", "freed"], \
        res.stdout + res.stderr
    assert "fmi_reset: interrupted (KeyboardInterrupt): the call did not complete" \
        in res.stdout
    assert "the Python slave failed outside its error handling (7)" in res.stdout


_DROP_BOOT = r"""
import gc, sys
from fmpy import read_model_description, extract
from fmpy.fmi2 import FMU2Slave
path = sys.argv[1]
md = read_model_description(path)
d = extract(path)
def make(name):
    s = FMU2Slave(guid=md.guid, unzipDirectory=d,
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
    s.instantiate()
    return s
keep = make("a")                                   # the library stays loaded
for key in [k for k in sys.modules if k.startswith("_flexarm_fmi_boot_")]:
    del sys.modules[key]                           # a host that restores sys.modules
gc.collect()
junk = [tuple(range(i % 7)) for i in range(200000)]  # reuse of freed memory
second = make("b")
second.setupExperiment(startTime=0.0)
second.enterInitializationMode()
second.exitInitializationMode()
second.doStep(0.0, 1e-3)
print("ok")
"""


def test_a_host_that_drops_the_bootstrap_from_sys_modules(plant_fmu):
    """The layer holds its own reference to the bootstrap: a host that removes it from
    sys.modules (restoring a snapshot) instantiates again without a crash."""
    res = subprocess.run([sys.executable, "-c", _DROP_BOOT, plant_fmu], capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 0 and res.stdout.split()[-1:] == ["ok"], res.stderr


def test_a_python_that_cannot_start_gives_null_and_a_message(host_binary, plant_fmu,
                                                            tmp_path):
    """A PYTHONPATH whose encodings package is broken (another Python's standard
    library): CPython fails while starting; the host gets NULL and the reason, twice
    (the second time saying it cannot be started again in this process), and ends
    normally."""
    fmu = _fresh(plant_fmu, tmp_path, "broken")
    bad = tmp_path / "foreign stdlib" / "encodings"
    bad.mkdir(parents=True)
    (bad / "__init__.py").write_text("raise ImportError('not this Python')\n")
    res = subprocess.run([host_binary, fmu[0], fmu[1], fmu[2]], input="inst\ninst\n",
                         capture_output=True, text=True, timeout=120,
                         env={"PATH": "/usr/bin:/bin", "PYTHONPATH": str(bad.parent)})
    assert res.returncode == 0, res.stderr
    assert res.stdout.split() == ["inst", "3", "inst", "3"], res.stdout + res.stderr
    assert "could not be started" in res.stderr
    assert "cannot be started again in this process" in res.stderr
