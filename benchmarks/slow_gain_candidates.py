"""Measure a candidate set of scheme-1 slow gains with its designed fast gains.

    flexarm design --scheme 1 --set controller.k_P=300 --set controller.k_D=8 \
        --set controller.k_I=10 --set controller.k_F=0 --set controller.tau_v=0.1 \
        --out cand.json
    python benchmarks/slow_gain_candidates.py cand.json [--u-f-share 1]

Reads the gains file the design command writes (its slow gains and K1, K2) and prints
what docs/design.md's tables of candidates quote: the worst spectral radius over
the presets' 135 design points (flexarm.design.robust_matrices) and over those on
k_e_nominal; in process
(flexarm.closedloop.simulate_closed_loop): |u_f| after 1 s and after 6 s of its peak
from the paper's printed state; the steady state after 10 s on k_e = 20 and 50 N/m; the
large disturbances of benchmarks/kick_recovery.py recovered (with --u-f-share); and
the spectral radius at the goal with the plant's third modes undamped (k_e = 50, the
torque at once, worst over the path's points).
"""
from __future__ import annotations

import argparse
import json
from dataclasses import replace

import numpy as np

import kick_recovery as kr
from flexarm import PAPER_DELTA0, PAPER_THETA0, ArmParams, ContactParams, FlexibleArm
from flexarm.cases import case_params
from flexarm.closedloop import simulate_closed_loop
from flexarm.control import CompositeController
from flexarm.design import (nominal_lead, robust_matrices, spectral_radius,
                            unmodelled_matrices)
from flexarm.plant import Plant

SLOW = ("k_P", "k_D", "k_F", "k_I", "tau_v", "tau_w")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("gains", help="gains file of python -m flexarm.design --out")
    ap.add_argument("--u-f-share", type=float, default=1.0)
    args = ap.parse_args(argv)
    with open(args.gains) as fh:
        g = json.load(fh)
    slow = {k: g["controller"][k] for k in SLOW}
    K = dict(K1=tuple(map(tuple, g["K1"])), K2=tuple(map(tuple, g["K2"])))
    arm = FlexibleArm(ArmParams())
    prm = case_params(1, **slow, **K, u_f_share=args.u_f_share)
    print("slow gains: " + ", ".join(f"{k} {v:g}" for k, v in slow.items()))
    mats, tags = robust_matrices(arm, prm)
    rho = spectral_radius(mats, g["K1"], g["K2"])
    nominal = nominal_lead(prm, tags, 1.0) > 0
    print(f"worst spectral radius over {rho.size} design points {rho.max():.5f}, over the "
          f"{nominal.sum()} on k_e_nominal = {prm.k_e_nominal:g} N/m {rho[nominal].max():.5f}")

    x0 = np.r_[PAPER_THETA0, PAPER_DELTA0, np.zeros(arm.n_q)]
    r = simulate_closed_loop(Plant(arm), CompositeController(arm, prm), 10.0, x0=x0)
    u = np.linalg.norm(r.u_f, axis=1)
    i1, i6 = (int(round(t / prm.T_s)) for t in (1.0, 6.0))
    print(f"from the paper's state: |u_f| peak {u.max():.3f} N m; after 1 s "
          f"{u[i1:].max() / u.max():.1%}, after 6 s {u[i6:].max() / u.max():.2%}")
    for k_e in (20.0, 50.0):
        plant = Plant(arm, ContactParams(k_e=k_e))
        r = simulate_closed_loop(plant, CompositeController(arm, prm), 10.0)
        s = r.steady_state(plant.contact)
        print(f"k_e = {k_e:g}: " + (r.error or f"force error {s.force_error:.2e} N, tip "
                                    f"error {s.position_error:.2e} m, settled {s.settled}"))
    plant = Plant(arm, ContactParams(k_e=50.0))
    starts = ["zero"] + list(kr.PULSES)
    ok = sum(kr.settles(plant, replace(prm, tau_max=tm), s)
             for tm in kr.TAU_MAX for s in starts)
    print(f"large disturbances recovered (u_f_share {args.u_f_share:g}): {ok} of "
          f"{len(kr.TAU_MAX) * len(starts)}")
    mats, _ = unmodelled_matrices(arm, prm, (50.0,), delays=(0,))
    rho = spectral_radius(mats, g["K1"], g["K2"]).max()
    print(f"undamped third modes, k_e = 50, torque at once: worst radius {rho:.4f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
