"""The operating envelope of both schemes, through the FMUs (issue: off the design point).

    python benchmarks/envelope.py [--workers 2] [--t-end 10] [--out docs/envelope]

Each dimension is varied from the case's preset, and the plant's k_e is crossed with the
extremes of the others.  Changes told to the controller (payload, EI, goal, force, T_s,
gains) run with fast_gains = 4: the controller designs its gains for them at
initialization.  k_e is the plant's alone (the controller assumes k_e_nominal = 50 N/m).
A run settles when over its last second |f - f_d| < 1 % of |f_d| and the tip is within
1 mm of eqn 25 (flexarm.closedloop.settled, the ``settled`` of the orchestrator's
summary and sweep).  Combinations whose task has static equilibria (eqn 25, along the path)
beyond the arm's reach, or with a link deflected beyond the plant model's validity
(0.3 of its length), are left out and listed with the reason.  Rows that tell the
controller nothing are also linearized at the goal (goal_radius): a 10-s run can hide a
slow growth.  Writes envelope.csv and
envelope.md (the table) into --out; ``--markdown-only`` rewrites the table from the csv;
``--compare CHANGE`` reruns matching rows and prints their residuals beside the csv's.
Residuals are printed with two digits, one for designed rows (:data:`RESIDUAL_DIGITS`:
why).
"""
from __future__ import annotations

import argparse
import csv
import sys
import time
from pathlib import Path

from flexarm.design import task_validity
from flexarm.presets import SLOW
from flexarm_fmi import convert

ROOT = Path(__file__).resolve().parents[1]


def combos(case: str):
    """(dimension, {FMU.NAME: value}) of the envelope for one case."""
    scheme = 1 if case == "case1" else 2
    told = {"controller.fast_gains": "4"}
    out = [("k_e (plant only)", {"plant.k_e": str(k)}) for k in (20, 30, 50, 100, 200, 500)]
    out += [("payload m_p", {"arm.m_p": str(m), **told}) for m in (0.0, 0.1, 0.3, 0.5)]
    out += [("EI, both links", {"arm.EI[1]": str(e), "arm.EI[2]": str(e), **told})
            for e in (5.0, 10.0, 20.0)]
    out += [("f_goal", {"controller.f_goal[1]": str(f), **told}) for f in (1.0, 5.0, 10.0)]
    out += [("p_goal y", {"controller.p_goal[2]": str(y), **told}) for y in (-0.5, -0.2)]
    out += [("T_s", {"controller.T_s": str(t), **told}) for t in (0.002, 0.005, 0.01)]
    slow = SLOW[scheme]
    out += [("k_P x 1/2, x 2", {"controller.k_P": str(slow["k_P"] * a), **told})
            for a in (0.5, 2.0)]
    # the force gains: eqn 21's k_F, k_I (scheme 1), eqn 31's compliance k_A, k_V (scheme 2)
    for name in (("k_F", "k_I") if scheme == 1 else ("k_A", "k_V")):
        out += [(f"{name} x 1/2, x 2", {f"controller.{name}": str(slow[name] * a), **told})
                for a in (0.5, 2.0)]
    out += [("unmodelled dynamics: plant 3 modes per link", {"plant.modes_per_link": "3"}),
            ("unmodelled dynamics x k_e = 20", {"plant.modes_per_link": "3", "plant.k_e": "20"}),
            ("unmodelled dynamics x k_e = 500", {"plant.modes_per_link": "3", "plant.k_e": "500"}),
            ("unmodelled dynamics, 2 % damped", {"plant.modes_per_link": "3",
                                                 "plant.zeta_unmodelled": "0.02"}),
            ("unmodelled dynamics, 2 % damped x k_e = 20",
             {"plant.modes_per_link": "3", "plant.zeta_unmodelled": "0.02", "plant.k_e": "20"}),
            ("unmodelled dynamics, 2 % damped x k_e = 500",
             {"plant.modes_per_link": "3", "plant.zeta_unmodelled": "0.02", "plant.k_e": "500"}),
            ("10 % mismatch m_p (plant 0.11)", {"plant.m_p": "0.11"}),
            ("10 % mismatch EI (plant 11)", {"plant.EI[1]": "11", "plant.EI[2]": "11"})]
    for k in (20, 500):
        for extra in ({"arm.m_p": "0.0"}, {"arm.m_p": "0.5"}, {"arm.EI[1]": "5", "arm.EI[2]": "5"},
                      {"arm.EI[1]": "20", "arm.EI[2]": "20"}, {"controller.f_goal[1]": "1"},
                      {"controller.f_goal[1]": "10"}):
            out.append((f"k_e = {k} x extreme", {"plant.k_e": str(k), **extra, **told}))
    return out


def outside_model(case: str, combo) -> str | None:
    """Why the run's task cannot be held inside the plant model, or None: its static
    equilibria on the plant's plane along the path (flexarm.design.task_validity) are
    beyond the arm's reach or deflect a link beyond the plant's validity bound."""
    from orchestrator.reference import build_inprocess
    from orchestrator.scenarios import scenario_with

    plant, _, _, _, cv = build_inprocess(*scenario_with(case, combo), controller=False)
    return task_validity(plant, convert.trajectory(cv))


def goal_radius(case: str, combo) -> float | None:
    """Spectral radius of the sampled loop linearized at the goal (eqn 25 on the plant's
    plane), with the torque at once as under the envelope's master, for a row that
    tells the controller nothing (the plant's k_e, unmodelled modes, a mismatch): the
    plant as it is, the controller with its preset gains on its own model.  A 10-s run
    can hide a slow growth that this shows.  None for rows whose gains the controller
    FMU designs at initialization."""
    if "controller.fast_gains" in combo:
        return None
    from flexarm.design import goal_point, loop_matrices, spectral_radius
    from orchestrator.reference import build_inprocess
    from orchestrator.scenarios import scenario_with

    plant, ctrl, *_ = build_inprocess(*scenario_with(case, combo))
    M = loop_matrices(plant, ctrl.params, goal_point(plant.contact, ctrl.params.trajectory),
                      ctrl_arm=ctrl.arm)
    return float(spectral_radius([M], ctrl.K1, ctrl.K2)[0])


#: significant digits of the residuals in envelope.md, rows not told to the controller /
#: rows whose gains the controller designs.  A rerun on one machine with the same
#: libraries gives envelope.csv bit for bit (any order of the rows, any worker, any BLAS
#: thread count; checked at 156f9ec and now: --compare).  156f9ec's table, written in another
#: environment, against its own code rerun here: the untold rows agree to 6-9 digits,
#: the designed rows by factors 0.94, 1.7, 1.9, 12 and 200 (5 rows): the quick design's
#: optimizer turns round-off into other gains, and the residual after 10 s (the tail of
#: a decaying transient) follows them.  This machine's rerun of 156f9ec equals the
#: present table to its digits: the issue's "53 of 60 differ" was that environment.
RESIDUAL_DIGITS = {"no": 2, "yes": 1}
#: the table's header line (tests/test_docs.py finds the table by it)
HEADER = ("| case | dimension | change | gains designed | settles | force error [N] | "
          "tip error [m] | radius at the goal (linearized) | failure |")
#: what the table's residuals are, above it
NOTE = ("Residuals: the largest force and tip errors over the last second of the run, "
        "against eqn 25. A rerun in one environment gives envelope.csv bit for bit "
        "(`python benchmarks/envelope.py --compare CHANGE`). Rows not told to the "
        "controller print two digits; rows whose gains the controller designs print one, "
        "after '~': with other numpy/scipy builds the designed gains differ at round-off, "
        "and the tail of the decaying transient with them, by up to a factor 200 "
        "(`RESIDUAL_DIGITS` in benchmarks/envelope.py, CHANGELOG).")


def residual(x, designed: str) -> str:
    """A residual as envelope.md prints it (:data:`RESIDUAL_DIGITS`), '' for none."""
    if x in (None, ""):
        return ""
    return ("~" if designed == "yes" else "") + \
        f"{float(x):.{RESIDUAL_DIGITS[designed] - 1}e}"


def table_lines(table) -> list:
    """envelope.md's note and table of the rows of envelope.csv (dicts, values as
    written or read back as text)."""
    lines = [NOTE, "", HEADER, "|---|---|---|---|---|---|---|---|---|"]
    for t in table:
        rho = None if t["goal_radius"] in (None, "") else float(t["goal_radius"])
        rs = "" if rho is None else (f"**{rho:.4f}**" if rho >= 1.0 else f"{rho:.4f}")
        settled = t["settled"] in (True, "True")
        lines.append(f"| {t['case']} | {t['dimension']} | {t['change']} | {t['designed']} | "
                     f"{'yes' if settled else '**no**'} | "
                     f"{residual(t['force_error_N'], t['designed'])} | "
                     f"{residual(t['position_error_m'], t['designed'])} | {rs} | "
                     f"{t['error'].split(';')[0][:60]} |")
    return lines


def rewrite_table(out: Path) -> None:
    """envelope.md's note and table again from envelope.csv in ``out`` (the text above
    kept): ``--markdown-only``, for a change of how the table prints, without a rerun."""
    with open(out / "envelope.csv", newline="") as fh:
        table = list(csv.DictReader(fh))
    md = (out / "envelope.md").read_text()
    head = md[:min(md.index(HEADER), md.find(NOTE[:30]) % (len(md) + 1))]
    (out / "envelope.md").write_text(head + "\n".join(table_lines(table)) + "\n")


def compare(out: Path, changes, t_end: float) -> int:
    """Rerun the csv's rows whose change contains one of ``changes`` (serially, the FMU
    pair reused as a dask worker reuses it) and print the residuals beside the csv's."""
    from orchestrator.cli import default_fmu_dir, ensure_fmus
    from orchestrator.sweep import run_one

    plant_fmu, ctrl_fmu = ensure_fmus(default_fmu_dir())
    with open(out / "envelope.csv", newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if any(c in r["change"] for c in changes)]
    by_change = {(case, " ".join(f"{k}={v}" for k, v in cb.items()
                              if k != "controller.fast_gains")): cb
              for case in ("case1", "case2") for _, cb in combos(case)}
    cache: dict = {}
    print("case change designed: force error csv / rerun, tip error csv / rerun")
    for r in rows:
        got = run_one(r["case"], by_change[(r["case"], r["change"])], str(plant_fmu),
                      str(ctrl_fmu), t_end, cache=cache)
        cells = []
        for key, col in (("force_error_N", "steady_force_error"),
                         ("position_error_m", "steady_position_error")):
            a, b = float(r[key]), got[col]
            cells.append(f"{a!r} / {b!r} ({'identical' if a == b else f'x {b / a:.4g}'})")
        print(f"{r['case']} {r['change']} {r['designed']}: {cells[0]}, {cells[1]}",
              flush=True)
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--t-end", type=float, default=10.0)
    ap.add_argument("--out", default=str(ROOT / "docs" / "envelope"))
    ap.add_argument("--markdown-only", action="store_true",
                    help="rewrite envelope.md's table from envelope.csv (no runs)")
    ap.add_argument("--compare", metavar="CHANGE", action="append", default=[],
                    help="rerun the rows of envelope.csv whose change contains CHANGE, one "
                    "after the other in this process, and print their residuals beside the "
                    "csv's (no file written)")
    args = ap.parse_args(argv)
    if args.markdown_only:
        rewrite_table(Path(args.out))
        return 0
    if args.compare:
        return compare(Path(args.out), args.compare, args.t_end)
    from distributed import Client, LocalCluster, as_completed

    from orchestrator.cli import default_fmu_dir, ensure_fmus
    from orchestrator.sweep import FmuBlob, run_one

    plant_fmu, ctrl_fmu = ensure_fmus(default_fmu_dir())
    jobs, skipped = [], []
    for case in ("case1", "case2"):
        for dim, combo in combos(case):
            why = outside_model(case, combo)
            if why is None:
                jobs.append((case, dim, combo))
            else:
                skipped.append((case, combo, why))
    t0 = time.perf_counter()
    radii = [goal_radius(case, combo) for case, _, combo in jobs]
    with LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True,
                      dashboard_address=":0") as cluster, Client(cluster) as client:
        blobs = client.scatter([FmuBlob.from_path(plant_fmu), FmuBlob.from_path(ctrl_fmu)],
                               broadcast=True)
        futs = [client.submit(run_one, case, combo, *blobs, args.t_end, pure=False)
                for case, _, combo in jobs]
        for i, _ in enumerate(as_completed(futs), 1):
            print(f"envelope: {i}/{len(futs)} runs done ({time.perf_counter() - t0:.0f} s)",
                  file=sys.stderr, flush=True)
        rows = client.gather(futs)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    table = []
    for (case, dim, combo), r, rho in zip(jobs, rows, radii):
        ef, ep, settled = r["steady_force_error"], r["steady_position_error"], r["settled"]
        table.append(dict(case=case, dimension=dim,
                          change=" ".join(f"{k}={v}" for k, v in combo.items()
                                          if k != "controller.fast_gains"),
                          designed="yes" if "controller.fast_gains" in combo else "no",
                          settled=settled, force_error_N=ef, position_error_m=ep,
                          goal_radius=rho, error=r["error"][:120]))
    with open(out / "envelope.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(table[0]))
        w.writeheader()
        w.writerows(table)
    lines = table_lines(table)
    summary = []
    for case in ("case1", "case2"):
        sub = [t for t in table if t["case"] == case]
        ok = sum(t["settled"] for t in sub)
        lin = [t for t in sub if t["goal_radius"] is not None]
        grows = [t["change"] for t in lin if t["settled"] and t["goal_radius"] >= 1.0]
        summary.append(f"{case}: {ok} of {len(sub)} settle ({100 * ok / len(sub):.0f} %); "
                       f"of the {len(lin)} rows not told to the controller, "
                       f"{sum(t['goal_radius'] < 1.0 for t in lin)} are stable at the goal "
                       "(linearized)" + (f"; settled in the run but growing slowly: "
                                         f"{len(grows)} ({', '.join(grows)})" if grows else ""))
    text = ("Measured with `python benchmarks/envelope.py` (10-s runs through the FMUs, "
            f"{time.perf_counter() - t0:.0f} s on 2 workers). " + "; ".join(summary) + ".\n\n"
            + "Left out, the task's own equilibria outside the plant model (no controller "
            "can hold them; `flexarm.design.task_validity`):" + ("".join(
                f"\n- {c} {' '.join(f'{k}={v}' for k, v in cb.items() if k != 'controller.fast_gains')}: {why}"
                for c, cb, why in skipped) or " none") + "\n\n" + "\n".join(lines) + "\n")
    (out / "envelope.md").write_text(text)
    print("\n".join(summary))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
