"""The native code under AddressSanitizer and UndefinedBehaviorSanitizer: both FMUs with
their native FMI layer and flexarm's kernel recompiled with
``-fsanitize=address,undefined``, driven by a C host built the same way, through the
whole misuse suite and a fuzz of random call sequences (fixed seeds).  Every process
must end normally with no sanitizer report; the misuse cases must give their statuses.
"""
from __future__ import annotations

import json
import random
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from test_fmi_misuse import CASES, _applies, _body, _split

pytestmark = pytest.mark.integration

HERE = Path(__file__).resolve().parent
SAN = ["-fsanitize=address,undefined", "-fno-sanitize-recover=undefined",
       "-fno-omit-frame-pointer", "-g", "-O1"]
ENV = {"PATH": "/usr/bin:/bin",
       # the interpreter is never finalized: what it holds at exit is not a leak
       "ASAN_OPTIONS": "detect_leaks=0:halt_on_error=1:exitcode=97",
       "UBSAN_OPTIONS": "print_stacktrace=1:halt_on_error=1:exitcode=98"}
REPORTS = ("ERROR: AddressSanitizer", "runtime error:", "ERROR: UndefinedBehavior")


def _cc_supports_sanitizers(tmp):
    src = tmp / "probe.c"
    src.write_text("int main(void) { return 0; }\n")
    res = subprocess.run(["cc", *SAN, str(src), "-o", str(tmp / "probe")],
                         capture_output=True)
    return res.returncode == 0


@pytest.fixture(scope="module")
def sanitized(plant_fmu, controller_fmu, tmp_path_factory):
    """kind -> (folder, model, GUID, name -> vr), host binary: the FMUs unzipped with
    their native libraries rebuilt under the sanitizers, and a sanitized C host."""
    if shutil.which("cc") is None or not sys.platform.startswith("linux"):
        pytest.skip("needs a C compiler on Linux")
    base = tmp_path_factory.mktemp("san")
    if not _cc_supports_sanitizers(base):
        pytest.skip("the C compiler has no AddressSanitizer/UBSan runtime")
    import fmpy
    from fmpy import read_model_description

    from flexarm import _ckernel
    from flexarm_fmi.build import compile_native

    inc = Path(fmpy.__file__).parent / "c-code"
    host = base / "fmi2_host_san"
    subprocess.run(["cc", *SAN, "-Wall", "-I", str(inc), str(HERE / "c_host/fmi2_host.c"),
                    "-o", str(host), "-ldl", "-lm"], check=True)
    out = {}
    for kind, path in (("plant", plant_fmu), ("controller", controller_fmu)):
        d = base / kind
        zipfile.ZipFile(path).extractall(d)
        md = read_model_description(path)
        model = md.coSimulation.modelIdentifier
        req = json.loads((d / "resources" / "requirements.json").read_text())
        compile_native(d / "binaries" / "linux64", model, req["load"][-1], model, md.guid,
                       extra_cflags=SAN)
        lib = next((d / "resources" / req["load"][0] / "_lib").glob("*.so"))
        subprocess.run(["cc", *SAN, "-std=c99", "-shared", "-fPIC",
                        str(Path(_ckernel.__file__).with_name("_kernel.c")), "-o", str(lib),
                        "-lm"], check=True)
        out[kind] = (str(d), model, md.guid, {v.name: v.valueReference
                                             for v in md.modelVariables})
    return out, str(host)


def _run(host, fmu, script):
    d, model, guid, _ = fmu
    return subprocess.run([host, d, model, guid], input=script, capture_output=True,
                          text=True, timeout=900, env=ENV)


def _clean(res):
    found = [r for r in REPORTS if r in res.stderr]
    assert res.returncode == 0 and not found, res.stderr[-6000:]


@pytest.mark.parametrize("kind", ["plant", "controller"])
def test_misuse_suite_under_sanitizers(kind, sanitized, tmp_path):
    """Every misuse case of tests/test_fmi_misuse.py in one sanitized process per FMU
    (the cases about a process's first instantiation too): the statuses of the normal
    build, no sanitizer report."""
    fmus, host = sanitized
    fmu = fmus[kind]
    other = "controller" if kind == "plant" else "plant"
    saved = {}
    for k in (kind, other):               # states to load, from the sanitized build
        f = tmp_path / f"{k}.state"
        res = _run(host, fmus[k], f"inst\nsetup 0\nenter\nexit\nstep 0 0.004\ngets\nser\n"
                   f"save {f}\n")
        _clean(res)
        saved[k] = str(f)
    states = {kind: saved[kind], other: saved[other]}
    script = "".join(f"case {cid}\n" + _body(sc, kind, fmu, states)
                     for cid, which, sc, _, _ in CASES if kind in _applies(which))
    res = _run(host, fmu, script)
    _clean(res)
    got = _split(res.stdout, res.stderr)
    wrong = [f"{cid}: {got[cid][0]} != {exp}" for cid, which, _, exp, _ in CASES
             if kind in _applies(which) and got[cid][0] != exp]
    assert not wrong, "\n".join(wrong)


def _fuzz_script(rng, fmu, n_calls):
    vr = fmu[3]
    names = list(vr)
    reals = ["0", "1", "-1", "0.001", "0.005", "1e-12", "1e300", "-1e300", "nan", "inf",
             "-inf", "5e-324", "0.5", "100"]
    cmds = []
    t = 0.0
    for _ in range(n_calls):
        c = rng.choice(["inst", "inst", "setup", "enter", "exit", "step", "step", "step",
                        "term", "reset", "free", "setr", "seti", "setb", "getr", "geti",
                        "getb", "gets", "sets", "frees", "frees_stale", "sets_bogus", "ser",
                        "deser", "mangle", "rstatus", "inst_guid", "inst_uri"])
        if c == "setup":
            cmds.append(f"setup {rng.choice(['0', '1', 'nan', '-5'])}")
        elif c == "step":
            h = rng.choice(["0.001", "0.005", "0.0003", "0", "-1", "nan", "1e7"])
            if rng.random() < 0.8:
                cmds.append(f"step {t!r} {h}")
                try:
                    t += float(h) if float(h) > 0 and float(h) < 1 else 0.0
                except ValueError:
                    pass
            else:
                cmds.append(f"step {rng.choice(reals)} {h}")
        elif c in ("setr", "seti", "setb"):
            v = vr[rng.choice(names)] if rng.random() < 0.9 else rng.choice([99999, 4294967295])
            x = rng.choice(reals) if c == "setr" else rng.choice(["0", "1", "2", "-3", "7"])
            cmds.append(f"{c} {v} {x}")
        elif c in ("getr", "geti", "getb"):
            k = rng.randint(1, 5)
            cmds.append(c + "".join(f" {vr[rng.choice(names)]}" for _ in range(k)))
        elif c == "mangle":
            how = rng.choice(["flip", "truncate", "empty", "grow", "garbage",
                              f"forge_f64 {rng.randint(0, 400)} {rng.choice(reals)}",
                              f"forge_i32 {rng.randint(0, 400)} {rng.randint(-5, 10**8)}"])
            cmds.append(f"mangle {how}")
        elif c == "inst_guid":
            cmds.append("inst_guid {0000}")
        elif c == "inst_uri":
            cmds.append("inst_uri file:///nonexistent")
        else:
            cmds.append(c)
        if c in ("inst", "reset"):
            t = 0.0
    return "\n".join(cmds) + "\n"


@pytest.mark.parametrize("kind", ["plant", "controller"])
def test_random_call_sequences_under_sanitizers(kind, sanitized):
    """40 random sequences of 40 calls each (any call in any state, bad references,
    non-finite values, damaged and forged states), one sanitized process per FMU: it
    ends normally, with no sanitizer report, and no call crashes."""
    fmus, host = sanitized
    fmu = fmus[kind]
    rng = random.Random(24 if kind == "plant" else 42)
    script = "".join(f"case fuzz{i}\n" + _fuzz_script(rng, fmu, 40) for i in range(40))
    res = _run(host, fmu, script)
    _clean(res)
    assert res.stdout.count("case 0 fuzz") == 40, res.stdout[-2000:]
