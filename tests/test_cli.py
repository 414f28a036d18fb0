"""CLI errors, in-process (cli.main): every bad input ends with exit status 2 and one
line naming what is wrong, before any FMU or cluster is started."""
import subprocess
import sys

import pytest

from orchestrator import cli


@pytest.mark.parametrize("args, text", [
    (["run", "case1", "--set", "plant.no_such=1"], "the plant has no parameter 'no_such'"),
    (["run", "case1", "--set", "plant.EI_1=5"], "(did you mean EI[1]?)"),
    (["run", "case1", "--set", "controller.kP=5"], "(did you mean k_P?)"),
    (["run", "case1", "--set", "plant.k_e=-5"], "k_e = -5.0 is outside the valid range [0.0, inf)"),
    (["run", "case1", "--set", "controller.k_P=abc"], "k_P = 'abc' is not a number"),
    (["run", "case1", "--set", "controller.scheme=3"], "scheme = 3 is outside the valid range [1, 2]"),
    (["run", "case1", "--set", "k_P=5"], "expected plant.NAME=VALUE"),
    (["run", "case1", "--set", "arm.k_e=5"], "the arm has no physical parameter 'k_e'"),
    (["run", "case1", "--set", "plant.n[1]=0.6"], "must be a unit vector"),
    (["run", "case1", "--set", "controller.p_goal[1]=5"], "p_goal = [5.0, -0.35]"),
    (["run", "case1", "--t-end", "-1"], "argument --t-end: '-1' must be positive"),
    (["run", "case1", "--t-end", "nan"], "argument --t-end: 'nan' must be positive"),
    (["run", "case1", "--h-plant", "0"], "argument --h-plant: '0' must be positive"),
    (["run", "case1", "--output-interval", "-0.005"], "argument --output-interval: '-0.005' must"),
    (["sweep", "case1", "--workers", "0", "--grid", "plant.k_e=20"], "'0' must be positive"),
    (["sweep", "case1", "--grid", "plant.k_e=20,abc"], "--grid 'plant.k_e=abc': k_e = 'abc' is not"),
    (["sweep", "case1", "--grid", "plant.nope=1"], "--grid 'plant.nope=1': the plant has no"),
    (["sweep", "case1", "--grid", "plant.k_e"], "--grid 'plant.k_e': expected FMU.NAME"),
    (["sweep", "case1"], "give at least one --grid"),
    (["sweep", "case1", "--grid", "plant.k_e=20", "--serial", "--batch", "2"],
     "--batch sets the runs per dask task; --serial runs them one after another"),
    (["sweep", "case1", "--grid", "plant.k_e=20", "--batch", "0"], "'0' must be positive"),
    (["nonsense"], "invalid choice: 'nonsense'"),
])
def test_cli_errors_are_one_readable_line(args, text, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("FLEXARM_FMU_DIR", str(tmp_path / "no_fmus_needed"))
    try:
        code = cli.main(args)
    except SystemExit as exc:                      # argparse's usage errors
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and text in lines[0], err
    assert not (tmp_path / "no_fmus_needed").exists()     # nothing was built or run


def test_params_lists_every_parameter_with_unit_and_range(capsys):
    from flexarm_fmi.tables import CONTROLLER_TABLE, PLANT_TABLE

    assert cli.main(["params"]) == 0
    out = capsys.readouterr().out
    for table in (PLANT_TABLE, CONTROLLER_TABLE):
        for v in table:
            if v.causality == "parameter":
                assert f"  {v.name} " in out, v.name
    line = next(ln for ln in out.splitlines() if ln.strip().startswith("k_e "))
    assert "N/m" in line and "50.0" in line and "[0.0, inf)" in line and "eqn 23" in line
    assert cli.main(["params", "controller"]) == 0
    out = capsys.readouterr().out
    assert "  T_s " in out and "  k_e " not in out


def test_set_on_the_plant_alone_says_the_models_differ(capsys):
    from orchestrator.scenarios import model_mismatch, parse_overrides

    p, c = parse_overrides(["plant.m_p=0.2", "plant.k_e=100"])
    assert model_mismatch(p, c) == ["m_p"]                # k_e is the plant's alone
    p, c = parse_overrides(["arm.m_p=0.2"])
    assert p == c == {"m_p": "0.2"} and model_mismatch(p, c) == []


def test_bad_gains_file_is_one_line(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("FLEXARM_FMU_DIR", str(tmp_path / "none"))
    (tmp_path / "g.json").write_text('{"K1": [[1, 2]], "K2": [[1, 2]]}')
    for path, text in (("nope.json", "not a gains file"), ("g.json", "must be 2 x 4")):
        assert cli.main(["run", "case1", "--gains", path]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and text in err[0], err


def test_version_and_the_program_name():
    """--version names the package's version; help names the command as it was called
    (the installed `flexarm`, or `python -m orchestrator`)."""
    import flexarm
    res = subprocess.run([sys.executable, "-m", "orchestrator", "--version"],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0 and res.stdout.startswith(f"flexarm {flexarm.__version__} ")
    res = subprocess.run([sys.executable, "-m", "orchestrator", "--help"],
                         capture_output=True, text=True, timeout=60)
    assert res.stdout.startswith("usage: python -m orchestrator ")
    code = ("import sys; sys.argv[0] = '/usr/local/bin/flexarm'\n"
            "from orchestrator.cli import main; main(['--help'])")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60)
    assert res.stdout.startswith("usage: flexarm "), res.stdout


def test_build_refuses_an_out_that_is_no_folder_before_building(tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("x")
    assert cli.main(["build", "--out", str(afile)]) == 2
    assert capsys.readouterr().err.strip().endswith("is a file, not a folder")
    assert cli.main(["build", "--out", str(afile / "sub")]) == 2
    assert "cannot be made" in capsys.readouterr().err


@pytest.mark.integration
def test_build_puts_the_fmus_where_asked_from_any_folder(tmp_path):
    out = tmp_path / "my fmus"
    res = subprocess.run([sys.executable, "-m", "orchestrator", "build", "--out", str(out)],
                         capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert res.stdout.split("\n")[:2] == [str(out / "FlexArmPlant.fmu"),
                                          str(out / "CompositeController.fmu")]
    assert (out / "FlexArmPlant.fmu").stat().st_size > 0


@pytest.mark.integration
def test_a_reader_that_goes_away_is_not_a_traceback(tmp_path):
    """`flexarm params | head -1`: the pipe closes early; the command ends quietly
    (exit status 141, as a shell reports SIGPIPE), no BrokenPipeError traceback."""
    import subprocess
    import sys

    import fcntl

    p = subprocess.Popen([sys.executable, "-m", "orchestrator", "params"], cwd=tmp_path,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    # a pipe smaller than the listing (14 KB), set before the command has imported
    # anything: it must block on the pipe, so the close below always breaks it
    fcntl.fcntl(p.stdout.fileno(), getattr(fcntl, "F_SETPIPE_SZ", 1031), 4096)
    p.stdout.readline()
    p.stdout.close()
    err = p.stderr.read()
    assert p.wait(timeout=120) == 141 and "Traceback" not in err, err
