import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from flexarm import ArmParams, FlexibleArm, Plant


@pytest.fixture(scope="session", autouse=True)
def design_cache(tmp_path_factory):
    """The controller FMU's design cache ($FLEXARM_CACHE, inherited by subprocesses) in
    a folder of this session, empty at its start: tests never read the user's cache."""
    old = os.environ.get("FLEXARM_CACHE")
    os.environ["FLEXARM_CACHE"] = str(tmp_path_factory.mktemp("designs"))
    yield Path(os.environ["FLEXARM_CACHE"])
    if old is None:
        os.environ.pop("FLEXARM_CACHE", None)
    else:
        os.environ["FLEXARM_CACHE"] = old


@pytest.fixture(scope="session")
def arm():
    """The paper's arm (section 6) with the default hub-2 inertia split."""
    return FlexibleArm(ArmParams())


@pytest.fixture(scope="session")
def plant(arm):
    return Plant(arm)


def random_states(arm, count, seed=0, defl=0.1):
    """Random (q, dq) pairs over the workspace, deflections up to +-defl m."""
    rng = np.random.default_rng(seed)
    for _ in range(count):
        q = np.r_[rng.uniform(-np.pi, np.pi, 2), rng.uniform(-defl, defl, arm.n_delta)]
        dq = np.r_[rng.uniform(-3, 3, 2), rng.uniform(-1, 1, arm.n_delta)]
        yield q, dq


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory):
    """Both FMUs, built once per session in a subprocess (as a user would)."""
    out = tmp_path_factory.mktemp("fmus")
    root = Path(__file__).resolve().parents[1]
    res = subprocess.run([sys.executable, str(root / "build_fmus.py"), "--out", str(out)],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    return out


@pytest.fixture(scope="session")
def fmu3_dir(tmp_path_factory):
    """Both FMUs as FMI 3.0 (build_fmus.py --fmi 3), built once per session in a
    subprocess; the folder holding fmi3/."""
    out = tmp_path_factory.mktemp("fmus3")
    root = Path(__file__).resolve().parents[1]
    res = subprocess.run([sys.executable, str(root / "build_fmus.py"), "--out", str(out),
                          "--fmi", "3"], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    return out / "fmi3"


@pytest.fixture(scope="session")
def plant_fmu(fmu_dir):
    return str(fmu_dir / "FlexArmPlant.fmu")


@pytest.fixture(scope="session")
def controller_fmu(fmu_dir):
    return str(fmu_dir / "CompositeController.fmu")


HERE = Path(__file__).resolve().parent


def _fmu_names(md):
    """name -> value reference token for the hosts' scripts: FMI 2.0's value reference;
    for FMI 3.0 also each element x[i] / x[i,j] of an array x of N elements as 'VR*N'
    (the whole array: tests/c_host/fmi3_host.c)."""
    out = {v.name: v.valueReference for v in md.modelVariables}
    if md.fmiVersion.startswith("3"):
        for v in md.modelVariables:
            shape = [int(d.start) for d in (v.dimensions or [])]
            if not shape:
                continue
            n = 1
            for k in shape:
                n *= k
            idx = ([f"[{i}]" for i in range(1, shape[0] + 1)] if len(shape) == 1 else
                   [f"[{i},{j}]" for i in range(1, shape[0] + 1)
                    for j in range(1, shape[1] + 1)])
            for ix in idx:
                out[v.name + ix] = f"{v.valueReference}*{n}"
    return out


def compile_c_host(name, out_dir, flags=()):
    """tests/c_host/<name>.c compiled into out_dir (skips without a C compiler on
    Linux); returns the executable's path."""
    if shutil.which("cc") is None or not sys.platform.startswith("linux"):
        pytest.skip("needs a C compiler on Linux")
    import fmpy

    exe = Path(out_dir) / name
    inc = Path(fmpy.__file__).parent / "c-code"
    subprocess.run(["cc", "-O1", "-Wall", *flags, "-I", str(inc),
                    str(HERE / "c_host" / f"{name}.c"), "-o", str(exe), "-ldl", "-lm"],
                   check=True)
    return str(exe)


@pytest.fixture(scope="session")
def host_binary(tmp_path_factory):
    return compile_c_host("fmi2_host", tmp_path_factory.mktemp("host"))


@pytest.fixture(scope="session")
def host3_binary(tmp_path_factory):
    return compile_c_host("fmi3_host", tmp_path_factory.mktemp("host3"))


def _extract(paths, base):
    out = {}
    for kind, path in paths:
        d = base / kind
        zipfile.ZipFile(path).extractall(d)
        from fmpy import read_model_description

        md = read_model_description(path)
        out[kind] = (str(d), md.coSimulation.modelIdentifier, md.guid, _fmu_names(md))
    return out


@pytest.fixture(scope="session")
def extracted(plant_fmu, controller_fmu, tmp_path_factory):
    """kind -> (folder, model identifier, GUID, name -> value reference)."""
    base = tmp_path_factory.mktemp("unzip") / "dir with space #+ é"
    return _extract((("plant", plant_fmu), ("controller", controller_fmu)), base)


@pytest.fixture(scope="session")
def extracted3(fmu3_dir, tmp_path_factory):
    """The FMI 3.0 FMUs: kind -> (folder, model identifier, instantiation token, name ->
    value reference token, see _fmu_names)."""
    base = tmp_path_factory.mktemp("unzip3") / "dir with space #+ é"
    return _extract((("plant", str(fmu3_dir / "FlexArmPlant.fmu")),
                     ("controller", str(fmu3_dir / "CompositeController.fmu"))), base)


def fmi_edition(folder) -> int:
    """3 for an extracted FMI 3.0 FMU (its binaries/<arch>-<os>), else 2."""
    return 3 if any(Path(folder, "binaries").glob("*-*")) else 2


def _run_script(host: str, fmu, script: str, env=None, timeout=120):
    """(statuses, values per line, stderr, exit status) of a script in one process."""
    d, model, guid, _ = fmu
    if host == "fmpy":
        script_py = "fmi3_script.py" if fmi_edition(d) == 3 else "fmi_script.py"
        cmd = [sys.executable, str(HERE / script_py), d, model, guid]
    else:
        cmd = [host, d, model, guid]
        env = env or {"PATH": "/usr/bin:/bin"}           # nothing inherited from Python
    res = subprocess.run(cmd, input=script, capture_output=True, text=True, timeout=timeout,
                         env=env)
    lines = [ln.split() for ln in res.stdout.splitlines()]
    return [int(ln[1]) for ln in lines], [ln[2:] for ln in lines], res.stderr, res.returncode



@pytest.fixture(scope="session")
def run_fmi():
    """run_fmi(host, fmu, script) -> (statuses, values, stderr, exit status): a script of
    FMI calls in a fresh process; host is the C host's path or "fmpy"."""
    return _run_script
