"""Parameter sweeps on dask (python -m orchestrator sweep)."""
import csv
import os
import subprocess
import sys

import pytest

pytest.importorskip("distributed")

from orchestrator.sweep import parse_grid, run_sweep                     # noqa: E402

pytestmark = pytest.mark.integration


def test_sweep_on_two_local_workers_records_failures_and_goes_on(plant_fmu, controller_fmu):
    grid = {"plant.k_e": ["50", "-1"], "controller.k_P": ["100"]}
    timing = {}
    rows = run_sweep("case2", grid, plant_fmu, controller_fmu, t_end=6.0, workers=2,
                     timing=timing)
    assert [r["plant.k_e"] for r in rows] == ["50", "-1"]
    ok, bad = rows
    assert ok["within_5pct_2mm"] and ok["error"] == "" and ok["steady_force_error"] < 0.05
    assert not bad["within_5pct_2mm"] and not bad["settled"]
    assert "k_e = -1.0 is outside the valid range" in bad["error"]
    assert timing["runs"] > 0 and timing["startup"] > 0


def test_serial_sweep_reuses_one_fmu_pair_and_matches(plant_fmu, controller_fmu):
    grid = {"controller.k_I": ["15", "500", "15"]}
    rows = run_sweep("case1", grid, plant_fmu, controller_fmu, t_end=6.0, serial=True)
    assert rows[0]["within_5pct_2mm"] and not rows[1]["within_5pct_2mm"]
    assert not rows[1]["settled"] and rows[1]["error"]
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
    assert (tmp_path / "sw" / "sweep.png").exists()     # content: tests/test_figures.py
    assert "2 runs in" in res.stdout


def test_sweep_on_a_separate_cluster_needs_no_fmu_files(tmp_path, plant_fmu, controller_fmu):
    """A `dask scheduler` and a `dask worker` started as their own processes in another
    folder; the FMUs go by content, so the client's copies are deleted before the
    sweep is submitted and the worker never sees a path of the client's."""
    import shutil
    import time as _time
    from pathlib import Path

    from orchestrator.sweep import FmuBlob

    dask = shutil.which("dask", path=str(Path(sys.executable).parent))
    if dask is None:
        pytest.skip("the dask command is not installed")
    work = tmp_path / "cluster"
    work.mkdir()
    sched_file = work / "scheduler.json"
    env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1")
    procs = [subprocess.Popen([dask, "scheduler", "--scheduler-file", str(sched_file),
                               "--port", "0", "--dashboard-address", ":0"], cwd=work,
                              env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        for _ in range(300):
            if sched_file.exists():
                break
            _time.sleep(0.1)
        procs.append(subprocess.Popen([dask, "worker", "--scheduler-file", str(sched_file),
                                       "--nworkers", "1", "--nthreads", "1",
                                       "--dashboard-address", ":0"], cwd=work, env=env,
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        import json
        from distributed import Client
        address = json.loads(sched_file.read_text())["address"]
        with Client(address, timeout=60) as c:
            c.wait_for_workers(1, timeout=60)
        copies = []
        for f in (plant_fmu, controller_fmu):
            copies.append(tmp_path / Path(f).name)
            shutil.copy(f, copies[-1])
        blobs = [FmuBlob.from_path(p) for p in copies]
        for p in copies:
            p.unlink()                                  # gone before submission
        rows = run_sweep("case2", {"plant.k_e": ["50", "100"]}, *blobs, t_end=6.0,
                         scheduler=address)
        assert [r["error"] for r in rows] == ["", ""]
        assert all(r["within_5pct_2mm"] for r in rows), rows
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()


def test_batched_tasks_give_the_serial_rows_in_grid_order(plant_fmu, controller_fmu):
    """Several runs per dask task (run_batch): the rows are the serial sweep's, in grid
    order, whatever the batch (3 over 5 runs: a short last task), and progress counts
    runs, not tasks."""
    from orchestrator.sweep import batch_size

    grid = {"plant.k_e": ["30", "50", "-1", "100", "200"]}
    keys = ("plant.k_e", "steady_force_error", "steady_position_error", "settled", "error")
    serial = run_sweep("case2", grid, plant_fmu, controller_fmu, t_end=2.0, serial=True)
    seen, timing = [], {}
    rows = run_sweep("case2", grid, plant_fmu, controller_fmu, t_end=2.0, workers=2,
                     batch=3, timing=timing, progress=lambda d, n: seen.append((d, n)))
    assert timing["batch"] == 3
    assert [[r[k] for k in keys] for r in rows] == [[r[k] for k in keys] for r in serial]
    assert sorted(seen) == [(2, 5), (5, 5)] or sorted(seen) == [(3, 5), (5, 5)]
    assert batch_size(16, 2) == 2 and batch_size(5, 2) == 1 and batch_size(100, 3) == 9
    assert batch_size(16, 2, 5) == 5


def test_the_tasks_are_dealt_to_every_worker(plant_fmu, controller_fmu, monkeypatch):
    """A sweep of four tasks on two workers: the tasks are dealt to the workers in turn
    (each submitted with the next worker as its preference, others allowed), and each
    worker runs two."""
    import logging

    import distributed
    from distributed import Client, LocalCluster, get_task_stream

    asked = []
    submit = distributed.Client.submit

    def recording(self, fn, *args, **kwargs):
        if getattr(fn, "__name__", "") == "run_batch":
            asked.append((kwargs.get("workers"), kwargs.get("allow_other_workers")))
        return submit(self, fn, *args, **kwargs)

    monkeypatch.setattr(distributed.Client, "submit", recording)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=":0", silence_logs=logging.ERROR) as cluster, \
            Client(cluster) as client:
        names = list(client.nthreads())
        with get_task_stream(client) as ts:
            rows = run_sweep("case2", {"plant.k_e": ["30", "50", "100", "200"]}, plant_fmu,
                             controller_fmu, t_end=1.0, scheduler=cluster.scheduler_address,
                             batch=1)
        ran = [r["worker"] for r in ts.data if r["key"].startswith("run_batch")]
    assert [r["error"] for r in rows] == [""] * 4
    assert asked == [([names[i % 2]], True) for i in range(4)]
    assert sorted(ran.count(w) for w in set(ran)) == [2, 2], ran


def test_warm_up_makes_a_short_run_and_says_whether_the_pair_works(plant_fmu,
                                                                   controller_fmu):
    """warm_up: True when the FMU pair runs the case (and the pair stays for the runs),
    False when it cannot be made (a value out of range), without raising."""
    from orchestrator.sweep import run_one, warm_up

    cache: dict = {}
    try:
        assert warm_up("case2", plant_fmu, controller_fmu, cache=cache)
        assert len(cache) == 1
        sim = next(iter(cache.values()))
        row = run_one("case2", {"plant.k_e": "60"}, plant_fmu, controller_fmu, 1.0,
                      cache=cache)                       # the runs use that pair
        assert row["error"] == "" and list(cache.values()) == [sim]
        assert not warm_up("case2", plant_fmu, controller_fmu, cache={},
                           fixed={"plant.k_e": "-1"})
    finally:
        for s in cache.values():
            s.free()


def _design_threads_env():
    return os.environ.get("FLEXARM_DESIGN_THREADS")


def test_local_workers_design_on_one_thread(plant_fmu, controller_fmu, monkeypatch):
    """The sweep's own local cluster has one worker per core, so its workers get
    FLEXARM_DESIGN_THREADS=1 (a design there does not start threads of its own); a value
    the user set is left to them."""
    import distributed

    seen = []
    local = distributed.LocalCluster

    def recording(*args, **kwargs):
        cluster = local(*args, **kwargs)
        with distributed.Client(cluster) as c:
            got = c.run(_design_threads_env)      # read in each worker's own environment
            seen.append(sorted(set(got.values()), key=str))
        return cluster

    monkeypatch.setattr(distributed, "LocalCluster", recording)
    grid = {"plant.k_e": ["50"]}
    monkeypatch.delenv("FLEXARM_DESIGN_THREADS", raising=False)
    run_sweep("case2", grid, plant_fmu, controller_fmu, t_end=0.5, workers=2)
    monkeypatch.setenv("FLEXARM_DESIGN_THREADS", "2")
    run_sweep("case2", grid, plant_fmu, controller_fmu, t_end=0.5, workers=2)
    assert seen == [["1"], ["2"]]
