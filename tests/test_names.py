"""Names and values a user types (issue 22): the design command takes the names of
--set, with the same one-line errors; params arm and --calculated; env.k_e for both FMUs
and suggestions across them; values that pass their ranges but cannot work, refused (or
warned about) before anything runs, by the CLI and by the FMUs at initialization."""
from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from flexarm import ArmParams, ContactParams, FlexibleArm, Plant, feasibility, names
from flexarm.cases import case_params
from flexarm.closedloop import contact_equilibrium
from flexarm.design import cli as design_cli
from flexarm.design.cli import gains_record
from flexarm.presets import DESIGNED_GAINS
from flexarm_fmi.tables import ARM_VARS, CONTROLLER_TABLE
from orchestrator import cli


def _one_line(capsys, fn, *args):
    try:
        code = fn(*args)
    except SystemExit as exc:
        code = exc.code
    err = capsys.readouterr().err.strip().splitlines()
    return code, err


@pytest.fixture
def no_fmus(tmp_path, monkeypatch):
    """A run that must not build or start an FMU: the FMU folder stays absent."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("FLEXARM_FMU_DIR", str(tmp_path / "no_fmus"))
    yield tmp_path
    assert not (tmp_path / "no_fmus").exists()


# --- the names --------------------------------------------------------------------------

def test_names_are_the_fmus_names_with_their_ranges_and_defaults():
    arm = {v.name: v for v in ARM_VARS}
    ctrl = {v.name: v for v in CONTROLLER_TABLE if v.causality == "parameter"}
    assert set(names.ARM_NAMES) == set(arm)
    fmu_only = {"fast_gains"} | {f"K{k}[{i},{j}]" for k in (1, 2) for i in (1, 2)
                                 for j in (1, 2, 3, 4)}
    assert set(names.CONTROLLER_NAMES) == set(ctrl) - set(arm) - fmu_only
    defaults = {**names.arm_values(ArmParams()),
                **names.controller_values(replace(case_params(1), fast_gains="designed"))}
    for n, nm in {**names.ARM_NAMES, **names.CONTROLLER_NAMES}.items():
        v = ctrl.get(n) or arm[n]
        assert nm.type == v.type, n
        if v.type == "Real":
            assert (nm.unit, nm.lo, nm.hi, nm.lo_open) == (v.unit, v.min, v.max, v.lo_open), n
        assert defaults[n] == v.start, (n, defaults[n], v.start)


def test_design_takes_the_names_of_set():
    arm, prm = design_cli.resolve(["arm.EI[1]=20", "controller.k_P=50", "arm.m_p=0.3",
                                   "env.k_e=30", "controller.p_goal[2]=-0.4"], scheme=2)
    assert (arm.link1.EI, arm.link2.EI, arm.m_p) == (20.0, 10.0, 0.3)
    assert (prm.scheme, prm.k_P, prm.k_e_nominal, prm.trajectory.p_goal) == \
        (2, 50.0, 30.0, (0.55, -0.4))
    assert prm.k_D == case_params(2).k_D               # the scheme's preset otherwise
    arm, prm = design_cli.resolve([("--arm", "arm.D[3]=0.2"), "controller.EI[2]=5",
                                   "arm.J_modes_1_computed=true"])
    assert arm.link2.damping == (0.2, 0.0) and arm.link2.EI == 5.0 and arm.J_modes_1 is None


@pytest.mark.parametrize("item", [
    "arm.EI_1=5", "arm.EI=20", "controller.kP=5", "controller.k_e=30", "arm.m_p=-1",
    "controller.k_P=abc", "controller.scheme=3", "env.k_e=0", "env.ke=3",
    "arm.J_modes_1_computed=maybe", "controller.T_s=0.5",
])
def test_design_and_run_give_the_same_line(item, capsys, no_fmus):
    """The same mistake in `flexarm run --set` and `flexarm design --set` (and
    `python -m flexarm.design`) ends with the same line and exit status 2."""
    code_r, err_r = _one_line(capsys, cli.main, ["run", "case1", "--set", item])
    code_d, err_d = _one_line(capsys, cli.main, ["design", "--quick", "--set", item])
    code_m, err_m = _one_line(capsys, design_cli.main, ["--quick", "--set", item])
    assert code_r == code_d == code_m == 2
    assert len(err_r) == 1 and err_r == err_d == err_m, (err_r, err_d, err_m)


@pytest.mark.parametrize("item, text", [
    ("controller.k_e=30", "(k_e is a plant parameter; the controller's is k_e_nominal, or "
                          "env.k_e for both)"),
    ("plant.k_e_nominal=30", "(k_e_nominal is a controller parameter; the plant's is k_e, "
                             "or env.k_e for both)"),
    ("plant.k_P=30", "(k_P is a controller parameter: controller.k_P)"),
    ("controller.h_int=1e-4", "(h_int is a plant parameter: plant.h_int)"),
    ("arm.k_e=5", "(k_e is a plant parameter: plant.k_e)"),
    ("arm.EI=20", "(did you mean EI[1] or EI[2]?); list them with 'flexarm params arm'"),
    ("k_P=5", "expected plant.NAME=VALUE, controller.NAME=VALUE, arm.NAME=VALUE or "
              "env.k_e=VALUE (did you mean controller.k_P?)"),
])
def test_suggestions_across_the_fmus(item, text, capsys, no_fmus):
    code, err = _one_line(capsys, cli.main, ["run", "case1", "--set", item])
    assert code == 2 and len(err) == 1 and text in err[0], err


def test_design_refuses_plant_parameters_with_the_reason(capsys):
    code, err = _one_line(capsys, design_cli.main, ["--quick", "--set", "plant.m_p=0.3"])
    assert code == 2 and len(err) == 1
    assert "use arm.m_p (plant and controller) or controller.m_p" in err[0]
    code, err = _one_line(capsys, design_cli.main, ["--quick", "--set", "k_P=5"])
    assert code == 2 and len(err) == 1 and err[0].endswith(
        "expected arm.NAME=VALUE, controller.NAME=VALUE or env.k_e=VALUE (did you mean "
        "controller.k_P?)")


def test_env_k_e_sets_both_fmus():
    from orchestrator.scenarios import parse_overrides

    p, c = parse_overrides(["env.k_e=120"])
    assert p == {"k_e": "120"} and c == {"k_e_nominal": "120"}


def test_params_arm_and_calculated(capsys):
    assert cli.main(["params", "arm"]) == 0
    out = capsys.readouterr().out
    assert all(f"  {v.name} " in out for v in ARM_VARS) and "  k_e " not in out
    assert cli.main(["params", "--calculated"]) == 0
    out = capsys.readouterr().out
    rows = {ln.split()[0]: ln for ln in out.splitlines() if ln.startswith("  ")}
    for name, unit in (("k[1]", "N/m"), ("f_n[4]", "Hz"), ("epsilon", "1"),
                       ("rho_goal", "1"), ("rho_slow", "1"), ("m[2]", "kg"), ("tau[1]", "N.m"),
                       ("p_d[2]", "m"), ("energy", "J")):
        assert name in rows and f" {unit} " in rows[name], name
    assert cli.main(["params"]) == 0
    assert "--set env.k_e=VALUE sets plant k_e and controller k_e_nominal together" in \
        capsys.readouterr().out


# --- values that pass their ranges but cannot work ---------------------------------------

def _pressed(ke):
    """The default arm pressing 5 N into a plane of stiffness ke at rest, its torque
    and configuration."""
    arm = FlexibleArm(ArmParams())
    plant = Plant(arm, ContactParams(k_e=ke))
    f = np.array([5.0, 0.0])
    x0 = contact_equilibrium(plant, (0.55 + 5.0 / ke, -0.55), f)
    t = arm.terms(x0[:arm.n_q], np.zeros(arm.n_q))
    return plant, x0, t.g[:2] + t.J[:, :2].T @ f


def test_contact_mode_bound_is_where_rk4_fails():
    """The bound on k_e from h_int omega (flexarm.feasibility.contact_step) is where the
    plant's RK4 really goes unstable: a pressed arm given a small kick stays put below
    RK4's limit and does not above it."""
    arm = FlexibleArm(ArmParams())
    q = _pressed(50.0)[1][:arm.n_q]
    _, m_eff = feasibility.contact_mode(arm, ContactParams(k_e=1e6), q)
    assert 0.5 < m_eff < 5.0                                   # the tip's mass, kg
    for hw, stays in ((2.2, True), (3.5, False)):
        ke = (hw / 1e-3) ** 2 * m_eff                          # omega ~ sqrt(k_e / m_eff)
        plant, x0, tau = _pressed(ke)
        omega, _ = feasibility.contact_mode(arm, plant.contact, x0[:arm.n_q])
        assert abs(omega * 1e-3 - hw) < 0.1 * hw
        errors, _ = feasibility.contact_step(arm, plant.contact, 1e-3, [x0[:arm.n_q]])
        assert bool(errors) is not stays
        x = x0.copy()
        x[arm.n_q] += 1e-3                                     # a small kick
        err = plant.step(x, tau, 1e-3, 1000)
        moved = err != 0 or np.abs(x - x0).max() > 0.1
        assert moved is not stays, (hw, err, np.abs(x - x0).max())


def test_presets_pass_every_check():
    """The controller FMU skips the path and torque checks at a preset point: they pass
    there."""
    arm = FlexibleArm(ArmParams())
    for c in (1, 2):
        assert feasibility.static_torque(arm, case_params(c)) == ([], [])
        assert feasibility.path_demand(arm, case_params(c)) == ([], [])
    q = _pressed(50.0)[1][:arm.n_q]
    assert feasibility.contact_step(arm, ContactParams(k_e=500.0), 1e-3, [q]) == ([], [])


@pytest.mark.parametrize("item, text", [
    ("plant.k_e=1e9", "k_e = 1e+09 N/m on the tip's effective mass"),
    ("controller.t_move=0", "t_move = 0 s with p_goal - p_start = [0.0, 0.2] m: p_d jumps"),
    ("controller.tau_max[2]=1", "tau_max[2] = 1 N.m is below the static torque 1.709 N.m"),
    ("controller.tau_max[1]=5", "tau_max[1] = 5 N.m is below the static torque 6.462 N.m of "
                                "joint 1 that holds the arm at the goal pressing f = [5.0"),
])
def test_values_that_cannot_work_are_refused_before_the_run(item, text, capsys, no_fmus):
    code, err = _one_line(capsys, cli.main, ["run", "case1", "--set", item])
    assert code == 2 and len(err) == 1 and err[0].startswith("error: ") and text in err[0], err


def test_a_path_the_torque_limit_cannot_follow_is_a_warning(capsys):
    arm = FlexibleArm(ArmParams())
    prm = case_params(1)
    _, w = feasibility.path_demand(arm, replace(prm, trajectory=replace(prm.trajectory,
                                                                        t_move=0.1)))
    assert len(w) == 1 and "above tau_max[1] = 20 N.m" in w[0]
    t_min = float(w[0].rsplit("t_move >= ", 1)[1].split()[0])
    for T, ok in ((0.9 * t_min, False), (1.1 * t_min, True)):
        _, w = feasibility.path_demand(arm, replace(prm, trajectory=replace(
            prm.trajectory, t_move=T)))
        assert (w == []) is ok, (T, w)
    code, err = _one_line(capsys, design_cli.main, ["--quick", "--set",
                                                    "controller.t_move=0"])
    assert code == 2 and "p_d jumps" in err[0]     # before any design (35 s before)


def _gains_file(path, scheme, **changes):
    arm = replace(ArmParams(), **changes.pop("arm", {}))
    K1, K2 = DESIGNED_GAINS[scheme]
    path.write_text(json.dumps(gains_record(arm, case_params(scheme, **changes), K1, K2,
                                            0.99)))
    return str(path)


def test_a_gains_file_of_another_scheme_or_arm_is_refused(capsys, no_fmus):
    f1 = _gains_file(no_fmus / "g1.json", 1)
    code, err = _one_line(capsys, cli.main, ["run", "case2", "--gains", f1])
    assert code == 2 and len(err) == 1 and \
        f"--gains {f1}: designed for scheme = 1, this run has scheme = 2" in err[0], err
    fm = _gains_file(no_fmus / "gm.json", 1, arm={"m_p": 0.3})
    code, err = _one_line(capsys, cli.main, ["run", "case1", "--gains", fm])
    assert code == 2 and "designed for m_p = 0.3, this run has m_p = 0.1" in err[0], err
    ft = _gains_file(no_fmus / "gt.json", 1, T_s=0.002)
    code, err = _one_line(capsys, cli.main, ["run", "case1", "--gains", ft])
    assert code == 2 and "designed for T_s = 0.002, this run has T_s = 0.005" in err[0], err


def test_a_gains_file_with_only_its_scheme_is_checked_on_it(capsys, no_fmus):
    """The robustness benchmark's files carry K1, K2 and a top-level scheme only: used
    for the other scheme they are refused; a file that says nothing is warned about;
    k_It is one of the values a file's gains are designed for."""
    from flexarm.gains import gains_file_mismatch

    f = no_fmus / "bare.json"
    f.write_text(json.dumps({"K1": [[0.0] * 4] * 2, "K2": [[0.0] * 4] * 2, "scheme": 1}))
    code, err = _one_line(capsys, cli.main, ["run", "case2", "--gains", str(f)])
    assert code == 2 and "designed for scheme = 1, this run has scheme = 2" in err[0], err
    errors, warnings = gains_file_mismatch({"K1": [], "K2": []}, {"scheme": 1})
    assert not errors and "does not say what its K1, K2 were designed for" in warnings[0]
    errors, warnings = gains_file_mismatch({"designed_for": {"k_It": 0.0}}, {"k_It": 4.0})
    assert not errors and "k_It" in warnings[0]
    # a slow gain the scheme's law does not use (k_V in scheme 1, k_I in scheme 2) does
    # not matter; one it uses does
    made = {"designed_for": {"scheme": 1, "k_D": 8.0, "k_V": 5.0, "k_I": 15.0}}
    assert gains_file_mismatch(made, {"scheme": 1, "k_D": 8.0, "k_V": 7.0}) == ([], [])
    _, warnings = gains_file_mismatch(made, {"scheme": 1, "k_D": 6.0, "k_V": 7.0})
    assert len(warnings) == 1 and "k_D" in warnings[0]
    made["designed_for"]["scheme"] = 2
    assert gains_file_mismatch(made, {"scheme": 2, "k_D": 8.0, "k_V": 5.0, "k_I": 1.0}) \
        == ([], [])


def test_bumpless_does_not_move_the_design_point():
    """bumpless changes the washouts' first sample only: at the presets' point it keeps
    the presets (nothing is designed), and it is not part of a design's cache key."""
    from flexarm.design.cache import design_key
    from flexarm.design.optimize import QUICK
    from flexarm.gains import off_preset_point

    for scheme in (1, 2):
        prm = replace(case_params(scheme), fast_gains="auto", bumpless=True)
        assert off_preset_point(ArmParams(), prm) == []
    prm = replace(case_params(1), k_P=50.0)
    assert design_key(ArmParams(), prm, QUICK) == \
        design_key(ArmParams(), replace(prm, bumpless=True), QUICK)
    assert design_key(ArmParams(), prm, QUICK) != \
        design_key(ArmParams(), replace(prm, k_P=51.0), QUICK)


def test_an_old_gains_file_is_read_by_its_controller_and_arm():
    from dataclasses import asdict

    from flexarm.gains import designed_for

    prm = case_params(2)
    old = {"K1": [[0] * 4] * 2, "K2": [[0] * 4] * 2,
           "controller": {k: v for k, v in asdict(prm).items() if k not in ("K1", "K2")},
           "arm": asdict(replace(ArmParams(), m_p=0.2))}
    got = designed_for(json.loads(json.dumps(old)))
    assert got["scheme"] == 2 and got["m_p"] == 0.2 and got["k_P"] == prm.k_P


# --- the FMUs check the same at initialization ------------------------------------------

@pytest.mark.integration
def test_fmus_refuse_at_initialization_naming_the_variable(plant_fmu, controller_fmu):
    from fmpy.fmi1 import FMICallException

    from orchestrator.master import FmuInstance

    for path, params, text in ((plant_fmu, {"k_e": 1e9}, "k_e = 1e+09 N/m"),
                               (controller_fmu, {"t_move": 0.0}, "t_move = 0 s"),
                               (controller_fmu, {"tau_max[2]": 1.0}, "tau_max[2] = 1 N.m")):
        log = []
        fmu = FmuInstance(path, "bad", log)
        fmu.set(params)
        fmu.slave.setupExperiment(startTime=0.0)
        fmu.slave.enterInitializationMode()
        with pytest.raises(FMICallException, match="error"):
            fmu.slave.exitInitializationMode()
        assert any("[ERROR]" in m and text in m for m in log), log
        fmu.free()
    log = []                                      # a warning: logged, the FMU runs
    fmu = FmuInstance(plant_fmu, "warn", log)
    fmu.set({"k_e": 1e7})
    fmu.slave.setupExperiment(startTime=0.0)
    fmu.slave.enterInitializationMode()
    fmu.slave.exitInitializationMode()
    assert any("[WARNING]" in m and "fewer than 2 pi steps" in m for m in log), log
    fmu.free()
