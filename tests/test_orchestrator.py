"""The orchestrator: co-simulation through the FMUs against the in-process loop and the
high-accuracy reference, the case studies' physics, outputs and CLI errors."""
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from orchestrator.master import CoSimulation
from orchestrator.reference import build_inprocess, run_high_accuracy, run_inprocess
from orchestrator.scenarios import scenario

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[1]


def _cli(args, cwd, fmu_dir, timeout=300):
    env = dict(os.environ, FLEXARM_FMU_DIR=str(fmu_dir))
    return subprocess.run([sys.executable, "-m", "orchestrator", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def case1_runs(plant_fmu, controller_fmu):
    p, c = scenario("case1")
    with CoSimulation(plant_fmu, controller_fmu, p, c) as sim:
        co = sim.run(10.0)
    plant, ctrl, x0, pv, _ = build_inprocess(p, c)
    ref = run_inprocess(plant, ctrl, x0, 10.0, pv["h_int"])
    return co, ref, (plant, ctrl, x0)


def test_cosimulation_equals_inprocess(case1_runs):
    co, ref, _ = case1_runs
    assert co.error is None and ref.error is None
    f_co, p_co = co.vector("plant.f", 2), co.vector("plant.p", 2)
    tau_co = co.vector("controller.tau", 2)
    assert len(co.time) == len(ref.t) == 2001
    # the same computation to the last bit: the FMUs (the plant's native fast path
    # included) run the package's code on the same numbers
    np.testing.assert_array_equal(co.time, ref.t)
    np.testing.assert_array_equal(f_co, ref.f)
    np.testing.assert_array_equal(p_co, ref.p)
    np.testing.assert_array_equal(tau_co, ref.tau)
    np.testing.assert_array_equal(co.vector("plant.theta", 2), ref.x[:, :2])
    np.testing.assert_array_equal(co.vector("plant.delta", 4), ref.x[:, 2:6])


def test_the_record_on_any_output_interval(plant_fmu, controller_fmu):
    """The master reads outputs straight into its record (and sets the other FMU's
    inputs from there): on a grid finer than T_s, coarser, or not dividing it, every row
    holds the plant at t_r and the controller outputs of the last sample at or before
    t_r, the same bits as on the 1-ms grid; the last row holds tau over it."""
    p, c = scenario("case1")
    runs = {}
    with CoSimulation(plant_fmu, controller_fmu, p, c) as sim:
        for oi in (1e-3, 3e-3, 5e-3, 10e-3):
            sim.reset(p, c)
            runs[oi] = sim.run(0.5, output_interval=oi)
            assert runs[oi].error is None
    fine = runs[1e-3]
    names = [k for k in fine.columns]
    assert len(fine.time) == 501 and not any(np.isnan(fine[k]).any() for k in names)
    tau = fine.vector("controller.tau", 2)
    # inside a sample the controller's outputs are held from its start
    for j in range(1, 5):
        np.testing.assert_array_equal(tau[j::5][:100], tau[0::5][:100])
    assert not np.array_equal(tau[0], tau[5])          # and they change at samples
    for oi, every in ((3e-3, 3), (5e-3, 5), (10e-3, 10)):
        res = runs[oi]
        assert len(res.time) == 500 // every + 1
        np.testing.assert_array_equal(res.time, fine.time[::every])
        for k in names:
            np.testing.assert_array_equal(res[k], fine[k][::every], err_msg=f"{k}, {oi}")


def test_a_long_run_samples_as_the_in_process_loop(plant_fmu, controller_fmu):
    """70 s with p_d still moving at the end (t_move = 80 s): the co-simulation equals the
    in-process loop to the last bit to the end.  The FMU summed its steps' h into its
    time, which drifted past the sample tolerance at 45.85 s of 5-ms steps: from there
    the controller sampled one sample ahead (found by review)."""
    p, c = scenario("case1")
    c = dict(c, t_move=80.0)
    with CoSimulation(plant_fmu, controller_fmu, p, c) as sim:
        co = sim.run(70.0, output_interval=5e-3)
    plant, ctrl, x0, pv, _ = build_inprocess(p, c)
    ref = run_inprocess(plant, ctrl, x0, 70.0, pv["h_int"])
    assert co.error is None and ref.error is None and len(co.time) == 14001
    np.testing.assert_array_equal(co.vector("controller.p_d", 2), ref.p_d)
    np.testing.assert_array_equal(co.vector("controller.tau", 2), ref.tau)
    np.testing.assert_array_equal(co.vector("plant.p", 2), ref.p)


def test_default_integrator_against_high_accuracy_reference(case1_runs):
    _, ref, (plant, ctrl, x0) = case1_runs
    acc = run_high_accuracy(plant, ctrl, x0, 10.0)
    df, dp = np.abs(ref.f - acc.f).max(), np.abs(ref.p - acc.p).max()
    print(f"RK4 at 1 ms vs DOP853 rtol 1e-10 over case 1: force {df:.2e} N, tip {dp:.2e} m")
    assert df < 1e-3 and dp < 1e-5


def test_high_accuracy_reference_takes_the_disturbance():
    """run_high_accuracy with a tip-force pulse: the RK4 loop's values to its accuracy
    (the pulse's edges integrated on their own), and far from the run without it."""
    from flexarm.closedloop import TipForce

    plant, ctrl, x0, pv, _ = build_inprocess(*scenario("case2"))
    pulse = (TipForce(1.0, (0.0, 2.0), 0.052),)        # ends inside a sample
    ref = run_inprocess(plant, ctrl, x0, 1.5, pv["h_int"], pulse)
    acc = run_high_accuracy(plant, ctrl, x0, 1.5, disturbance=pulse)
    calm = run_high_accuracy(plant, ctrl, x0, 1.5)
    assert ref.error is None and acc.error is None
    assert np.abs(ref.f - acc.f).max() < 1e-3 and np.abs(ref.p - acc.p).max() < 1e-5
    assert np.abs(calm.p - acc.p).max() > 1e-4


def test_cli_compare_with_a_disturbance(tmp_path, fmu_dir):
    """compare --disturbance: the pulse in all three runs (the co-simulation and the
    in-process loop the same bits); one off the plant step is refused with one line."""
    res = _cli(["compare", "case2", "--t-end", "1.5", "--disturbance",
                "pulse:t=1,dt=0.052,fx=0,fy=2"], tmp_path, fmu_dir)
    assert res.returncode == 0, res.stderr
    lines = {ln.split("  force")[0].strip(): ln.split() for ln in res.stdout.splitlines()
             if "force" in ln}
    co, acc = lines["FMU co-simulation vs in-process"], lines["FMU co-simulation vs high accuracy"]
    assert float(co[co.index("force") + 1]) == 0.0 and float(co[co.index("tip") + 1]) == 0.0
    assert float(acc[acc.index("force") + 1]) < 1e-3 and float(acc[acc.index("tip") + 1]) < 1e-5
    bad = _cli(["compare", "case2", "--t-end", "1.5", "--disturbance",
                "pulse:t=1.0005,dt=0.05,fx=0,fy=2"], tmp_path, fmu_dir)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1, bad.stderr


def test_cli_case1_outputs_and_physics(tmp_path, fmu_dir):
    res = _cli(["run", "case1", "--out", "c1"], tmp_path, fmu_dir)
    assert res.returncode == 0, res.stderr
    out = tmp_path / "c1"
    s = json.loads((out / "summary.json").read_text())
    np.testing.assert_allclose(s["equilibrium_eqn25"]["p_inf"], [0.65, -0.35], atol=1e-12)
    np.testing.assert_allclose(s["equilibrium_eqn25"]["f_inf"], [5.0, 0.0], atol=1e-12)
    # measured: 7.2e-6 N and 1.4e-7 m over the last second (the presets before issue 21's
    # model error, k_D = 6: 8.6e-8 N and 1.7e-9 m; link 1's first mode in contact, 2.4 Hz
    # decaying at 1.8 1/s, is left more excited by the motion)
    ss = s["steady_state_last_1s"]
    assert ss["settled"] and ss["max_force_error"] < 3e-5 and ss["max_position_error"] < 6e-7
    assert s["completed"] and s["real_time_factor"] > 1
    # the controller's margins against a 10 % wrong model (docs/robustness.md)
    assert s["rho_robust"] == pytest.approx(0.99676, abs=1e-5) and s["robust_task"] is True
    header = (out / "results.csv").read_text().splitlines()[0]
    assert header.startswith('"time","plant.theta[1]"') and '"controller.tau[1]"' in header
    data = np.loadtxt(out / "results.csv", delimiter=",", skiprows=1)
    assert data.shape == (2001, len(header.split(",")))
    for name in ("fig_force.png", "fig_position_error.png", "fig_joint_angles.png",
                 "fig_deflections.png", "fig_torques.png", "fig_fast_torque.png"):
        # PNG files (what they show: tests/test_figures.py)
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    assert "outputs in c1/" in res.stdout


def test_cli_case2_reaches_the_force_sooner(tmp_path, fmu_dir):
    for case in ("case1", "case2"):
        res = _cli(["run", case, "--out", case], tmp_path, fmu_dir)
        assert res.returncode == 0, res.stderr
    s1, s2 = (json.loads((tmp_path / c / "summary.json").read_text())
              for c in ("case1", "case2"))
    # Paper: case 2 reaches the set-point "after about 3 s, before the completion of the
    # tip motion".  Within 0.1 % of f_d it does (2.06 s vs 5.65 s for case 1; within
    # 2 %: 1.25 s vs 2.92 s).
    assert s2["force_within_0.1pct_from"] < s1["force_within_0.1pct_from"]
    assert s2["force_within_0.1pct_from"] < 5.0
    assert s2["max_tracking_error_y_during_motion"] < s1["max_tracking_error_y_during_motion"]
    assert s2["steady_state_last_1s"]["max_position_error"] < 2e-3


def test_cli_without_fast_control_goes_unstable(tmp_path, fmu_dir):
    res = _cli(["run", "case2", "--no-fast-control", "--out", "nf"], tmp_path, fmu_dir)
    s = json.loads((tmp_path / "nf" / "summary.json").read_text())
    # the slow law alone diverges (plant FMU stops the run) or stays far from f_d
    assert (res.returncode == 1 and "diverged" in res.stderr) or \
        s["steady_state_last_1s"]["max_force_error"] > 0.5


def test_cli_no_arguments_runs_case1(tmp_path, fmu_dir):
    res = _cli(["--help"], tmp_path, fmu_dir)
    assert res.returncode == 0 and "run" in res.stdout
    res = _cli([], tmp_path, fmu_dir)
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "out" / "case1" / "summary.json").exists()
    assert "outputs in out/case1/" in res.stdout


def test_cli_diverging_run_says_so(tmp_path, fmu_dir):
    """A run whose state leaves the model's validity ends with exit status 1,
    completed false and diverged_at; the figures show the run up to there, titled."""
    res = _cli(["run", "case1", "--no-fast-control", "--out", "nf"], tmp_path, fmu_dir)
    assert res.returncode == 1
    assert res.stderr.strip().splitlines()[-1].startswith("error: case1 plant: the simulation "
                                                          "diverged in the step from t = ")
    s = json.loads((tmp_path / "nf" / "summary.json").read_text())
    assert s["completed"] is False and s["fast_control"] is False
    assert 0 < s["diverged_at"] < 10 and s["steady_state_last_1s"] is None
    assert s["parameters"]["controller"] == {"fast_control": False}
    rows = (tmp_path / "nf" / "results.csv").read_text().splitlines()
    assert float(rows[-1].split(",")[0]) <= s["diverged_at"] < float(rows[-1].split(",")[0]) + 0.01
    units = json.loads((tmp_path / "nf" / "results_units.json").read_text())
    assert units["time"] == "s" and units["plant.f[1]"] == "N" and units["controller.tau[1]"] == "N.m"


def test_cli_plane_without_stiffness_has_no_equilibrium(tmp_path, fmu_dir):
    res = _cli(["run", "case1", "--set", "plant.k_e=0", "--t-end", "0.5", "--out", "k0"],
               tmp_path, fmu_dir)
    assert res.returncode == 0, res.stderr
    assert "eqn 25: none (k_e = 0" in res.stdout and "nan" not in res.stdout
    s = json.loads((tmp_path / "k0" / "summary.json").read_text())
    assert s["equilibrium_eqn25"] is None and s["completed"] is True


def test_cli_compare_reports_agreement(tmp_path, fmu_dir):
    res = _cli(["compare", "case2", "--t-end", "2"], tmp_path, fmu_dir)
    assert res.returncode == 0, res.stderr
    lines = {ln.split("  force")[0].strip(): ln for ln in res.stdout.splitlines()
             if "force" in ln}
    assert "401 samples" in res.stdout
    co = lines["FMU co-simulation vs in-process"].split()
    acc = lines["in-process (RK4) vs high accuracy"].split()
    assert float(co[co.index("force") + 1]) < 1e-9 and float(co[co.index("tip") + 1]) < 1e-9
    assert float(acc[acc.index("force") + 1]) < 1e-3 and float(acc[acc.index("tip") + 1]) < 1e-5


def test_cli_bench_prints_the_three_timings(tmp_path, fmu_dir):
    res = _cli(["bench", "--t-end", "1"], tmp_path, fmu_dir)
    assert res.returncode == 0, res.stderr
    for text in ("FMU co-simulation", "in-process", "high accuracy", "co-simulation / in-process"):
        assert text in res.stdout


def test_fmus_run_from_a_folder_with_any_characters(tmp_path, fmu_dir):
    odd = tmp_path / "tmp #1+ é"
    odd.mkdir()
    env = dict(os.environ, FLEXARM_FMU_DIR=str(fmu_dir), TMPDIR=str(odd))
    res = subprocess.run([sys.executable, "-m", "orchestrator", "run", "case1", "--t-end",
                          "0.1", "--out", "o"], cwd=tmp_path, env=env, capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "o" / "results.csv").exists()


def test_readme_fmpy_example_runs(tmp_path, fmu_dir):
    """The README's 'FMUs from plain fmpy' snippet, as written, with the FMUs in dist/."""
    import re
    import shutil

    text = (ROOT / "README.md").read_text()
    code = re.search(r"without the orchestrator.*?```python\n(.*?)```", text, re.S).group(1)
    (tmp_path / "dist").mkdir()
    shutil.copy(fmu_dir / "FlexArmPlant.fmu", tmp_path / "dist")
    res = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    row = res.stdout.strip().strip("()").split(",")
    assert float(row[0]) == 1.0 and len(row) == 6


def test_cli_designs_gains_when_the_arm_changes(tmp_path, fmu_dir):
    """arm.m_p = 0.3 told to both FMUs diverged with the preset gains (2.05 s); the
    controller designs its gains for it by default (fast_gains = 5: the CLI sets nothing,
    its note says so) and the run settles.
    The same design written to a file by python -m flexarm.design is taken by --gains."""
    res = _cli(["run", "case1", "--set", "arm.m_p=0.3", "--out", "heavy"], tmp_path, fmu_dir)
    assert res.returncode == 0, res.stderr
    assert "(arm differ): the controller designs K1, K2 for these (fast_gains = 5" in res.stderr
    s = json.loads((tmp_path / "heavy" / "summary.json").read_text())
    assert s["steady_state_last_1s"]["settled"]
    assert "fast_gains" not in s["parameters"]["controller"]      # the FMU default
    gains = tmp_path / "g.json"
    res = subprocess.run([sys.executable, "-m", "flexarm.design", "--scheme", "1", "--arm",
                          "m_p=0.3", "--quick", "--out", str(gains)], capture_output=True,
                         text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    done = re.search(r"done: worst spectral radius ([0-9.]+)", res.stderr)
    assert done and float(done.group(1)) < 1.0, res.stderr              # 0.98930
    res = _cli(["run", "case1", "--set", "arm.m_p=0.3", "--gains", str(gains), "--t-end", "3",
                "--out", "g"], tmp_path, fmu_dir)
    assert res.returncode == 0, res.stderr
    s = json.loads((tmp_path / "g" / "summary.json").read_text())
    assert s["parameters"]["controller"]["fast_gains"] == 0 and s["completed"]


def test_a_bad_design_thread_count_fails_the_controllers_initialization(tmp_path, fmu_dir,
                                                                       monkeypatch):
    """FLEXARM_DESIGN_THREADS that is not 1-64, in the environment of a run whose
    controller designs its gains (k_P off the presets, an empty cache): the FMU's
    initialization fails with one line naming the variable, exit status 2."""
    monkeypatch.setenv("FLEXARM_DESIGN_THREADS", "zero")
    monkeypatch.setenv("FLEXARM_CACHE", str(tmp_path / "cache"))
    res = _cli(["run", "case1", "--set", "controller.k_P=60", "--t-end", "1", "--out",
                "o"], tmp_path, fmu_dir)
    assert res.returncode == 2, res.stderr
    errors = [ln for ln in res.stderr.splitlines() if ln.startswith("error:")]
    assert len(errors) == 1 and "FLEXARM_DESIGN_THREADS = 'zero'" in errors[0], res.stderr
