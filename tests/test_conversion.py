"""The one conversion of FMI-named values to models (flexarm_fmi.convert), and every CLI
command that takes parameters (run with --animate, compare, bench, export-ssp, sweep,
params) with a non-default value of every kind: a Real arm parameter on both FMUs,
vector elements, plant-only Reals, modes_per_link = 3, Booleans and an Integer
(fast_gains)."""
import csv
import json
import zipfile

import numpy as np
import pytest

from flexarm_fmi import convert
from flexarm_fmi.tables import CONTROLLER_TABLE, PLANT_TABLE

#: one non-default value of each kind; fast_gains = 0 takes the K1, K2 parameters (the
#: preset gains: no design at initialization although the arm changes)
SETS = ["arm.m_p=0.12",                     # Real, both FMUs
        "arm.EI[2]=9.5",                    # vector element, both FMUs
        "plant.k_e=60",                     # Real, the plant's alone
        "plant.modes_per_link=3",           # Integer, the plant's model size
        "plant.zeta_unmodelled=0.01",       # Real, the plant's alone, on the third modes
        "arm.J_modes_1_computed=true",      # Boolean, both FMUs
        "controller.z_s_at_state=false",    # Boolean, the controller's
        "controller.fast_gains=0",          # Integer, the controller's
        "controller.p_goal[2]=-0.36"]       # vector element, the controller's


def _values(over_p, over_c):
    from orchestrator.scenarios import checked_values
    return checked_values(over_p, over_c)


def test_values_of_every_kind_reach_the_models():
    from orchestrator.scenarios import parse_overrides

    pv, cv = _values(*parse_overrides(SETS))
    arm, plant_arm = convert.arm_params(cv), convert.arm_params(pv)
    assert plant_arm.n_modes == (3, 3) and arm.n_modes == (2, 2)
    for a in (arm, plant_arm):
        assert a.m_p == 0.12 and a.link2.EI == 9.5 and a.J_modes_1 is None
    assert plant_arm.link1.damping[2] > 0.0 and plant_arm.link1.damping[:2] == (0.0, 0.0)
    assert convert.contact_params(pv).k_e == 60.0
    prm = convert.controller_params(cv)
    assert prm.trajectory.p_goal == (0.55, -0.36) and prm.z_s_at_state is False
    assert np.shape(prm.K1) == (2, 4)                 # fast_gains = 0: the K parameters
    plant = convert.plant(pv)
    x0 = convert.plant_initial_state(plant, pv)
    assert x0.shape == (plant.n_x,) == (2 * (2 + 6),)
    # the outputs are the first two modes of each link; the configuration drawn from
    # them puts the third modes at zero
    idx = convert.output_indices(3)
    q = convert.recorded_configuration(x0[idx[:2]], x0[idx[2:6]], 3)[0]
    np.testing.assert_array_equal(q[[0, 1, 2, 3, 5, 6]], x0[[0, 1, 2, 3, 5, 6]])
    assert q[4] == q[7] == 0.0


def test_check_values_refuses_what_the_fmus_refuse():
    pv = {v.name: v.start for v in PLANT_TABLE}
    cv = {v.name: v.start for v in CONTROLLER_TABLE}
    for p, c, text in ((dict(pv, k_e=-1.0), cv, "k_e = -1.0 is outside"),
                       (dict(pv, **{"n[1]": 0.6}), cv, "must be a unit vector"),
                       (pv, dict(cv, **{"p_goal[1]": 5.0}), "p_goal = [5.0, -0.35]")):
        with pytest.raises(ValueError, match=text.replace("[", r"\[")):
            convert.check_values(p, c)
    convert.check_values(pv, cv)


def test_animation_of_a_three_mode_plant(tmp_path):
    """--animate with modes_per_link = 3 (it ended in a traceback: the 3-mode arm drawn
    from the 2 recorded modes per link)."""
    from PIL import Image

    from orchestrator.animation import animate_arm
    from orchestrator.master import CoSimResult

    t = np.linspace(0.0, 0.2, 41)
    cols = {f"plant.theta[{i}]": np.full(t.size, th) for i, th in ((1, -1.396), (2, 1.462))}
    cols.update({f"plant.delta[{i}]": np.full(t.size, 1e-3) for i in range(1, 5)})
    cols.update({f"plant.{n}[{i}]": np.zeros(t.size) for n in ("p", "f") for i in (1, 2)})
    pv = dict({v.name: v.start for v in PLANT_TABLE}, modes_per_link=3)
    path = animate_arm(CoSimResult(t, cols, None, 0.1), pv, tmp_path / "arm.gif")
    assert Image.open(path).n_frames == 5


@pytest.mark.integration
def test_every_cli_command_with_every_kind_of_parameter(tmp_path, fmu_dir, monkeypatch,
                                                         capsys):
    from orchestrator import cli

    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("FLEXARM_FMU_DIR", str(fmu_dir))
    sets = [a for s in SETS for a in ("--set", s)]
    short = ["--t-end", "0.2"]

    def main(*args):
        code = cli.main(list(args))
        out, err = capsys.readouterr()
        assert code == 0, err
        return out

    main("run", "case1", *sets, *short, "--animate", "--out", "r")
    s = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert s["completed"] and s["parameters"] == {
        "plant": {"EI[2]": 9.5, "m_p": 0.12, "J_modes_1_computed": True, "k_e": 60.0,
                  "modes_per_link": 3, "zeta_unmodelled": 0.01},
        "controller": {"fast_gains": 0, "p_goal[2]": -0.36, "z_s_at_state": False,
                       "EI[2]": 9.5, "m_p": 0.12, "J_modes_1_computed": True}}
    from PIL import Image
    assert Image.open(tmp_path / "r" / "arm.gif").n_frames == 5

    # the in-process reference converts the values as the FMUs do: the same numbers
    out = main("compare", "case1", *sets, *short)
    co = next(ln for ln in out.splitlines() if "co-simulation vs in-process" in ln).split()
    assert float(co[co.index("force") + 1]) == 0.0 and float(co[co.index("tip") + 1]) == 0.0
    assert "co-simulation / in-process" in main("bench", *sets, *short, "--repeat", "1")

    main("export-ssp", "case2", *sets, *short, "--out", "c.ssp")
    ssd = zipfile.ZipFile(tmp_path / "c.ssp").read("SystemStructure.ssd").decode()
    for name, value in (("modes_per_link", 'Integer value="3"'),
                        ("J_modes_1_computed", 'Boolean value="true"'),
                        ("z_s_at_state", 'Boolean value="false"'),
                        ("EI[2]", 'Real value="9.5"')):
        assert f'name="{name}">\n' in ssd and value in ssd, name

    # the sweep applies --set under its grid: its k_e = 60 row is the run above
    main("sweep", "case1", *sets, *short, "--serial", "--grid", "plant.k_e=60,80",
         "--out", "sw")
    with open(tmp_path / "sw" / "sweep.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["plant.k_e"] for r in rows] == ["60", "80"] and "plant.m_p" not in rows[0]
    assert [r["error"] for r in rows] == ["", ""]
    assert float(rows[0]["steady_force_error"]) == s["steady_state_last_1s"]["max_force_error"]
    assert float(rows[1]["steady_force_error"]) != float(rows[0]["steady_force_error"])
    assert "  modes_per_link " in main("params", "plant")
