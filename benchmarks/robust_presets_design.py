"""Preset fast gains designed over every set they must hold (issue 21, item 1): the
presets' own design points, the model error and the undamped third modes at once.

    OPENBLAS_NUM_THREADS=1 nice python benchmarks/robust_presets_design.py --scheme N \
        --out FILE [--start FILE] [--starts 0] [--rounds 1 --scan 400 --scan-above 0.998]
        [--set k_D=8]
    python benchmarks/robust_presets_design.py --scheme N --check FILE [--check FILE2]

The sets:

- ``presets``: the presets' own design points, flexarm.design.robust_matrices (the
  task's path on every k_e of K_E_SET, the torque at once / 1 ms / 5 ms late; scheme 2
  also with u_f scaled by 0.7 and 1.4): 135 (scheme 1) or 405 (scheme 2) points;
- ``model error``: the path's start, middle, goal and the free-space point 5 cm off the
  start (torque at once) on the nominal plane with each plant of
  flexarm.design.checks.UNCERTAINTY_SET and on 24 plants drawn with seed 1000 (not the
  robustness benchmark's 21), the controller on its nominal arm: 104 points, as
  ``benchmarks/robust_model.py --design`` takes them;
- ``undamped third modes``: flexarm.design.unmodelled_matrices on k_e = 20, 50, 500 N/m
  (the plant with one undamped mode more per link; at once and 1 ms late), as
  ``python -m flexarm.design --unmodelled 20,50,500``: 54 points;
- ``draws added``: with ``--scan N``, before each round the draws 25 .. 24 + N of seed
  1000 whose radius at the path's start or goal (torque at once) with the gains so far
  is above ``--scan-above`` join the model-error points (4 each); a ``--start`` file's
  ``draws_added`` are kept.

The design is flexarm.design.design_for over the first and third (``unmodelled``) with
the model-error points as its ``extra`` loop matrices, started from zero gains and from
the presets (or ``--start``), BLAS on one thread (design_for's).  ``--set NAME=VALUE``
changes a slow gain of the case.  Writes a gains file (python -m orchestrator run
--gains FILE) with the worst radius per set, the draws added and the command;
``--check`` prints instead the worst radius per set for the presets and each file, and
over 100 draws held out of every design (seed 7) at the path's start and goal.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from flexarm import ArmParams, FlexibleArm
from flexarm.cases import case_params
from flexarm.design import (design_for, loop_matrices, nominal_plant, path_equilibria,
                            robust_matrices, spectral_radius, unmodelled_matrices)
from flexarm.design.checks import UNCERTAINTY_SET, draw_model_errors, perturbed_arm
from flexarm.design.cli import gains_record
from flexarm.presets import DESIGNED_GAINS

#: the planes of the undamped-third-mode points [N/m]
UNMODELLED_K_E = (20.0, 50.0, 500.0)
#: plants drawn for the model-error points, and their seed (the benchmark uses 21)
DRAWS, DRAW_SEED = 24, 1000
#: draws held out of every design, for --check (neither 1000 nor the benchmark's 21)
HELD_OUT, HELD_OUT_SEED = 100, 7


def model_error_matrices(arm, prm, n_draws: int = DRAWS, seed: int = DRAW_SEED,
                         more=()):
    """Loop matrices of the controller ``prm`` on its arm ``arm`` with the plant's arm
    perturbed by each factor set of UNCERTAINTY_SET, of the first ``n_draws`` draws
    (draw_model_errors(n_draws, seed)) and of the draws numbered ``more`` (1-based, of
    the same sequence), on the nominal plane (k_e_nominal), at the path's start, middle,
    goal and the free-space point 1 cm off the start (path_equilibria's 0, 2, 4, 8), the
    torque at once.  Returns (mats, tags)."""
    tr = prm.trajectory
    mats, tags = [], []
    draws = draw_model_errors(max([n_draws, *more]), seed)
    named = list(UNCERTAINTY_SET.items()) + [
        (f"draw {i} (seed {seed})", draws[i - 1])
        for i in sorted(set(range(1, n_draws + 1)) | set(more))]
    for label, f in named:
        P = nominal_plant(FlexibleArm(perturbed_arm(arm.params, f)), prm)
        pts = path_equilibria(tr.p_start, tr.p_goal, tr.f_goal, P.contact, delays=(0,))
        for pt in (pts[0], pts[2], pts[4], pts[8]):
            mats.append(loop_matrices(P, prm, pt, ctrl_arm=arm))
            tags.append((prm.k_e_nominal, pt, f"model error: {label}"))
    return mats, tags


def scan(case: int, K, first: int, n: int, seed: int = DRAW_SEED, over=None):
    """{draw number: worst radius at the path's start and goal} (model_error_radius,
    torque at once) with gains K of draws ``first`` .. ``first + n - 1`` (1-based) of
    draw_model_errors(first + n - 1, seed)."""
    from flexarm.control import CompositeController
    from flexarm.design.checks import model_error_radius
    ctrl = CompositeController(FlexibleArm(ArmParams()), case_params(case, **(over or {})), *K)
    draws = draw_model_errors(first + n - 1, seed)
    out = {}
    for i in range(first, first + n):
        try:
            out[i] = float(model_error_radius(ctrl, perturbed_arm(ArmParams(),
                                                                  draws[i - 1])).max())
        except (RuntimeError, np.linalg.LinAlgError):
            out[i] = float("nan")         # the loop's fixed point not found: left out
    return out


def all_sets(case: int, more=(), progress=None, over=None):
    """{set name: loop matrices} for the case's controller on the default arm; with
    ``more`` (draw numbers) also the model-error points of those draws; ``over``:
    controller parameters other than the case's (e.g. {"k_D": 8.0})."""
    arm, prm = FlexibleArm(ArmParams()), case_params(case, **(over or {}))
    own, _ = robust_matrices(arm, prm, progress=progress)
    err, _ = model_error_matrices(arm, prm)
    um, _ = unmodelled_matrices(arm, prm, UNMODELLED_K_E, progress=progress)
    sets = {"presets": own, "model error": err, "undamped third modes": um}
    if more:
        sets["draws added"] = model_error_matrices(arm, prm, 0, more=more)[0][
            4 * len(UNCERTAINTY_SET):]
    return sets


def worst(sets, K) -> dict:
    """{set name: worst spectral radius with gains K = (K1, K2)}."""
    return {name: float(spectral_radius(mats, *K).max()) for name, mats in sets.items()}


def read_gains(path):
    g = json.loads(Path(path).read_text())
    return np.array(g["K1"], float), np.array(g["K2"], float)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scheme", type=int, choices=(1, 2), required=True)
    ap.add_argument("--out", help="gains file to write")
    ap.add_argument("--start", help="gains file to start from (default the presets)")
    ap.add_argument("--starts", type=int, default=0, help="random starts besides zero "
                    "gains and the start (design_for's n_starts)")
    ap.add_argument("--rounds", type=int, default=1, help="design rounds: before each, "
                    "the draws of --scan whose radius with the gains so far is above "
                    "--scan-above join the model-error points (those of --start's file "
                    "too); each round starts from the previous one's gains")
    ap.add_argument("--scan", type=int, default=0, metavar="N",
                    help="draws 25 .. 24 + N of seed 1000 checked before each round")
    ap.add_argument("--scan-above", type=float, default=0.998)
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="a slow gain other than the case's (e.g. k_D=8), float")
    ap.add_argument("--check", action="append", default=[],
                    help="print the worst radius per set for the presets and this file")
    a = ap.parse_args(argv)
    over = {}
    for item in a.set:
        name, _, value = item.partition("=")
        over[name] = float(value)
    t0 = time.perf_counter()

    def progress(msg):
        print(f"[{time.perf_counter() - t0:7.1f} s] {msg}", file=sys.stderr, flush=True)

    case = a.scheme
    if a.check:
        added = sorted({i for p in a.check for i in json.loads(Path(p).read_text()).get(
            "draws_added", [])})
        sets = all_sets(case, added, over=over)
        names = list(sets)
        print("| scheme | gains | " + " | ".join(f"{n} ({len(sets[n])})" for n in names)
              + f" | {HELD_OUT} held-out draws (seed {HELD_OUT_SEED}), start and goal |\n"
              "|---|---|" + "---|" * (len(names) + 1))
        for label, K in [("presets", DESIGNED_GAINS[case])] + [(p, read_gains(p))
                                                               for p in a.check]:
            w = worst(sets, K)
            r = np.array(list(scan(case, K, 1, HELD_OUT, HELD_OUT_SEED, over).values()))
            ok = r[np.isfinite(r)]
            print(f"| {case} | {label} | " + " | ".join(f"{w[n]:.5f}" for n in names)
                  + f" | {ok.max():.5f} ({(ok >= 1.0).sum()} of {ok.size} at or above 1"
                  + (f"; {r.size - ok.size} without a fixed point" if ok.size < r.size
                     else "") + ") |", flush=True)
        return 0
    if not a.out:
        ap.error("--out FILE (or --check FILE)")
    arm, prm = FlexibleArm(ArmParams()), case_params(case, **over)
    K0 = read_gains(a.start) if a.start else DESIGNED_GAINS[case]
    more = list(json.loads(Path(a.start).read_text()).get("draws_added", [])) \
        if a.start else []
    for rnd in range(1, a.rounds + 1):
        if a.scan:               # the draws the gains so far do not hold join the set
            r = scan(case, K0, DRAWS + 1, a.scan, over=over)
            new = [i for i, v in r.items() if v > a.scan_above and i not in more]
            lost = [i for i, v in r.items() if not np.isfinite(v)]
            progress(f"round {rnd}: worst radius {np.nanmax(list(r.values())):.5f} over "
                     f"draws {DRAWS + 1}-{DRAWS + a.scan}; above {a.scan_above:g}: {new}"
                     + (f"; no fixed point (left out): {lost}" if lost else ""))
            if not new and rnd > 1:
                break
            more += new
        err, err_tags = model_error_matrices(arm, prm, more=more)
        progress(f"round {rnd}: linearized the sampled loop at {len(err)} model-error "
                 f"points (draws added: {more})")
        K1, K2, rho, tags = design_for(prm, arm, n_starts=a.starts, K0=K0,
                                       progress=progress, unmodelled=UNMODELLED_K_E,
                                       extra=err, extra_tags=err_tags)
        K0 = (K1, K2)
    kind = np.array([("model error" if len(t) > 2 and str(t[2]).startswith("model")
                      else "undamped third modes" if len(t) > 2 else "presets")
                     for t in tags])
    rec = gains_record(arm.params, prm, K1, K2, rho.max())
    rec["slow_gains_changed"] = over
    rec["worst_per_set"] = {n: float(rho[kind == n].max()) for n in
                            ("presets", "model error", "undamped third modes")}
    rec["draws_added"] = more
    rec["command"] = ("OPENBLAS_NUM_THREADS=1 nice python benchmarks/robust_presets_design.py "
                      + " ".join(argv if argv is not None else sys.argv[1:]))
    Path(a.out).write_text(json.dumps(rec, indent=1))
    progress(f"done: {rec['worst_per_set']}; written to {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
