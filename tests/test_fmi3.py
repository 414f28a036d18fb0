"""The FMI 3.0 edition of both FMUs (build_fmus.py --fmi 3): built from the same variable
tables and slaves as FMI 2.0, valid for fmpy, its arrays and clock as declared, results
bit-identical to FMI 2.0 under the orchestrator's master, the controller's clock in
Event Mode equal to its internal sampling, and fmusim (Reference-FMUs, when installed:
$FLEXARM_FMUSIM, fmusim on PATH or /work/tools/fmusim/fmusim) running both FMUs clean
with the same results as fmpy.  The misuse cases against the FMI 3.0 builds are in
tests/test_fmi_misuse.py."""
from __future__ import annotations

import csv
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest

from flexarm_fmi import tables
from flexarm_fmi.build import declared_min
from flexarm_fmi.variables import fmi3_variables

HERE = Path(__file__).resolve().parent


def _md(path):
    return ET.fromstring(zipfile.ZipFile(path).read("modelDescription.xml"))


def test_fmi3_variables_group_the_tables_into_arrays():
    """The FMI 3.0 variables of the tables: the vectors and matrices the issue names
    are arrays (row-major), the rest scalars; every scalar of a table in exactly one."""
    for table in (tables.PLANT_TABLE, tables.CONTROLLER_TABLE):
        v3 = fmi3_variables(table)
        covered = [i for v in v3 for i in range(v.first, v.first + v.size)]
        assert covered == list(range(len(table)))
    plant = {v.name: v.shape for v in fmi3_variables(tables.PLANT_TABLE)}
    ctrl = {v.name: v.shape for v in fmi3_variables(tables.CONTROLLER_TABLE)}
    for name, shape in (("tau", (2,)), ("theta", (2,)), ("delta", (4,)), ("p", (2,)),
                        ("f", (2,)), ("l", (2,)), ("rho", (2,)), ("EI", (2,)), ("D", (4,)),
                        ("m_h", (2,)), ("J_h", (2,)), ("f_ext", (2,)), ("k", (4,))):
        assert plant[name] == shape, name
    assert ctrl["K1"] == ctrl["K2"] == (2, 4) and ctrl["tau"] == (2,)
    assert plant["k_e"] == () and ctrl["scheme"] == ()
    k1 = next(v for v in fmi3_variables(tables.CONTROLLER_TABLE) if v.name == "K1")
    names = [tables.CONTROLLER_TABLE[i].name for i in range(k1.first, k1.first + 8)]
    assert names == [f"K1[{i},{j}]" for i in (1, 2) for j in (1, 2, 3, 4)]   # row-major


def test_a_run_that_cannot_be_one_array_is_refused():
    """An FMI 3.0 array has one range, unit and causality: elements that differ, or that
    are out of order, are refused with the element named."""
    from flexarm_fmi.variables import Var

    ok = (Var("x[1]", "parameter", 0.0, "", min=0.0), Var("x[2]", "parameter", 0.0, "",
                                                          min=0.0))
    assert [v.shape for v in fmi3_variables(ok)] == [(2,)]
    with pytest.raises(ValueError, match="x\\[2\\]: the elements of x differ"):
        fmi3_variables((ok[0], Var("x[2]", "parameter", 0.0, "", min=1.0)))
    with pytest.raises(ValueError, match="row-major"):
        fmi3_variables((ok[1], ok[0]))


@pytest.mark.integration
def test_fmpy_validates_the_fmi3_fmus(fmu3_dir):
    from fmpy.validation import validate_fmu

    for name in ("FlexArmPlant", "CompositeController"):
        assert validate_fmu(str(fmu3_dir / f"{name}.fmu")) == [], name


@pytest.mark.integration
@pytest.mark.parametrize("model,table", [("FlexArmPlant", tables.PLANT_TABLE),
                                         ("CompositeController", tables.CONTROLLER_TABLE)])
def test_the_fmi3_model_description_is_the_table(model, table, fmu3_dir, fmu_dir):
    """Types, arrays (<Dimension>), units, ranges, starts and causalities of the FMI 3.0
    model description are those of the table (and of the FMI 2.0 description); the
    controller's clock is a periodic time-based input Clock whose interval is T_s, and
    its outputs are clocked by it."""
    root = _md(fmu3_dir / f"{model}.fmu")
    assert root.get("fmiVersion") == "3.0"
    cs = root.find("CoSimulation")
    assert cs.get("hasEventMode") == ("true" if model == "CompositeController" else "false")
    assert cs.get("canGetAndSetFMUState") == cs.get("canSerializeFMUState") == "true"
    mv = {el.get("name"): el for el in root.find("ModelVariables")}
    assert mv["time"].get("causality") == "independent"
    types = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}
    v2 = {sv.get("name"): sv for sv in _md(fmu_dir / f"{model}.fmu").iter("ScalarVariable")}
    for v in fmi3_variables(table):
        el = mv[v.name]
        assert el.tag == types[v.var.type] and int(el.get("valueReference")) == v.first
        assert [int(d.get("start")) for d in el.findall("Dimension")] == list(v.shape)
        assert el.get("causality") == v.var.causality
        first = v2[table[v.first].name][0]           # the FMI 2.0 element's type element
        for attr in ("unit", "min", "max"):
            assert el.get(attr) == first.get(attr), (v.name, attr)
        if v.var.min is not None and v.var.type == "Real":
            assert float(el.get("min")) == declared_min(v.var)
        if el.get("start") is not None:
            starts = [table[i].start for i in range(v.first, v.first + v.size)]
            got = el.get("start").split()
            assert len(got) == v.size
            if v.var.type == "Real":
                assert [float(x) for x in got] == [float(x) for x in starts], v.name
    clocks = [el for el in root.find("ModelVariables") if el.tag == "Clock"]
    if model == "CompositeController":
        (clock,) = clocks
        assert (clock.get("causality"), clock.get("intervalVariability")) == ("input", "fixed")
        for name in ("tau", "u_s", "u_f", "p_d", "f_d", "p"):
            assert mv[name].get("clocks") == clock.get("valueReference"), name
        assert mv["theta"].get("clocks") is None
    else:
        assert clocks == []


def _cosim(fmu_dir, case, t_end):
    from orchestrator.master import CoSimulation
    from orchestrator.scenarios import scenario

    p, c = scenario(case)
    with CoSimulation(str(fmu_dir / "FlexArmPlant.fmu"),
                      str(fmu_dir / "CompositeController.fmu"), p, c) as sim:
        return sim.run(t_end)


@pytest.mark.integration
@pytest.mark.parametrize("case", ["case1", "case2"])
def test_case_studies_through_fmi3_are_bit_identical_to_fmi2(case, fmu_dir, fmu3_dir):
    """Case 1 and case 2 (10 s) through the FMI 3.0 FMUs under fmpy's FMU3Slave in the
    orchestrator's master: every recorded column equal to the FMI 2.0 run's to the bit."""
    a, b = _cosim(fmu_dir, case, 10.0), _cosim(fmu3_dir, case, 10.0)
    assert a.error is None and b.error is None, (a.error, b.error)
    assert sorted(a.columns) == sorted(b.columns) and len(a.time) == 2001
    for k in a.columns:
        np.testing.assert_array_equal(a.columns[k], b.columns[k], err_msg=k)
    assert abs(a.columns["plant.f[1]"][-1] - 5.0) < 0.05      # it is the case study


def _controller_run(path, event_mode, n=40, T_s=0.005):
    """The controller alone through fmpy's FMU3Slave for n samples with fixed inputs
    (the arm at rest at its static start pressing nothing): tau, u_s after each sample.
    With Event Mode: fmi3DoStep to each tick, then Event Mode there (fmi3SetClock,
    fmi3UpdateDiscreteStates), outputs read after it; without: fmi3DoStep over
    [t_k, t_k + T_s) samples at t_k, outputs read after it."""
    from fmpy import extract, read_model_description
    from fmpy.fmi3 import FMU3Slave

    md = read_model_description(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    d = extract(path)
    s = FMU3Slave(guid=md.guid, unzipDirectory=d, modelIdentifier="CompositeController",
                  instanceName="c")
    s.instantiate(eventModeUsed=event_mode)
    s.setFloat64([vr["theta"], vr["delta"]], [-1.398046558002748, 1.440752447531136,
                                              -0.08915410065351118, 0.002326681614621658,
                                              -0.007918261182003561, -0.0001069248852432206])
    s.enterInitializationMode(startTime=0.0)
    s.exitInitializationMode()
    out, flags = [], []
    try:
        for k in range(n):
            if event_mode:
                if k:
                    s.enterEventMode()
                s.setClock([vr["sample"]], [True])
                s.updateDiscreteStates()
                s.enterStepMode()
                out.append(s.getFloat64([vr["tau"], vr["u_s"]], nValues=4))
                flags.append(s.doStep(k * T_s, T_s)[0])
            else:
                s.doStep(k * T_s, T_s)
                out.append(s.getFloat64([vr["tau"], vr["u_s"]], nValues=4))
    finally:
        s.terminate()
        s.freeInstance()
        shutil.rmtree(d, ignore_errors=True)
    return np.array(out), flags


@pytest.mark.integration
def test_the_clock_in_event_mode_equals_internal_sampling(fmu3_dir):
    """The controller's samples taken in Event Mode at the ticks (eventModeUsed, as
    fmusim) equal those fmi3DoStep takes internally (eventModeUsed false, as fmpy's
    simulate_fmu and the orchestrator) to the bit; every step that ends on a tick asks
    for Event Mode."""
    path = str(fmu3_dir / "CompositeController.fmu")
    em, flags = _controller_run(path, True)
    inner, _ = _controller_run(path, False)
    assert all(flags) and len(flags) == 40
    np.testing.assert_array_equal(em, inner)
    assert np.ptp(em[:, 2]) > 0 and np.all(np.abs(em[:, :2]) < 20)   # the law works


@pytest.mark.integration
def test_event_mode_without_the_compiled_law_is_refused(fmu3_dir):
    """With the kernel off (FLEXARM_KERNEL=python) the controller has no native sampler
    for the clock's ticks: eventModeUsed = true is refused at fmi3ExitInitializationMode
    with fmi3Error and a message (it returned OK and took no sample at the ticks, found by
    review); eventModeUsed = false still samples inside fmi3DoStep."""
    code = (
        "import sys\n"
        "sys.path.insert(0, sys.argv[2])\n"
        "from test_fmi3 import _controller_run\n"
        "from fmpy.fmi1 import FMICallException\n"
        "out, _ = _controller_run(sys.argv[1], False, n=3)\n"
        "assert abs(out[-1][0]) > 0, out\n"
        "try:\n"
        "    _controller_run(sys.argv[1], True, n=3)\n"
        "except FMICallException as exc:\n"
        "    print('refused', exc.status)\n")
    env = dict(os.environ, FLEXARM_KERNEL="python")
    res = subprocess.run([sys.executable, "-c", code, str(fmu3_dir / "CompositeController.fmu"),
                          str(Path(__file__).parent)], capture_output=True, text=True,
                         timeout=300, env=env)
    assert res.returncode == 0, res.stderr
    assert "refused 3" in res.stdout, res.stdout + res.stderr


def _fmusim():
    for cand in (os.environ.get("FLEXARM_FMUSIM"), shutil.which("fmusim"),
                 "/work/tools/fmusim/fmusim"):
        if cand and os.access(cand, os.X_OK):
            return cand
    pytest.skip("fmusim (Reference-FMUs) is not installed")


def _read_csv(path):
    """fmusim's output: time, then each variable's elements (space-separated)."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    head, data = rows[0], rows[1:]
    return head, [[float(x) for cell in r for x in cell.split()] for r in data]


@pytest.mark.integration
def test_fmusim_runs_the_fmi3_plant_like_fmpy(fmu3_dir, tmp_path):
    """fmusim (a C host) runs the plant FMU alone clean (exit 0, no warning or error in
    its log) and its outputs equal fmpy's FMU3Slave run of the same steps to the bit
    (as fmusim prints them: 16 significant digits)."""
    from fmpy import extract, read_model_description
    from fmpy.fmi3 import FMU3Slave

    exe, fmu = _fmusim(), str(fmu3_dir / "FlexArmPlant.fmu")
    out = tmp_path / "plant.csv"
    res = subprocess.run([exe, "--interface-type", "cs", "--stop-time", "0.5",
                          "--output-interval", "0.001", "--log-level", "warning",
                          "--output-file", str(out), fmu], capture_output=True, text=True,
                         timeout=300, env={"PATH": "/usr/bin:/bin"})
    assert res.returncode == 0 and not res.stdout.strip() and not res.stderr.strip(), \
        res.stdout + res.stderr
    head, rows = _read_csv(out)
    md = read_model_description(fmu)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    outs = [h for h in head[1:]]
    d = extract(fmu)
    s = FMU3Slave(guid=md.guid, unzipDirectory=d, modelIdentifier="FlexArmPlant",
                  instanceName="p")
    s.instantiate()
    s.enterInitializationMode(startTime=0.0, stopTime=0.5)
    s.exitInitializationMode()
    n_values = len(rows[0]) - 1
    ref = []
    for k in range(len(rows)):
        if k:                            # fmusim's grid: t_k = k 0.001, h = t_k+1 - t_k
            s.doStep((k - 1) * 0.001, k * 0.001 - (k - 1) * 0.001)
        ref.append(s.getFloat64([vr[o] for o in outs], nValues=n_values))
    s.terminate()
    s.freeInstance()
    shutil.rmtree(d, ignore_errors=True)
    got = np.array([r[1:] for r in rows])
    assert len(rows) == 501 and np.ptp(got[:, 0]) > 1e-3      # the arm moves (gravity)
    # fmusim writes 16 significant digits: fmpy's values so printed, to the bit
    np.testing.assert_array_equal(got, np.array([[float(f"{x:.16g}") for x in r]
                                                 for r in ref]))


@pytest.mark.integration
def test_fmusim_runs_the_fmi3_controller_with_and_without_event_mode(fmu3_dir, tmp_path):
    """fmusim runs the controller alone clean with --event-mode-used (the samples taken
    in Event Mode at the ticks: fmusim enters it when fmi3DoStep asks, without
    fmi3SetClock) and without (fmi3DoStep samples internally); the values of each
    sample are the same: with Event Mode fmusim records the sample of t_k after the
    event at t_k, without it at t_k+1 (after the step that took it)."""
    exe, fmu = _fmusim(), str(fmu3_dir / "CompositeController.fmu")
    got = {}
    for em in (False, True):
        out = tmp_path / f"ctl{int(em)}.csv"
        res = subprocess.run([exe, "--interface-type", "cs", "--stop-time", "0.2",
                              "--output-interval", "0.005", "--log-level", "warning",
                              "--output-file", str(out), *(["--event-mode-used"] * em), fmu],
                             capture_output=True, text=True, timeout=300,
                             env={"PATH": "/usr/bin:/bin"})
        assert res.returncode == 0 and not res.stdout.strip() and not res.stderr.strip(), \
            res.stdout + res.stderr
        got[em] = _read_csv(out)[1]
    plain = np.array(got[False])
    em = np.array(got[True])
    # with Event Mode: t_0, then (before, after) the event at each t_k
    after = np.array([em[0]] + [em[i] for i in range(2, len(em), 2)])
    assert len(plain) == 41 and len(after) == 41
    np.testing.assert_array_equal(after[:-1, 1:], plain[1:, 1:])
    assert np.ptp(plain[:, 3]) > 0                         # u_s changes: samples happen


@pytest.mark.integration
def test_fmpy_simulate_fmu_samples_the_same_with_and_without_event_mode(fmu3_dir):
    """fmpy's simulate_fmu on the controller FMU alone: with use_event_mode (Event Mode
    at every tick the FMU asks for, fmi3UpdateDiscreteStates takes the sample) and
    without (the default: fmi3DoStep samples internally) the samples are the same; with
    Event Mode fmpy records each tick twice (before and after the event), the sample of
    t_k after the event at t_k, without it at t_k+1."""
    from fmpy import simulate_fmu

    path = str(fmu3_dir / "CompositeController.fmu")
    plain = simulate_fmu(path, stop_time=0.1, output_interval=0.005, output=["u_s"])
    em = simulate_fmu(path, stop_time=0.1, output_interval=0.005, output=["u_s"],
                      use_event_mode=True)
    u_plain = np.array([list(r[1]) for r in plain])
    u_em = np.array([list(r[1]) for r in em])
    after = np.array([u_em[0]] + [u_em[i] for i in range(2, len(u_em), 2)])
    assert len(u_plain) == len(after) == 21
    np.testing.assert_array_equal(after[:-1], u_plain[1:])
    assert np.ptp(u_plain[:, 0]) > 0


def _cli(args, cwd, fmu_dir):
    env = dict(os.environ, FLEXARM_FMU_DIR=str(fmu_dir))
    return subprocess.run([sys.executable, "-m", "orchestrator", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)


@pytest.mark.integration
def test_ssp_export_carries_the_fmi3_fmus(fmu3_dir, tmp_path):
    """export-ssp --fmi 3: the SSP 1.0 file passes fmpy's schema check and carries the
    FMI 3.0 FMUs, connected by their array variables (5 measurements + the torque),
    an array element's parameter binding under the element's name."""
    from fmpy.ssp.ssd import read_ssd

    out = tmp_path / "case1.ssp"
    res = _cli(["export-ssp", "case1", "--fmi", "3", "--out", str(out),
                "--set", "controller.p_goal[2]=-0.36"], tmp_path, fmu3_dir.parent)
    assert res.returncode == 0, res.stderr
    ssd = read_ssd(str(out), validate=True)
    assert [c.name for c in ssd.system.elements] == ["plant", "controller"]
    assert sorted(c.endConnector for c in ssd.system.connections) == \
        ["ddelta", "delta", "dtheta", "f", "tau", "theta"]
    with zipfile.ZipFile(out) as z:
        text = z.read("SystemStructure.ssd").decode()
        for name in ("FlexArmPlant", "CompositeController"):
            fmu = zipfile.ZipFile(z.open(f"resources/{name}.fmu"))
            assert b'fmiVersion="3.0"' in fmu.read("modelDescription.xml")
    assert 'name="p_goal[2]"' in text and "ssc:Float64" not in text


def test_docs_hold_the_fmi3_calls_table():
    """docs/fmi.md's FMI 3.0 table of calls and states is the one fmi2_calls.h holds."""
    import re

    from flexarm_fmi.build import calls_table

    doc = (HERE.parent / "docs" / "fmi.md").read_text(encoding="utf-8")
    m = re.search(r"<!-- calls table 3: flexarm_fmi.build.calls_table\(3\) -->\n(.*?)\n"
                  r"<!-- end calls table 3 -->", doc, re.S)
    assert m and m.group(1) == calls_table(3)
