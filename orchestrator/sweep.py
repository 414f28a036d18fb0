"""Parameter sweeps on dask: every combination of a grid is a separate co-simulation.

    python -m orchestrator sweep case1 --grid plant.k_e=20,50,100,200 \\
        --grid controller.k_F=10,30 [--scheduler ADDRESS] [--workers 2]

Runs go to dask worker *processes* (never threads: every FMU's Python code in one
interpreter shares the GIL and the module cache): a local cluster by default, or an
existing dask.distributed scheduler.  Each worker keeps one pair of FMU instances and
resets them between runs.  A run that fails is recorded with its error and the sweep
goes on.  Output: sweep.csv (parameters and figures of merit, one row per run) and
sweep.png.
"""
from __future__ import annotations

import csv
import itertools
import time
from pathlib import Path
from typing import Dict, List, Optional, Sequence

import numpy as np

__all__ = ["parse_grid", "run_sweep", "run_one", "write_table", "plot_sweep"]

STABLE_FORCE = 0.05          # a run is "stable" when, over its last second, |f - f_inf|
STABLE_POSITION = 2e-3       # stays below 5 % of |f_d| and |p - p_inf| below 2 mm


def parse_grid(items: Sequence[str]) -> Dict[str, List[str]]:
    """``FMU.NAME=v1,v2,...`` strings -> {'FMU.NAME': [values]} (names checked)."""
    from .scenarios import parse_overrides

    grid = {}
    for item in items:
        key, eq, values = item.partition("=")
        vals = [v.strip() for v in values.split(",") if v.strip()]
        if not eq or not vals:
            raise ValueError(f"--grid {item!r}: expected FMU.NAME=v1,v2,...")
        parse_overrides([f"{key}={vals[0]}"])           # checks FMU and parameter name
        grid[key] = vals
    return grid


def run_one(case: str, combo: Dict[str, str], plant_fmu: str, controller_fmu: str,
            t_end: float, fast_control: bool = True, cache: Optional[dict] = None
            ) -> Dict[str, object]:
    """One co-simulation of the sweep; never raises: errors are part of the record.

    The FMU pair is created once per dask worker (or per ``cache`` dict outside dask)
    and reset between runs."""
    from .reference import build_inprocess
    from .results import summarize
    from .scenarios import parse_overrides, scenario

    row: Dict[str, object] = dict(combo)
    t0 = time.perf_counter()
    try:
        plant_set, ctrl_set = scenario(case, fast_control)
        over_p, over_c = parse_overrides(f"{k}={v}" for k, v in combo.items())
        plant_set.update(over_p)
        ctrl_set.update(over_c)
        *_, pv, cv = build_inprocess(plant_set, ctrl_set)  # validates every value
        sim = _worker_sim(plant_fmu, controller_fmu, plant_set, ctrl_set, cache)
        res = sim.run(t_end)
        s = summarize(res, pv, cv, case)
        ss = s["steady_state_last_1s"]
        fnorm = max(float(np.linalg.norm(s["equilibrium_eqn25"]["f_inf"])), 1e-12)
        stable = (res.error is None and np.isfinite(ss["max_force_error"])
                  and ss["max_force_error"] < STABLE_FORCE * fnorm
                  and ss["max_position_error"] < STABLE_POSITION)
        failed = res.error is not None
        row.update(steady_force_error=None if failed else ss["max_force_error"],
                   steady_position_error=None if failed else ss["max_position_error"],
                   settling_time_force=None if failed else s["settling_time_force_2pct"],
                   stable=bool(stable), error=res.error or "")
    except Exception as exc:                              # recorded, the sweep goes on
        row.update(steady_force_error=None, steady_position_error=None,
                   settling_time_force=None, stable=False, error=f"{exc}")
    row["wall_time"] = time.perf_counter() - t0
    return row


def _worker_sim(plant_fmu, controller_fmu, plant_set, ctrl_set, cache=None):
    """The FMU pair for this worker (dask) or this ``cache``: created on first use,
    then reset with the new parameters."""
    from .master import CoSimulation

    if cache is None:
        from distributed import get_worker
        worker = get_worker()
        cache = getattr(worker, "_flexarm_sims", None)
        if cache is None:
            cache = worker._flexarm_sims = {}
    key = (plant_fmu, controller_fmu)
    sim = cache.get(key)
    if sim is not None:
        try:
            sim.reset(plant_set, ctrl_set)
            return sim
        except Exception:                 # a broken pair is replaced
            sim.free()
            del cache[key]
            raise
    sim = CoSimulation(plant_fmu, controller_fmu, plant_set, ctrl_set)
    cache[key] = sim
    return sim


def run_sweep(case: str, grid: Dict[str, List[str]], plant_fmu: str, controller_fmu: str,
              t_end: float = 10.0, fast_control: bool = True,
              scheduler: Optional[str] = None, workers: int = 2,
              serial: bool = False, timing: Optional[dict] = None
              ) -> List[Dict[str, object]]:
    """Every combination of ``grid``; rows in grid order.  ``timing`` (a dict) receives
    'startup' (cluster start and connection) and 'runs' (the runs themselves) [s]."""
    timing = {} if timing is None else timing
    keys = list(grid)
    combos = [dict(zip(keys, vals)) for vals in itertools.product(*grid.values())]
    t0 = time.perf_counter()
    if serial:
        cache: dict = {}
        timing["startup"] = 0.0
        try:
            return [run_one(case, c, plant_fmu, controller_fmu, t_end, fast_control, cache)
                    for c in combos]
        finally:
            timing["runs"] = time.perf_counter() - t0
            for sim in cache.values():
                sim.free()
    from distributed import Client, LocalCluster

    cluster = None
    if scheduler:
        client = Client(scheduler)
    else:
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               dashboard_address=":0")
        client = Client(cluster)
    timing["startup"] = time.perf_counter() - t0
    try:
        t1 = time.perf_counter()
        futures = [client.submit(run_one, case, c, plant_fmu, controller_fmu, t_end,
                                 fast_control, pure=False) for c in combos]
        rows = client.gather(futures)
        timing["runs"] = time.perf_counter() - t1
        return rows
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def write_table(rows: List[Dict[str, object]], path: Path) -> Path:
    fields = list(rows[0]) if rows else []
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=fields, quoting=csv.QUOTE_NONNUMERIC)
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if v is None else v) for k, v in r.items()})
    return Path(path)


def plot_sweep(rows: List[Dict[str, object]], grid: Dict[str, List[str]], path: Path,
               title: str) -> Path:
    """Stability map (first grid axis horizontal, second vertical) coloured by the
    steady-state force error; crosses mark unstable or failed runs."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = list(grid)
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    xs = [float(v) for v in grid[keys[0]]]
    ys = [float(v) for v in grid[keys[1]]] if len(keys) > 1 else [0.0]
    for r in rows:
        x = float(r[keys[0]])
        y = float(r[keys[1]]) if len(keys) > 1 else 0.0
        if r["stable"]:
            err = max(float(r["steady_force_error"]), 1e-12)
            sc = ax.scatter(x, y, c=[np.log10(err)], cmap="viridis", vmin=-9, vmax=-1,
                            s=140, marker="o")
        else:
            ax.scatter(x, y, c="red", s=140, marker="x")
    from matplotlib.ticker import NullFormatter

    ax.set_xscale("log")
    if len(keys) > 1:
        ax.set_yscale("log")
        ax.set_yticks(ys, [f"{v:g}" for v in ys])
        ax.yaxis.set_minor_formatter(NullFormatter())
        ax.set_ylabel(keys[1])
    ax.set_xticks(xs, [f"{v:g}" for v in xs])
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_xlabel(keys[0])
    ax.set_title(title)
    if any(r["stable"] for r in rows):
        fig.colorbar(sc, ax=ax, label="log10 steady force error [N]")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)
