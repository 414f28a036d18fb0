"""Robustness to a wrong model (issue 21, item 1): plants whose every arm parameter
differs from the controller's model, the controller on its nominal arm.

    python benchmarks/robust_model.py [--draws 30] [--seed 21] [--t-end 10] [--k-It K]
                                      [--plot docs/robust_model.png] [--scheme 1,2]
                                      [--gains FILE] [--[no-]bumpless] [--slow k_D=8]

Per scheme, ``--draws`` plants drawn with a fixed seed: every parameter of
:data:`flexarm.design.MODEL_ERROR` scaled by an independent factor, uniform in
1 +- its bound (10 %, lengths 2 %), plus the corners (:data:`flexarm.design.CORNERS`:
link densities 0.9 / 1.1, everything -10 %, everything +10 %).  Each runs the case's
settings (case 1: scheme 1, case 2: scheme 2, k_e = 50 N/m, the presets) for --t-end s
in process (flexarm.closedloop, which gives the co-simulation's figures).  Per draw: diverged?, the force error over the last second [%], the tip error
along the plane at the end [mm] split into the controller's kinematic-model error
(its k(theta, delta) minus the true tip) and the rest, the growth of |u_f| over the
last half of the run (ratio of its largest value over the last quarter to that over the
third, > 1: growing), and the spectral radius of the sampled loop linearized on that
plant at the path's start and goal (torque at once).  A summary line per scheme.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from flexarm import ContactParams, FlexibleArm, Plant
from flexarm.cases import case_params
from flexarm.closedloop import simulate_closed_loop
from flexarm.control import CompositeController
from flexarm.design.checks import CORNERS, draw_model_errors, model_error_radius, perturbed_arm
from flexarm.params import ArmParams

ROOT = Path(__file__).resolve().parents[1]
GOAL = np.array([0.65, -0.35])      # eqn 25 for the cases' task on k_e = 50 N/m


class Row(dict):
    """One draw's outcome (keys as printed)."""


def design(case: int, out: str, n_draws: int = 24, full: bool = False, start=None) -> None:
    """Fast gains for the case's slow gains held over the model error too: the quick
    design's 39 (scheme 2: 57) points on the nominal arm (``full``: the presets' 135 or
    405, flexarm.design.robust_matrices) plus the path's start, middle,
    goal and a free-space point on each plant of UNCERTAINTY_SET and on ``n_draws``
    plants drawn with seed 1000 (not the benchmark's seed), the torque at once; warm-started from the
    presets (or ``start`` = (K1, K2)) with quick_design's continuation (flexarm.design.optimize._lse, 4 stages of
    at most 400 evaluations).  Writes a gains file (K1, K2, the worst radii) for
    --gains, python -m orchestrator run --gains, or fast_gains = 0."""
    import json

    from scipy.optimize import minimize

    from flexarm.design import (loop_matrices, nominal_plant, path_equilibria,
                                robust_matrices, spectral_radius)
    from flexarm.design.checks import UNCERTAINTY_SET
    from flexarm.design.optimize import _lse
    from flexarm.presets import DESIGNED_GAINS
    prm = case_params(case)
    arm = FlexibleArm(ArmParams())
    mats, _ = robust_matrices(arm, prm, quick=not full)
    nom = len(mats)
    tr = prm.trajectory
    for f in list(UNCERTAINTY_SET.values()) + draw_model_errors(n_draws, seed=1000):
        P = nominal_plant(FlexibleArm(perturbed_arm(ArmParams(), f)), prm)
        pts = path_equilibria(tr.p_start, tr.p_goal, tr.f_goal, P.contact, delays=(0,))
        mats += [loop_matrices(P, prm, pt, ctrl_arm=arm) for pt in (pts[0], pts[2], pts[4],
                                                                    pts[8])]
    K = np.hstack([np.asarray(k, float) for k in (DESIGNED_GAINS[case] if start is None
                                                  else start)]).ravel()
    for beta in (100.0, 300.0, 1000.0, 3000.0):
        K = minimize(_lse, K, args=(mats, beta, 1e-5, 4, np.zeros(len(mats))), jac=True,
                     method="L-BFGS-B", options={"maxiter": 1000, "maxfun": 400}).x
        r = spectral_radius(mats, K.reshape(2, 8)[:, :4], K.reshape(2, 8)[:, 4:])
        print(f"stage beta = {beta:g}: worst radius nominal {r[:nom].max():.5f}, "
              f"wrong model {r[nom:].max():.5f}", file=sys.stderr, flush=True)
    Kr = K.reshape(2, 8)
    Path(out).write_text(json.dumps({"K1": Kr[:, :4].tolist(), "K2": Kr[:, 4:].tolist(),
                                     "scheme": case, "rho_nominal": float(r[:nom].max()),
                                     "rho_model_error": float(r[nom:].max())}, indent=1))


def hidden_growth() -> None:
    """Issue 21's hidden growth, linearized at the goal: the plant with 3 undamped modes
    per link (the controller models 2), goal y = -0.415 m, f_goal = 6.43 N told to the
    controller, k_e = 50 N/m; the presets and the quick design for these parameters
    (flexarm.gains, fast_gains = "quick"), the torque at once, 1 ms and 5 ms late.
    Prints the spectral radius and, above 1, the growth rate [1/s] and frequency [Hz]
    of the mode that grows."""
    from dataclasses import replace as _replace

    from flexarm.design import goal_point, loop_matrices, nominal_plant
    from flexarm.gains import controller_for
    from flexarm.trajectory import Trajectory
    ap = ArmParams()
    plant_arm = FlexibleArm(_replace(ap, link1=_replace(ap.link1, n_modes=3, damping=0.0),
                                     link2=_replace(ap.link2, n_modes=3, damping=0.0)))
    ctrl_arm = FlexibleArm(ap)
    for case in (1, 2):
        tr = Trajectory(p_goal=(0.55, -0.415), f_goal=(6.43, 0.0))
        for label, fg in (("presets", "designed"), ("quick design", "quick")):
            prm = case_params(case, trajectory=tr, fast_gains=fg)
            ctrl = controller_for(ctrl_arm, prm)
            plant = Plant(plant_arm, nominal_plant(ctrl_arm, prm).contact)
            pt = goal_point(plant.contact, tr)
            out = []
            for d in (0, 1, 5):
                M = loop_matrices(plant, prm, pt._replace(delay=d), ctrl_arm=ctrl_arm)
                lam = np.linalg.eigvals(M.A0 + M.B_u @ np.hstack([ctrl.K1, ctrl.K2]) @ M.C)
                top = lam[np.argmax(np.abs(lam))]
                s_ = np.log(top) / prm.T_s
                out.append(f"{abs(top):.4f}" + (f" ({s_.real:.2f} 1/s at "
                                                f"{abs(s_.imag) / (2 * np.pi):.1f} Hz)"
                                                if abs(top) > 1 else ""))
            print(f"| {case} | {label} | " + " | ".join(out) + " |", flush=True)


def margin_cost() -> None:
    """Wall time of rho_robust computed (flexarm.design.checks.robust_radius, stored=False)
    against the other self-checks computed (self_checks, stored=False), presets of each
    scheme, one call each after a warm-up call."""
    from flexarm.design import self_checks
    from flexarm.design.checks import robust_radius
    for case in (1, 2):
        ctrl = CompositeController(FlexibleArm(ArmParams()), case_params(case))
        robust_radius(ctrl, stored=False)
        t0 = time.perf_counter()
        r = robust_radius(ctrl, stored=False)
        t1 = time.perf_counter()
        self_checks(ctrl, stored=False)
        t2 = time.perf_counter()
        print(f"| {case} | {r:.4f} | {t1 - t0:.2f} s | {t2 - t1:.2f} s | "
              f"{(t1 - t0) / (t2 - t1):.1f} |", flush=True)


def check_gains(case: int, gains) -> None:
    """A gains file against the presets on the presets' own design points (the 135 or 405
    of flexarm.design.robust_matrices) and on the undamped third modes
    (unmodelled_matrices on k_e = 20, 50, 500, the torque at once and 1 ms late)."""
    from flexarm.design import robust_matrices, spectral_radius, unmodelled_matrices
    from flexarm.presets import DESIGNED_GAINS
    arm, prm = FlexibleArm(ArmParams()), case_params(case)
    mats, _ = robust_matrices(arm, prm)
    um, _ = unmodelled_matrices(arm, prm, (20.0, 50.0, 500.0))
    for name, K in (("presets", DESIGNED_GAINS[case]), ("--gains", gains)):
        print(f"| {case} | {name} | {spectral_radius(mats, *K).max():.5f} ({len(mats)} "
              f"points) | {spectral_radius(um, *K).max():.5f} |", flush=True)


def modes() -> None:
    """Which mode goes unstable: the three slowest-decaying eigenvalue pairs of the
    presets' sampled loop at the path's start (torque at once), on the corner plant with
    link densities 0.9 / 1.1 and on the nominal one, with their decay rate [1/s],
    frequency [Hz] and the reduced state coordinates that carry the most of the
    eigenvector (all, and among the plant's: the units differ, N for the washouts) (flexarm.closedloop.SampledLoop.reduction's order: theta, delta,
    dtheta, ddelta, then the controller's states)."""
    from flexarm.design import loop_matrices, nominal_plant, path_equilibria
    arm = FlexibleArm(ArmParams())
    names = (["theta1", "theta2", "d11", "d12", "d21", "d22"]
             + ["dtheta1", "dtheta2", "dd11", "dd12", "dd21", "dd22"])
    for case in (1, 2):
        prm = case_params(case)
        ctrl = CompositeController(arm, prm)
        more = (["xi_n"] if case == 1 else ["p_c,n", "dp_c1", "dp_c2"]) \
            + [f"w{i}" for i in range(1, 5)] + [f"v{i}" for i in range(1, 5)]
        for label, f in (("rho_1 -10 %, rho_2 +10 %", CORNERS["rho_1 -10 %, rho_2 +10 %"]),
                         ("nominal", {})):
            P = nominal_plant(FlexibleArm(perturbed_arm(ArmParams(), f)), prm)
            tr = prm.trajectory
            pt = path_equilibria(tr.p_start, tr.p_goal, tr.f_goal, P.contact, delays=(0,))[0]
            M = loop_matrices(P, prm, pt, ctrl_arm=arm)
            lam, V = np.linalg.eig(M.A0 + M.B_u @ np.hstack([ctrl.K1, ctrl.K2]) @ M.C)
            order = [i for i in np.argsort(-np.abs(lam)) if lam[i].imag >= 0][:3]
            for i in order:
                s_ = np.log(lam[i]) / prm.T_s
                v = np.abs(V[:, i]) / np.abs(V[:, i]).max()
                top = ", ".join(f"{(names + more)[j]} {v[j]:.2f}" for j in np.argsort(-v)[:3])
                top += "; plant: " + ", ".join(f"{names[j]} {v[j]:.2f}"
                                               for j in np.argsort(-v[:12])[:2])
                print(f"| {case} | {label} | {abs(lam[i]):.4f} | {s_.real:.2f} | "
                      f"{abs(s_.imag) / (2 * np.pi):.2f} | {top} |", flush=True)


def defaults_scan() -> None:
    """Why k_It is off by default, and what bumpless (on by default) does, on the
    nominal arm: the radius at the goal (worst of the three delays,
    flexarm.design.goal_spectral_radius) and at the path's start (model_error_radius on
    the nominal arm) for the presets with k_It; and case 1 from a master's zero first
    sample (simulate_ssp's, tests/test_closed_loop.py) with and without bumpless: it takes
    that sample only when its tip is near p_start (BUMPLESS_TIP_TOLERANCE)."""
    from flexarm.design import goal_spectral_radius
    print("| scheme | k_It [1/s] | radius at the goal | at the path's start |\n|---|---|---|---|")
    arm = FlexibleArm(ArmParams())
    for case in (1, 2):
        for k in (0.0, 0.5, 1.0, 2.0, 4.0):
            c = CompositeController(arm, case_params(case, k_It=k))
            print(f"| {case} | {k:g} | {goal_spectral_radius(c).max():.5f} | "
                  f"{model_error_radius(c, ArmParams())[0]:.5f} |", flush=True)
    print("\n| case 1, zero first sample | bumpless | error at 10 s |\n|---|---|---|")
    plant = Plant(arm, ContactParams(k_e=50.0))
    zero = np.zeros(2)
    for tau_max in ((20.0, 20.0), (20.0, 10.0), (10.0, 10.0)):
        for b in (False, True):
            r = simulate_closed_loop(plant, CompositeController(
                arm, case_params(1, tau_max=tau_max, bumpless=b)), 10.0, delay=1,
                first_inputs=(zero, zero, np.zeros(4), np.zeros(4), zero))
            err = r.error or (f"tip {np.abs(r.p[-1] - GOAL).max():.2e} m, "
                              f"force {abs(r.f[-1, 0] - 5.0):.2e} N")
            print(f"| tau_max {tau_max} | {b} | {err} |", flush=True)


def plants(draws: int, seed: int):
    """[(label, {parameter: factor})]: the corners then the seeded draws."""
    out = [(name, dict(f)) for name, f in CORNERS.items()]
    out += [(f"draw {i + 1}", f) for i, f in enumerate(draw_model_errors(draws, seed))]
    return out


def run_inprocess(case: int, factors, t_end: float, k_e: float = 50.0, k_It: float = 0.0,
                  gains=None, bumpless=None, slow=None):
    """(ClosedLoopResult, plant, controller) of one case on the perturbed plant, the
    controller with the integral gain along the plane ``k_It`` [1/s] and the fast gains
    ``gains`` = (K1, K2) (default the presets), the washouts ``bumpless`` (None: the
    case's default, on), and the slow gains ``slow`` ({name: value}) instead of the
    case's."""
    ctrl_arm = FlexibleArm(ArmParams())
    plant = Plant(FlexibleArm(perturbed_arm(ArmParams(), factors)), ContactParams(k_e=k_e))
    extra = dict(slow or {}, **({} if bumpless is None else {"bumpless": bumpless}))
    ctrl = CompositeController(ctrl_arm, case_params(case, k_It=k_It, **extra),
                               *(gains if gains is not None else ()))
    return simulate_closed_loop(plant, ctrl, t_end), plant, ctrl


def growth(t, u_f, t_end: float) -> float:
    """max |u_f| over the last quarter of the run / over its third quarter (> 1 grows)."""
    a = np.abs(np.asarray(u_f)).max(axis=1)
    q3 = (t >= 0.5 * t_end) & (t < 0.75 * t_end)
    q4 = t >= 0.75 * t_end
    return float(a[q4].max() / max(a[q3].max(), 1e-300))


def evaluate(case: int, label: str, factors, t_end: float, k_It: float = 0.0, gains=None,
             bumpless=None, slow=None):
    """One row: the run and its errors, the kinematic split, the growth, the radii."""
    r, plant, ctrl = run_inprocess(case, factors, t_end, k_It=k_It, gains=gains,
                                   bumpless=bumpless, slow=slow)
    row = Row(case=case, label=label)
    row["diverged"] = r.error
    goal = GOAL
    f_d = 5.0
    if r.error is None:
        last = r.t >= r.t[-1] - 1.0 - 1e-9
        row["force_error"] = float(np.abs(r.f[last, 0] - f_d).max() / f_d)
        x = r.x[-1]
        n = plant.arm.n_q
        p_true = plant.outputs(x)[0]
        p_hat = ctrl.arm.terms(x[:n], np.zeros(n)).p
        row["tip"] = float((p_true - goal)[1])
        row["tip_kin"] = float((p_true - p_hat)[1])
        row["tip_rest"] = float((p_hat - goal)[1])
        row["growth"] = growth(r.t, r.u_f, t_end)
    row["rho"] = model_error_radius(ctrl, plant.arm.params, k_e=plant.contact.k_e)
    return row


def fmt(row) -> str:
    rho = " / ".join(f"{v:.4f}" for v in row["rho"])
    if row["diverged"]:
        return (f"| {row['case']} | {row['label']} | **yes**: {row['diverged']} | | | | | "
                f"| {rho} |")
    return (f"| {row['case']} | {row['label']} | no | {100 * row['force_error']:.3g} | "
            f"{1e3 * row['tip']:.3f} | {1e3 * row['tip_kin']:.3f} | {1e3 * row['tip_rest']:.3f} "
            f"| {row['growth']:.3f} | {rho} |")


HEADER = ("| scheme | plant | diverged | force error [%] | tip error y [mm] | of it: kinematic "
          "model [mm] | the rest [mm] | \\|u_f\\| growth | radius start / goal |\n"
          "|---|---|---|---|---|---|---|---|---|")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=30)
    ap.add_argument("--seed", type=int, default=21)
    ap.add_argument("--t-end", type=float, default=10.0)
    ap.add_argument("--scheme", default="1,2")
    ap.add_argument("--k-It", default="0",
                    help="the controller's integral gain along the plane [1/s], one value "
                         "or one per --scheme (comma-separated)")
    ap.add_argument("--bumpless", action=argparse.BooleanOptionalAction, default=None,
                    help="the washouts start at the first sample's z_f, dz_f/dt_f (default: "
                         "the case's, on; --no-bumpless: they start at 0)")
    ap.add_argument("--plot", default=None, help="PNG: tip and force error per draw")
    ap.add_argument("--slow", action="append", default=[], metavar="NAME=VALUE",
                    help="a slow gain other than the case's (e.g. k_D=8), float; may repeat")
    ap.add_argument("--gains", action="append", default=[],
                    help="gains file (K1, K2, scheme) for its scheme; may repeat")
    ap.add_argument("--design", default=None, metavar="FILE",
                    help="design gains over the model error for --scheme N into FILE")
    ap.add_argument("--design-full", action="store_true",
                    help="--design over the presets' own design points (135 / 405)")
    ap.add_argument("--design-draws", type=int, default=24,
                    help="plants drawn (seed 1000) for --design besides the set's")
    ap.add_argument("--growth", action="store_true",
                    help="linearize issue 21's 3-undamped-modes case at the goal instead")
    ap.add_argument("--check-gains", action="store_true",
                    help="--gains against the presets on their design points instead")
    ap.add_argument("--modes", action="store_true",
                    help="the unstable mode on the corner plant, instead")
    ap.add_argument("--defaults", action="store_true",
                    help="why k_It is off by default, and what bumpless does, instead")
    ap.add_argument("--margin-cost", action="store_true",
                    help="time rho_robust against the other self-checks instead")
    a = ap.parse_args(argv)
    if a.modes:
        print("| scheme | plant | abs(lambda) | rate [1/s] | f [Hz] | largest weights |\n"
              "|---|---|---|---|---|---|")
        modes()
        return 0
    if a.defaults:
        defaults_scan()
        return 0
    if a.margin_cost:
        print("| scheme | rho_robust | its time | rho_goal + rho_slow | ratio |\n|---|---|---|---|---|")
        margin_cost()
        return 0
    if a.growth:
        print("| scheme | fast gains | at once | 1 ms late | 5 ms late |\n|---|---|---|---|---|")
        hidden_growth()
        return 0
    import json
    schemes = [int(s) for s in a.scheme.split(",")]
    files = {}
    for path in a.gains:
        g = json.loads(Path(path).read_text())
        files[int(g.get("scheme", schemes[0]))] = (np.array(g["K1"]), np.array(g["K2"]))
    slow = {k: float(v) for k, _, v in (item.partition("=") for item in a.slow)}
    k_It = [float(v) for v in a.k_It.split(",")]
    k_It = dict(zip(schemes, k_It if len(k_It) == len(schemes) else k_It * len(schemes)))
    gains = files.get(schemes[0])
    if a.design:
        design(int(a.scheme), a.design, a.design_draws, a.design_full, gains)
        return 0
    if a.check_gains:
        print("| scheme | gains | worst radius, the presets' points | undamped third modes "
              "|\n|---|---|---|---|")
        check_gains(int(a.scheme), gains)
        return 0
    rows = []
    print(HEADER)
    for case in schemes:
        t0 = time.perf_counter()
        for label, factors in plants(a.draws, a.seed):
            row = evaluate(case, label, factors, a.t_end, k_It[case], files.get(case),
                           a.bumpless, slow)
            rows.append(row)
            print(fmt(row), flush=True)
        ok = [r for r in rows if r["case"] == case and not r["diverged"]]
        n = sum(r["case"] == case for r in rows)
        print(f"\nscheme {case}: {n - len(ok)} of {n} diverged; force error worst "
              f"{100 * max(r['force_error'] for r in ok):.3g} %; |tip error| worst "
              f"{1e3 * max(abs(r['tip']) for r in ok):.3f} mm (kinematic model "
              f"{1e3 * max(abs(r['tip_kin']) for r in ok):.3f}, the rest "
              f"{1e3 * max(abs(r['tip_rest']) for r in ok):.3f}); worst radius "
              f"{max(max(r['rho']) for r in rows if r['case'] == case):.4f}; "
              f"{time.perf_counter() - t0:.0f} s\n", file=sys.stderr, flush=True)
    if a.plot:
        plot(rows, a.plot, ", ".join(f"scheme {c}: k_It = {k_It[c]:g} 1/s, "
                                     f"{'gains files' if c in files else 'presets'}"
                                     for c in schemes)
             + {None: ", bumpless (default)", True: ", bumpless",
                False: ", no bumpless"}[a.bumpless])
    return 0


def plot(rows, path, title: str) -> None:
    """Tip error along the plane and force error per draw, one marker per scheme; a
    diverged draw is drawn at the top of the axes as an x."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for case, mk in ((1, "o"), (2, "s")):
        rs = [r for r in rows if r["case"] == case]
        i = np.arange(len(rs))
        ok = np.array([not r["diverged"] for r in rs])
        tip = np.array([1e3 * r.get("tip", np.nan) for r in rs])
        kin = np.array([1e3 * r.get("tip_kin", np.nan) for r in rs])
        fe = np.array([100 * r.get("force_error", np.nan) for r in rs])
        ax1.plot(i[ok], tip[ok], mk, label=f"scheme {case}: tip error")
        ax1.plot(i[ok], kin[ok], mk, mfc="none", label=f"scheme {case}: of it kinematic model")
        ax2.semilogy(i[ok], np.maximum(fe[ok], 1e-9), mk, label=f"scheme {case}")
        for ax in (ax1, ax2):
            for j in i[~ok]:
                ax.axvline(j, color="C3" if case == 1 else "C4", lw=0.8, ls=":")
    ax1.set_ylabel("tip error along the plane [mm]")
    ax2.set_ylabel("force error, last 1 s [%]")
    ax2.axhline(1.0, color="k", lw=0.8)
    ax2.set_xlabel("plant (0-2: the corners, then the draws); dotted: diverged")
    ax1.legend(fontsize=7, ncol=2)
    ax2.legend(fontsize=7)
    ax1.set_title(f"wrong model, 10-s runs in process; {title}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=90)


if __name__ == "__main__":
    raise SystemExit(main())
