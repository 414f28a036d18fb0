"""What the commands leave behind (issue 22): output folders replaced whole or not at
all, one writer at a time, refused up front when they cannot work; Ctrl-C stops with
one line and exit status 130 and keeps what was computed; progress on stderr; one line
instead of a traceback for the infrastructure; what summary.json and sweep.csv record."""
import csv
import io
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

from orchestrator import cli
from orchestrator.outputs import (Interrupt, OutputFolder, Ticker, check_memory,
                                  check_out_file)


def _main(args, capsys):
    """(exit status, stderr lines) of cli.main in this process."""
    try:
        code = cli.main(args)
    except SystemExit as exc:
        code = exc.code
    return code, capsys.readouterr().err.strip().splitlines()


@pytest.fixture
def no_fmus(tmp_path, monkeypatch):
    """cwd in tmp_path and an FMU folder that must stay unbuilt."""
    monkeypatch.chdir(tmp_path)
    d = tmp_path / "no_fmus_needed"
    monkeypatch.setenv("FLEXARM_FMU_DIR", str(d))
    return d


@pytest.mark.parametrize("command", [
    ["run", "case1"], ["sweep", "case1", "--serial", "--grid", "plant.k_e=50"]])
def test_an_out_that_cannot_work_is_refused_before_anything_runs(command, tmp_path,
                                                                 no_fmus, capsys):
    (tmp_path / "afile").write_text("x")
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "thesis.tex").write_text("mine")
    for out, text in (("afile", "is a file, not a folder"),
                      ("afile/sub", "cannot be made"),
                      ("/proc/flexarm-out", "cannot be written"),
                      ("notes", "holds 'thesis.tex', not an output of flexarm")):
        code, err = _main(command + ["--out", out], capsys)
        assert code == 2 and len(err) == 1 and err[0].startswith("error: --out "), err
        assert text in err[0], err
    assert (tmp_path / "notes" / "thesis.tex").read_text() == "mine"
    assert not no_fmus.exists()


def test_export_ssp_out_is_checked_before_building(tmp_path, no_fmus, capsys):
    (tmp_path / "adir").mkdir()
    for out, text in (("adir", "is a folder, not a file"),
                      ("/proc/x.ssp", "cannot be written")):
        code, err = _main(["export-ssp", "case1", "--out", out], capsys)
        assert code == 2 and len(err) == 1 and text in err[0], err
    assert not no_fmus.exists()


def test_a_second_writer_is_refused_with_one_line(tmp_path, no_fmus, capsys):
    with OutputFolder(tmp_path / "o"):
        code, err = _main(["run", "case1", "--out", "o"], capsys)
    assert code == 2 and len(err) == 1, err
    assert err[0] == (f"error: --out o: flexarm (process {os.getpid()}) is writing there; "
                      "wait for it or give another --out")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["no_fmus_needed"] or \
        sorted(p.name for p in tmp_path.iterdir()) == []       # no lock, no temp left


def test_output_folder_is_replaced_whole_or_not_at_all(tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    (out / "arm.gif").write_text("old")
    (out / "summary.json").write_text("old")
    with OutputFolder(out) as f:                 # a new run: only summary.json
        (f.path / "summary.json").write_text("new")
        assert (out / "arm.gif").exists()         # the old folder stays until the end
        f.commit()
    assert sorted(p.name for p in out.iterdir()) == ["summary.json"]   # no stale arm.gif
    assert (out / "summary.json").read_text() == "new"
    with pytest.raises(KeyboardInterrupt):
        with OutputFolder(out) as f:             # interrupted before its commit
            (f.path / "summary.json").write_text("half")
            raise KeyboardInterrupt
    assert (out / "summary.json").read_text() == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o"]     # no temp, no lock


def test_check_out_file_and_memory():
    with pytest.raises(ValueError, match="is a folder"):
        check_out_file("/")
    assert check_memory(10.0, 5e-3, 32, available=10**9) == 2001 * 32 * 8 * 2
    with pytest.raises(ValueError) as exc:
        check_memory(1e9, 5e-3, 32, available=4 * 2**30)
    assert str(exc.value).startswith("--t-end 1e+09: the record of a run is 2e+11 rows x "
                                     "32 columns x 8 bytes = 46.6 TiB, 93.1 TiB")
    assert "4.0 GiB available" in str(exc.value)


def test_an_output_that_cannot_fit_in_memory_is_refused_up_front(no_fmus, capsys):
    for command in (["run", "case1"], ["compare", "case1"],
                    ["sweep", "case1", "--serial", "--grid", "plant.k_e=50"]):
        code, err = _main(command + ["--t-end", "1e9"], capsys)
        assert code == 2 and len(err) == 1 and "TiB" in err[0] and "available" in err[0], err
    assert not no_fmus.exists() and not Path("out").exists()


def test_sweep_without_dask_names_the_extra(no_fmus, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)      # import fails
    code, err = _main(["sweep", "case1", "--grid", "plant.k_e=50"], capsys)
    assert code == 2 and len(err) == 1, err
    assert 'pip install "flexarm[sweep]"' in err[0] and "--serial" in err[0]
    assert not no_fmus.exists()


def test_ticker_prints_plain_lines_when_not_a_terminal():
    stream = io.StringIO()
    with Ticker("case1", lambda: "t = 1 of 10 s", first=0.05, every=0.05, stream=stream):
        time.sleep(0.3)
    lines = stream.getvalue().splitlines()
    assert len(lines) >= 3 and all(ln.startswith("case1: t = 1 of 10 s, ") and
                                   ln.endswith(" s elapsed") for ln in lines), lines
    stream = io.StringIO()
    with Ticker("quick", first=1.0, stream=stream):
        pass
    assert stream.getvalue() == ""                    # nothing for a short block


def test_interrupt_is_a_request_in_soft_sections_and_raises_elsewhere():
    with Interrupt() as intr:
        with intr.soft():
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)
            assert intr.pressed                       # no exception: the loop looks
            with pytest.raises(KeyboardInterrupt):    # a second one raises
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(0.05)
    with pytest.raises(KeyboardInterrupt):
        with Interrupt():
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_figure_titles_name_the_case_and_the_overrides():
    from test_figures import _result

    from orchestrator.results import case_figures
    over = ["plant.k_e=100", "controller.k_P=50"]
    for name, fig in case_figures(_result(), "case1", overrides=over):
        assert fig._suptitle.get_text().endswith("(case1; plant.k_e=100, controller.k_P=50)")
    long = [f"plant.EI[{i}]=9.{i}" for i in (1, 2)] + [f"controller.K1[1,{j}]=0.1" for j in
                                                        range(1, 5)]
    title = dict(case_figures(_result(), "case2", overrides=long))["fig_force.png"] \
        ._suptitle.get_text()
    assert "(case2\nplant.EI[1]=9.1" in title and title.count("\n") >= 3   # wrapped
    import matplotlib.pyplot as plt
    plt.close("all")


def test_controller_record_says_where_the_gains_came_from():
    from flexarm_fmi.tables import CONTROLLER_TABLE

    from orchestrator.results import controller_record
    cv = {v.name: v.start for v in CONTROLLER_TABLE}
    pub = {f"K{n}[{i},{j}]": 0.5 for n in (1, 2) for i in (1, 2) for j in range(1, 5)}
    pub.update(rho_goal=0.99, rho_slow=0.98)
    r = controller_record({}, dict(cv, fast_gains=1), pub)
    assert r["rho_goal"] == 0.99 and r["rho_slow"] == 0.98
    assert r["gains"]["fast_from"].startswith("preset") and np.shape(r["gains"]["K1"]) == (2, 4)
    assert list(r["gains"]["slow"]) == ["k_P", "k_D", "k_F", "k_I"]
    assert set(r["gains"]["slow_from"].values()) == {"preset of scheme 1"}
    r = controller_record({}, dict(cv, fast_gains=0, scheme=2), pub, ["k_V"], "g.json")
    assert r["gains"]["fast_from"] == "file g.json (--gains)"
    assert list(r["gains"]["slow"]) == ["k_P", "k_D", "k_A", "k_V"]
    assert r["gains"]["slow_from"]["k_V"] == "--set"
    r = controller_record({}, dict(cv, fast_gains=4), pub, ["m_p"])
    assert r["gains"]["fast_from"].startswith("designed at initialization")
    # the default, fast_gains = 5: the FMU's own rule says which
    r = controller_record({}, dict(cv, fast_gains=5), pub)
    assert r["gains"]["fast_from"].startswith("preset: the parameters are the presets'")
    r = controller_record({}, dict(cv, fast_gains=5, m_p=0.3), pub, ["m_p"])
    assert r["gains"]["fast_from"].startswith("designed at initialization") and \
        "off the presets' design point: arm" in r["gains"]["fast_from"]
    r = controller_record({}, dict(cv, fast_gains=2), pub, ["fast_gains"])
    assert r["gains"]["fast_from"].startswith("paper")


def test_sweep_units_sidecar_covers_every_column_and_keeps_the_csv_plain(tmp_path):
    from orchestrator.sweep import write_table, write_units
    row = {"plant.k_e": "50", "controller.T_s": "0.005", "steady_force_error": 1e-3,
           "steady_position_error": 1e-4, "settled": True, "force_within_2pct_from": 1.2,
           "within_5pct_2mm": True, "error": "", "loop_time": 0.1, "wall_time": 0.2}
    table = write_table([row], tmp_path / "sweep.csv")
    side = json.loads(write_units(tmp_path / "sweep.units.json",
                                  {"plant.k_e": ["50"], "controller.T_s": ["0.005"]}
                                  ).read_text())
    rows = list(csv.DictReader(open(table)))            # csv readers parse it as is
    assert rows[0]["plant.k_e"] == "50" and set(rows[0]) <= set(side["units"])
    assert side["units"]["plant.k_e"] == "N/m" and side["units"]["controller.T_s"] == "s"
    assert side["units"]["steady_force_error"] == "N"
    assert "0.01 |f_inf|" in side["criteria"]["settled"] and \
        "0.001 m" in side["criteria"]["settled"]
    assert "0.05 |f_inf|" in side["criteria"]["within_5pct_2mm"]


# ---------------------------------------------------------------- in other processes
def _cli(args, cwd, fmu_dir, cache=None, **kw):
    env = dict(os.environ, FLEXARM_FMU_DIR=str(fmu_dir))
    if cache is not None:
        env["FLEXARM_CACHE"] = str(cache)
    return subprocess.Popen([sys.executable, "-m", "orchestrator", *args], cwd=cwd, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def _png_run_id(path):
    from PIL import Image
    with Image.open(path) as im:
        return im.text.get("flexarm run"), im.text.get("Title", "")


@pytest.mark.integration
def test_two_runs_into_one_out_at_once_never_mix(tmp_path, fmu_dir):
    """Both started together: the second is refused with one line (or, if the first had
    finished, replaces it whole); every file in the folder comes from one run."""
    procs = [_cli(["run", "case1", "--t-end", "2", "--set", f"plant.k_e={k}", "--out",
                   "same"], tmp_path, fmu_dir) for k in (60, 70)]
    results = [(p.wait(timeout=600), *p.communicate()) for p in procs]
    codes = sorted(r[0] for r in results)
    assert codes in ([0, 0], [0, 2]), results
    for code, out, err in results:
        if code == 2:
            assert err.strip().splitlines()[-1].endswith(
                "is writing there; wait for it or give another --out"), err
    out = tmp_path / "same"
    s = json.loads((out / "summary.json").read_text())
    k_e = s["parameters"]["plant"]["k_e"]
    pngs = sorted(out.glob("fig_*.png"))
    assert len(pngs) == 6
    for png in pngs:
        run_id, title = _png_run_id(png)
        assert run_id == s["run_id"], png
        assert f"plant.k_e={k_e:g}" in title, (png, title)
    f_csv = np.loadtxt(out / "results.csv", delimiter=",", skiprows=1)[-1]
    header = (out / "results.csv").read_text().splitlines()[0].replace('"', "").split(",")
    assert f_csv[header.index("plant.f[1]")] == s["final"]["f"][0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["same"]    # no temp, no lock


@pytest.mark.integration
def test_a_new_run_leaves_no_stale_file_and_records_its_controller(tmp_path, fmu_dir):
    from PIL import Image

    args = ["run", "case2", "--t-end", "0.2", "--set", "controller.fast_gains=1", "--out", "o"]
    p = _cli(args + ["--animate"], tmp_path, fmu_dir)
    assert p.wait(timeout=600) == 0, p.communicate()
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    with Image.open(tmp_path / "o" / "arm.gif") as im:
        assert im.info["comment"].decode() == f"flexarm run {s['run_id']}"
    p = _cli(args, tmp_path, fmu_dir)
    assert p.wait(timeout=600) == 0, p.communicate()
    assert not (tmp_path / "o" / "arm.gif").exists()
    s2 = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s2["run_id"] != s["run_id"]
    assert 0 < s2["rho_goal"] < 1 and 0 < s2["rho_slow"] < 1.5
    g = s2["gains"]
    assert g["scheme"] == 2 and np.shape(g["K1"]) == np.shape(g["K2"]) == (2, 4)
    assert g["fast_from"].startswith("preset") and g["slow"]["k_A"] > 0
    assert g["slow_from"]["k_V"] == "preset of scheme 2"


def _interrupt_when(proc, text, timeout=300):
    """Send SIGINT once ``text`` appears on the process's stderr; (exit status, stderr)."""
    seen, t0 = [], time.monotonic()
    while time.monotonic() - t0 < timeout:
        line = proc.stderr.readline()
        if not line:
            break
        seen.append(line)
        if text in line:
            proc.send_signal(signal.SIGINT)
            break
    _, err = proc.communicate(timeout=timeout)
    return proc.returncode, "".join(seen) + err


@pytest.mark.integration
def test_ctrl_c_during_a_run_keeps_what_was_computed(tmp_path, fmu_dir):
    """A long run prints its progress without a terminal; Ctrl-C ends it at the next
    sample: one error line, exit status 130, the record up to there, completed false."""
    p = _cli(["run", "case1", "--t-end", "2000", "--out", "long"], tmp_path, fmu_dir)
    code, err = _interrupt_when(p, "s simulated (")
    assert code == 130, err
    errors = [ln for ln in err.splitlines() if ln.startswith("error:")]
    assert len(errors) == 1 and "interrupted at t = " in errors[0], err
    assert "Traceback" not in err
    s = json.loads((tmp_path / "long" / "summary.json").read_text())
    assert s["completed"] is False and s["interrupted"] is True
    assert s["error"].startswith("interrupted at t = ") and 0 < s["t_end"] < 2000
    last = float((tmp_path / "long" / "results.csv").read_text().splitlines()[-1]
                 .split(",")[0])
    assert last == pytest.approx(s["t_end"])
    run_id, title = _png_run_id(tmp_path / "long" / "fig_force.png")
    assert run_id == s["run_id"] and "interrupted at t = " in title


@pytest.mark.integration
def test_ctrl_c_inside_the_controller_slave_is_reported_as_the_interrupt(tmp_path,
                                                                         fmu_dir):
    """arm.m_p = 0.3: the controller FMU designs its gains at initialization, in its
    Python slave; Ctrl-C there makes that FMU call fail, and the CLI says it was the
    interrupt (not "internal error in the Python slave").  The old --out stays."""
    old = tmp_path / "o"
    old.mkdir()
    (old / "summary.json").write_text('{"run_id": "earlier"}')
    p = _cli(["run", "case1", "--set", "arm.m_p=0.3", "--out", "o"], tmp_path, fmu_dir,
             cache=tempfile.mkdtemp())                 # a design that is not cached yet
    code, err = _interrupt_when(p, "designing the fast gains")
    assert code == 130, err
    lines = err.strip().splitlines()
    assert lines[-1].startswith("error: interrupted while designing the fast gains"), err
    assert "internal error" not in err and "Traceback" not in err
    assert (old / "summary.json").read_text() == '{"run_id": "earlier"}'
    assert sorted(q.name for q in tmp_path.iterdir()) == ["o"]


@pytest.mark.integration
def test_unreachable_scheduler_is_one_line_after_the_connect_timeout(tmp_path, fmu_dir):
    t0 = time.monotonic()
    p = _cli(["sweep", "case1", "--grid", "plant.k_e=50", "--scheduler",
              "tcp://127.0.0.1:9", "--connect-timeout", "2", "--out", "sw"], tmp_path,
             fmu_dir)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 2, err
    errors = [ln for ln in err.strip().splitlines() if not ln.startswith("sweep case1: ")]
    assert len(errors) == 1 and errors[0].startswith(
        "error: --scheduler tcp://127.0.0.1:9: no dask scheduler answered within 2 s"), err
    assert time.monotonic() - t0 < 60
    assert not (tmp_path / "sw").exists()


@pytest.mark.integration
@pytest.mark.parametrize("mode", ["--serial", "dask"])
def test_ctrl_c_during_a_sweep_keeps_the_finished_runs(tmp_path, fmu_dir, mode):
    """A sweep interrupted after its first "runs done" line, serially or on 2 dask
    workers with its batches: one error line and nothing else after it (dask's workers
    logged a warning per cancelled task), exit status 130, the finished runs in
    sweep.csv in grid order and summary.json saying how many of how many, completed
    false.  60 runs: long enough (about 20 s uninterrupted) that the first progress
    line comes well before the end (8 runs ended before the second line once a run took
    0.3 s)."""
    if mode == "dask":
        pytest.importorskip("distributed")
    n = 60
    k_e = [str(40 + i) for i in range(n)]
    p = _cli(["sweep", "case2", *([mode] if mode == "--serial" else []), "--grid",
              f"plant.k_e={','.join(k_e)}", "--t-end", "40", "--out", "sw"], tmp_path,
             fmu_dir)
    code, err = _interrupt_when(p, "runs done")
    assert code == 130, err
    after = [ln for ln in err.split("runs done", 1)[1].splitlines()[1:] if ln.strip()]
    other = [ln for ln in after if not ln.startswith("sweep case2: ")]   # progress aside
    assert len(other) == 1 and other[0].startswith(
        "error: sweep case2 interrupted (Ctrl-C) after"), err
    assert "Traceback" not in err, err
    s = json.loads((tmp_path / "sw" / "summary.json").read_text())
    assert s["completed"] is False and s["interrupted"] is True and s["runs_total"] == n
    rows = list(csv.DictReader(io.StringIO((tmp_path / "sw" / "sweep.csv").read_text())))
    assert 1 <= len(rows) == s["runs"] < n
    got = [r["plant.k_e"] for r in rows]
    assert got == sorted(got, key=k_e.index) and len(set(got)) == len(got)
