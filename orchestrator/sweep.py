"""Parameter sweeps on dask: every combination of a grid is a separate co-simulation.

    python -m orchestrator sweep case1 --grid plant.k_e=20,50,100,200 \\
        --grid controller.k_F=10,30 [--scheduler ADDRESS] [--workers 2]

Runs go to dask worker *processes* (never threads: every FMU's Python code in one
interpreter shares the GIL and the module cache): a local cluster by default, or an
existing dask.distributed scheduler.  Each worker keeps one pair of FMU instances and
resets them between runs.  A run that fails is recorded with its error and the sweep
goes on.  Output: sweep.csv (parameters and figures of merit, one row per run),
sweep.units.json (their units and criteria), summary.json and sweep.png.  A row is ``settled`` by the one criterion (flexarm.closedloop.settled, as
the summary's); the maps mark the looser band ``within_5pct_2mm``.
"""
from __future__ import annotations

import csv
import hashlib
import itertools
import logging
import os
import tempfile
import time
from pathlib import Path
from dataclasses import dataclass
from typing import Callable, Dict, List, Optional, Sequence

import numpy as np

__all__ = ["parse_grid", "run_sweep", "run_one", "run_batch", "batch_size", "warm_up",
           "write_table", "write_units", "plot_sweep", "SweepInterrupted",
           "DEFAULT_CONNECT_TIMEOUT", "need_dask"]

#: seconds to wait for an existing scheduler (--scheduler) to answer (--connect-timeout)
DEFAULT_CONNECT_TIMEOUT = 5.0


class SweepInterrupted(Exception):
    """Ctrl-C during a sweep: ``rows`` are the runs that finished (grid order), of
    ``total``."""

    def __init__(self, rows: List[Dict[str, object]], total: int):
        super().__init__(f"interrupted after {len(rows)} of {total} runs")
        self.rows, self.total = rows, total


def need_dask() -> None:
    """ValueError with the install command when dask.distributed is missing."""
    try:
        import distributed  # noqa: F401
    except ImportError:
        raise ValueError('the sweep runs on dask, which is not installed: pip install '
                         '"flexarm[sweep]" (or run it without dask: --serial)') from None

#: the band of the sweep maps, ``within_5pct_2mm``: a completed run whose |f - f_inf|
#: stays below BAND_FORCE |f_inf| and |p - p_inf| below BAND_POSITION [m] over its last
#: second (looser than ``settled``, 1 % and 1 mm)
BAND_FORCE = 0.05
BAND_POSITION = 2e-3


def parse_grid(items: Sequence[str]) -> Dict[str, List[str]]:
    """``FMU.NAME=v1,v2,...`` strings -> {'FMU.NAME': [values]} (names checked)."""
    from .scenarios import parse_overrides

    grid = {}
    for item in items:
        key, eq, values = item.partition("=")
        vals = [v.strip() for v in values.split(",") if v.strip()]
        if not eq or not vals:
            raise ValueError(f"--grid {item!r}: expected FMU.NAME=v1,v2,...")
        for v in vals:                                  # names and every value, checked
            parse_overrides([f"{key}={v}"], flag="--grid")
        grid[key] = vals
    return grid


@dataclass(frozen=True)
class FmuBlob:
    """An FMU by content: its bytes and their SHA-256, shipped to dask workers so that a
    worker needs only the package installed, not the client's files."""
    name: str
    digest: str
    data: bytes

    @classmethod
    def from_path(cls, path) -> "FmuBlob":
        data = Path(path).read_bytes()
        return cls(Path(path).name, hashlib.sha256(data).hexdigest(), data)

    def local_path(self) -> str:
        """This FMU as a file on this machine, written once per content (a cache folder
        under the temporary directory; concurrent writers are safe)."""
        d = Path(tempfile.gettempdir()) / "flexarm_fmu_cache"
        d.mkdir(exist_ok=True)
        path = d / f"{self.digest[:16]}-{self.name}"
        if not path.exists():
            fd, tmp = tempfile.mkstemp(dir=d, suffix=".tmp")
            with os.fdopen(fd, "wb") as fh:
                fh.write(self.data)
            os.replace(tmp, path)
        return str(path)


def _path(fmu) -> str:
    return fmu.local_path() if isinstance(fmu, FmuBlob) else str(fmu)


def run_one(case: str, combo: Dict[str, str], plant_fmu: str, controller_fmu: str,
            t_end: float, fast_control: bool = True, cache: Optional[dict] = None,
            fixed: Optional[Dict[str, str]] = None) -> Dict[str, object]:
    """One co-simulation of the sweep; never raises: errors are part of the record.
    ``fixed`` ({"FMU.NAME": value}, e.g. the CLI's --set) applies under ``combo``; the
    record holds ``combo``'s values.

    The FMU pair is created once per dask worker (or per ``cache`` dict outside dask)
    and reset between runs."""
    from .results import summarize
    from .scenarios import checked_values, scenario_with

    row: Dict[str, object] = dict(combo)
    t0 = time.perf_counter()
    try:
        plant_set, ctrl_set = scenario_with(case, {**(fixed or {}), **combo}, fast_control)
        pv, cv = checked_values(plant_set, ctrl_set)
        sim = _worker_sim(_path(plant_fmu), _path(controller_fmu), plant_set, ctrl_set,
                          cache)
        res = sim.run(t_end)
        s = summarize(res, pv, cv, case)
        ss = s["steady_state_last_1s"]
        failed = ss is None
        fnorm = 1.0 if failed else max(float(np.linalg.norm(
            s["equilibrium_eqn25"]["f_inf"])), 1e-12)
        band = (not failed and np.isfinite(ss["max_force_error"])
                and ss["max_force_error"] < BAND_FORCE * fnorm
                and ss["max_position_error"] < BAND_POSITION)
        row.update(steady_force_error=None if failed else ss["max_force_error"],
                   steady_position_error=None if failed else ss["max_position_error"],
                   settled=not failed and ss["settled"],
                   force_within_2pct_from=None if failed else s["force_within_2pct_from"],
                   within_5pct_2mm=bool(band), error=res.error or "",
                   loop_time=res.wall_time)
    except Exception as exc:                              # recorded, the sweep goes on
        row.update(steady_force_error=None, steady_position_error=None, settled=False,
                   force_within_2pct_from=None, within_5pct_2mm=False, error=f"{exc}",
                   loop_time=None)
    row["wall_time"] = time.perf_counter() - t0
    return row


def run_batch(case: str, combos: List[Dict[str, str]], plant_fmu, controller_fmu,
              t_end: float, fast_control: bool = True,
              fixed: Optional[Dict[str, str]] = None) -> List[Dict[str, object]]:
    """:func:`run_one` for each of ``combos`` in order, on this worker's FMU pair: one
    dask task for several runs, so the scheduler's cost per task is paid once for them."""
    return [run_one(case, c, plant_fmu, controller_fmu, t_end, fast_control, fixed=fixed)
            for c in combos]


def batch_size(n_runs: int, n_workers: int, batch: Optional[int] = None) -> int:
    """Runs per dask task: ``batch`` when given, else ``n_runs`` spread as four tasks
    per worker (at least 1): few enough that dask's cost per task (a few ms to tens of
    ms on a loaded machine, beside a case's 0.1-s loop) stays small, enough that the
    workers end together and progress, and Ctrl-C, keep a task's granularity."""
    if batch is not None:
        return max(1, int(batch))
    return max(1, -(-n_runs // (4 * max(1, n_workers))))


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


#: the length [s] of :func:`warm_up`'s run: ten samples of the cases' T_s = 5 ms, two at
#: T_s = 25 ms
WARM_UP_T = 0.05


def warm_up(case: str, plant_fmu, controller_fmu, fast_control: bool = True,
            cache: Optional[dict] = None, fixed: Optional[Dict[str, str]] = None) -> bool:
    """Load and initialize this worker's FMU pair (or ``cache``'s) at the case's own
    parameters (with ``fixed``) and make one run of :data:`WARM_UP_T` s through
    :func:`run_one`, before any run: the process's first FMU load (its own copy of
    flexarm, numpy and scipy) and the first validation, loop and summary then belong to
    the sweep's start, not to its first run (on a dask worker the first run's overhead
    fell from 1.1-1.5 loops to 0.6-1.2 in benchmarks/sweep_speed.py; what remains is
    the first run of each new controller parameter set, which reads its design and
    checks from the disk cache).
    Never raises: False when the pair could not be made (the runs then say why)."""
    row = run_one(case, {}, plant_fmu, controller_fmu, WARM_UP_T, fast_control, cache,
                  fixed)
    return row["loop_time"] is not None


def run_sweep(case: str, grid: Dict[str, List[str]], plant_fmu, controller_fmu,
              t_end: float = 10.0, fast_control: bool = True,
              scheduler: Optional[str] = None, workers: int = 2,
              serial: bool = False, timing: Optional[dict] = None,
              progress: Optional[Callable[[int, int], None]] = None,
              fixed: Optional[Dict[str, str]] = None,
              connect_timeout: float = DEFAULT_CONNECT_TIMEOUT,
              stop: Optional[Callable[[], bool]] = None,
              batch: Optional[int] = None) -> List[Dict[str, object]]:
    """Every combination of ``grid`` (over the values ``fixed``, {"FMU.NAME": value});
    rows in grid order.  The FMUs (paths or :class:`FmuBlob`) go to dask workers by
    content, once per worker.  ``timing`` (a dict) receives 'startup' (cluster start,
    connection and each worker's first FMU load, :func:`warm_up`) and 'runs' (the runs
    themselves) [s]; ``progress(done, total)`` is called as runs finish.  An existing ``scheduler`` that does not answer within
    ``connect_timeout`` s, or a missing dask, is a ValueError with one line.  Ctrl-C
    (KeyboardInterrupt, or ``stop()`` true after a serial run: the interrupt reached an
    FMU) raises :class:`SweepInterrupted` with the runs finished so far (on dask: those of
    the finished tasks).  ``batch``: runs per dask task (:func:`batch_size`; None: four
    tasks per worker)."""
    timing = {} if timing is None else timing
    keys = list(grid)
    combos = [dict(zip(keys, vals)) for vals in itertools.product(*grid.values())]
    t0 = time.perf_counter()
    if serial:
        cache: dict = {}
        rows = []
        try:
            warm_up(case, plant_fmu, controller_fmu, fast_control, cache, fixed)
            if stop is not None and stop():         # the warm-up saw the interrupt
                raise KeyboardInterrupt
            timing["startup"] = time.perf_counter() - t0
            t0 = time.perf_counter()
            for c in combos:
                row = run_one(case, c, plant_fmu, controller_fmu, t_end, fast_control,
                              cache, fixed)
                if stop is not None and stop():     # the run in flight saw the interrupt
                    raise KeyboardInterrupt
                rows.append(row)
                if progress is not None:
                    progress(len(rows), len(combos))
            return rows
        except KeyboardInterrupt:
            raise SweepInterrupted(rows, len(combos)) from None
        finally:
            timing["runs"] = time.perf_counter() - t0
            for sim in cache.values():
                sim.free()
    need_dask()
    from distributed import Client, LocalCluster, as_completed

    blobs = [f if isinstance(f, FmuBlob) else FmuBlob.from_path(f)
             for f in (plant_fmu, controller_fmu)]
    cluster = None
    try:
        if scheduler:
            try:
                client = Client(scheduler, timeout=connect_timeout)
            except (OSError, TimeoutError, ValueError, TypeError) as exc:
                why = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
                raise ValueError(f"--scheduler {scheduler}: no dask scheduler answered "
                                 f"within {connect_timeout:g} s ({why}); check the address "
                                 "or raise --connect-timeout") from None
        else:
            # the workers' own warnings off (errors stay): on Ctrl-C each cancelled task
            # logged one, beside the sweep's one error line
            # one worker per core: a controller that designs its gains there does it on
            # one thread (flexarm.design.design_threads), unless the user says otherwise
            env = {} if "FLEXARM_DESIGN_THREADS" in os.environ else \
                {"FLEXARM_DESIGN_THREADS": "1"}
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   dashboard_address=":0", silence_logs=logging.ERROR,
                                   env=env)
            client = Client(cluster)
    except KeyboardInterrupt:
        if cluster is not None:
            cluster.close()
        raise SweepInterrupted([], len(combos)) from None
    futures = []
    t1 = time.perf_counter()
    try:
        shipped = client.scatter(blobs, broadcast=True)     # each worker gets them once
        # every worker loads its FMU pair first, all at once (see warm_up)
        client.gather([client.submit(warm_up, case, *shipped, fast_control, fixed=fixed,
                                     workers=[w], allow_other_workers=False, pure=False)
                       for w in client.nthreads()])
        timing["startup"] = time.perf_counter() - t0
        t1 = time.perf_counter()
        # every worker (scheduler_info() lists at most 5 in some dask releases)
        names = list(client.nthreads())
        size = batch_size(len(combos), len(names), batch)
        chunks = [combos[i:i + size] for i in range(0, len(combos), size)]
        timing["batch"] = size
        # the tasks dealt out to the workers in turn, so each gets its share by
        # construction (a preference: a lost worker leaves its tasks to the others).
        # Left to itself the scheduler once gave both tasks of a 2-task sweep to one
        # worker (2 workers / serial 1.09; not seen again in two more runs)
        futures = [client.submit(run_batch, case, chunk, *shipped, t_end, fast_control,
                                 fixed=fixed, pure=False,
                                 workers=[names[i % len(names)]] if names else None,
                                 allow_other_workers=bool(names))
                   for i, chunk in enumerate(chunks)]
        runs_in = {fut.key: len(chunk) for fut, chunk in zip(futures, chunks)}
        done = 0
        for fut in as_completed(futures):
            done += runs_in[fut.key]
            if progress is not None:
                progress(done, len(combos))
        rows = [row for part in client.gather(futures) for row in part]
        timing["runs"] = time.perf_counter() - t1
        return rows
    except KeyboardInterrupt:
        finished = [f for f in futures if f.status == "finished"]
        client.cancel([f for f in futures if f.status != "finished"])
        rows = [row for part in client.gather(finished) for row in part] if finished else []
        timing["runs"] = time.perf_counter() - t1
        raise SweepInterrupted(rows, len(combos)) from None
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def write_units(path: Path, grid: Dict[str, List[str]], extra: Optional[Dict] = None
                ) -> Path:
    """sweep.units.json beside sweep.csv: the unit of every column and the criteria of
    ``settled``, ``within_5pct_2mm`` and ``force_within_2pct_from`` (``extra`` is added,
    e.g. the case, t_end and --set)."""
    import json

    from flexarm.closedloop import SETTLE_FORCE, SETTLE_POSITION, SETTLE_WINDOW

    units = {k: _unit(k) for k in grid}
    units.update(steady_force_error="N", steady_position_error="m", settled="1",
                 force_within_2pct_from="s", within_5pct_2mm="1", error="",
                 loop_time="s", wall_time="s")
    criteria = {
        "steady_force_error": f"max |f_i - f_inf,i| over the last {SETTLE_WINDOW:g} s (eqn "
                              "26's f_inf)",
        "steady_position_error": f"max |p_i - p_inf,i| over the last {SETTLE_WINDOW:g} s "
                                 "(eqn 25's p_inf)",
        "settled": f"steady_force_error < {SETTLE_FORCE:g} |f_inf| and "
                   f"steady_position_error < {SETTLE_POSITION:g} m "
                   "(flexarm.closedloop.settled, as summary.json)",
        "within_5pct_2mm": f"a completed run with steady_force_error < {BAND_FORCE:g} "
                           f"|f_inf| and steady_position_error < {BAND_POSITION:g} m (the "
                           "band of sweep.png)",
        "force_within_2pct_from": "the time from which |f - f_inf| stays below 0.02 |f_inf|",
        "error": "why a run stopped (empty: it ran to t_end)",
        "loop_time": "wall time of the co-simulation loop",
        "wall_time": "wall time of the run with its set-up and summary",
    }
    data = {"units": units, "criteria": criteria, **(extra or {})}
    Path(path).write_text(json.dumps(data, indent=1) + "\n")
    return Path(path)


def _unit(key: str) -> str:
    from flexarm_fmi.tables import CONTROLLER_TABLE, PLANT_TABLE

    fmu, _, name = key.partition(".")
    table = PLANT_TABLE if fmu == "plant" else CONTROLLER_TABLE
    return next(((v.unit or "1") if v.type == "Real" else "1" for v in table
                 if v.name == name), "1")


def write_table(rows: List[Dict[str, object]], path: Path) -> Path:
    fields = list(rows[0]) if rows else []
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=fields, quoting=csv.QUOTE_NONNUMERIC)
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if v is None else v) for k, v in r.items()})
    return Path(path)


def _axis_label(key: str) -> str:
    """'plant.k_e [N/m]' from the FMU tables."""
    from flexarm_fmi.tables import CONTROLLER_TABLE, PLANT_TABLE

    fmu, _, name = key.partition(".")
    table = PLANT_TABLE if fmu == "plant" else CONTROLLER_TABLE
    unit = next((v.unit for v in table if v.name == name and v.type == "Real"), None)
    return f"{key} [{unit}]" if unit and unit != "1" else key


def plot_sweep(rows: List[Dict[str, object]], grid: Dict[str, List[str]], path: Path,
               title: str, run_id: Optional[str] = None) -> Path:
    """:func:`sweep_figure` as a PNG file (``run_id`` in its metadata)."""
    import matplotlib.pyplot as plt

    from .results import png_metadata

    fig = sweep_figure(rows, grid, title)
    fig.savefig(path, dpi=110, metadata=png_metadata(run_id, title))
    plt.close(fig)
    return Path(path)


def sweep_figure(rows: List[Dict[str, object]], grid: Dict[str, List[str]], title: str):
    """Two parameters: a map (first grid axis horizontal, second vertical) of the runs
    ``within_5pct_2mm``, coloured by the steady-state force error.  One parameter: the
    steady-state force error against it.  Crosses mark the runs outside that band or
    failed; axes carry units."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import NullFormatter

    keys = list(grid)
    fig, ax = plt.subplots(figsize=(6.4, 4.2 + 0.2 * title.count("\n")))
    xs = [float(v) for v in grid[keys[0]]]

    def scale(axis, values, setter):
        if all(v > 0 for v in values) and max(values) / min(values) > 3:
            setter("log")
            axis.set_minor_formatter(NullFormatter())
        axis.set_ticks(sorted(set(values)), [f"{v:g}" for v in sorted(set(values))])

    if len(keys) == 1:
        ok = [r for r in rows if r["within_5pct_2mm"]]
        ax.plot([float(r[keys[0]]) for r in ok],
                [max(float(r["steady_force_error"]), 1e-12) for r in ok], "o", ms=8,
                label="within 5 % / 2 mm")
        bad = [float(r[keys[0]]) for r in rows if not r["within_5pct_2mm"]]
        if bad:
            top = max([float(r["steady_force_error"]) for r in ok] or [1.0]) * 10
            ax.plot(bad, [top] * len(bad), "x", color="red", ms=10, label="outside / failed")
        ax.set_yscale("log")
        ax.set_ylabel("steady-state force error, last second [N]")
        ax.legend()
    else:
        ys = [float(v) for v in grid[keys[1]]]
        sc = None
        for r in rows:
            x, y = float(r[keys[0]]), float(r[keys[1]])
            if r["within_5pct_2mm"]:
                err = max(float(r["steady_force_error"]), 1e-12)
                sc = ax.scatter(x, y, c=[np.log10(err)], cmap="viridis", vmin=-9, vmax=-1,
                                s=140, marker="o")
            else:
                ax.scatter(x, y, c="red", s=140, marker="x")
        scale(ax.yaxis, ys, ax.set_yscale)
        ax.set_ylabel(_axis_label(keys[1]))
        if sc is not None:
            fig.colorbar(sc, ax=ax, label="log10 steady force error [N]")
    scale(ax.xaxis, xs, ax.set_xscale)
    ax.set_xlabel(_axis_label(keys[0]))
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig
