"""Parameter sweeps on dask (python -m orchestrator sweep)."""
import csv
import os
import subprocess
import sys

import pytest

pytest.importorskip("distributed")

from orchestrator.sweep import parse_grid, run_sweep                     # noqa: E402


def test_sweep_on_two_local_workers_records_failures_and_goes_on(plant_fmu, controller_fmu):
    grid = {"plant.k_e": ["50", "-1"], "controller.k_P": ["100"]}
    timing = {}
    rows = run_sweep("case2", grid, plant_fmu, controller_fmu, t_end=6.0, workers=2,
                     timing=timing)
    assert [r["plant.k_e"] for r in rows] == ["50", "-1"]
    ok, bad = rows
    assert ok["stable"] and ok["error"] == "" and ok["steady_force_error"] < 0.05
    assert not bad["stable"] and "k_e = -1.0 is outside the valid range" in bad["error"]
    assert timing["runs"] > 0 and timing["startup"] > 0


def test_serial_sweep_reuses_one_fmu_pair_and_matches(plant_fmu, controller_fmu):
    grid = {"plant.k_e": ["50", "500", "50"]}
    rows = run_sweep("case1", grid, plant_fmu, controller_fmu, t_end=6.0, serial=True)
    assert rows[0]["stable"] and not rows[1]["stable"] and rows[1]["error"]
    # after a diverged run the reset pair gives the same result as the first run
    assert rows[2]["steady_force_error"] == rows[0]["steady_force_error"]


def test_grid_errors():
    with pytest.raises(ValueError, match="expected FMU.NAME"):
        parse_grid(["plant.k_e"])
    with pytest.raises(ValueError, match="no parameter 'nope'"):
        parse_grid(["controller.nope=1,2"])


def test_cli_sweep_writes_table_and_plot(tmp_path, fmu_dir):
    env = dict(os.environ, FLEXARM_FMU_DIR=str(fmu_dir))
    res = subprocess.run([sys.executable, "-m", "orchestrator", "sweep", "case2",
                          "--grid", "plant.k_e=50,100", "--t-end", "3", "--out", "sw"],
                         cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    rows = list(csv.DictReader(open(tmp_path / "sw" / "sweep.csv")))
    assert [r["plant.k_e"] for r in rows] == ["50", "100"]
    assert (tmp_path / "sw" / "sweep.png").stat().st_size > 10_000
    assert "2 runs in" in res.stdout
