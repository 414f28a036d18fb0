"""The command ``python -m flexarm.design``: design the fast gains for given slow gains
and arm, print them as a presets literal and optionally write a gains file."""
from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import asdict, replace

import numpy as np

from ..control import ControllerParams
from ..model import FlexibleArm
from ..params import ArmParams
from ..presets import DESIGNED_GAINS, SLOW
from .optimize import design_for, quick_design
from .points import K_E_SET

__all__ = ["main"]


def main(argv=None) -> int:
    """``python -m flexarm.design --scheme 1 --set k_F=50 --set k_I=250``: design the
    fast gains and print them as a presets literal.  ``--quick`` designs in a few
    seconds from the presets (what the controller FMU does with fast_gains = 4);
    ``--out FILE`` writes a gains file for ``python -m orchestrator run --gains FILE``."""
    ap = argparse.ArgumentParser(prog="python -m flexarm.design", description=main.__doc__)
    ap.add_argument("--scheme", type=int, default=1, choices=(1, 2))
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="a field of ControllerParams (slow gains, T_s, k_e_nominal)")
    ap.add_argument("--arm", action="append", default=[], metavar="NAME=VALUE",
                    help="a field of ArmParams (m_p, J_p, ...) or EI, rho, length of both "
                    "links")
    ap.add_argument("--quick", action="store_true",
                    help="a few seconds: the task on k_e_nominal and the goal (scheme 2: and "
                    "the path's start) on the other k_e (else every design point in every "
                    "environment, 4-14 minutes)")
    ap.add_argument("--out", help="write the gains to this JSON file")
    ap.add_argument("--k-e", type=lambda v: tuple(float(x) for x in v.split(",")),
                    default=K_E_SET, metavar="K1,K2,...",
                    help="environment stiffnesses [N/m] to design over (default "
                    f"{','.join(f'{k:g}' for k in K_E_SET)})")
    ap.add_argument("--gain-margin", type=lambda v: tuple(float(x) for x in v.split(",") if x),
                    default=None, metavar="A,B",
                    help="also hold every design point with u_f scaled by these (default: "
                    "scheme 1 none, scheme 2 0.7,1.4)")
    ap.add_argument("--start", metavar="FILE", help="a gains file to start from (default: "
                    "the scheme's presets)")
    ap.add_argument("--starts", type=int, default=0,
                    help="random starts besides zero gains and the start gains (each some "
                    "minutes over the 135-405 design points)")
    ap.add_argument("--unmodelled", type=lambda v: tuple(float(x) for x in v.split(",") if x),
                    default=(), metavar="K1,K2,...",
                    help="also hold the plant with one undamped mode more per link than the "
                    "controller models, on planes of these stiffnesses [N/m] (the torque at "
                    "once and 1 ms late; default none)")
    ap.add_argument("--nominal-lead", type=float, default=0.0, metavar="D",
                    help="hold the design points on k_e_nominal this much below the worst "
                    "of the others (spectral radius; default 0: one worst case for all)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--mu", type=float, default=1e-5)
    args = ap.parse_args(argv)
    if not 0.0 <= args.nominal_lead < 0.1:
        print(f"error: --nominal-lead {args.nominal_lead:g} must be in [0, 0.1) (a margin "
              "of spectral radius)", file=sys.stderr)
        return 2
    prm = ControllerParams(scheme=args.scheme, **SLOW[args.scheme])
    arm_prm = ArmParams()
    try:
        for item in args.set:
            name, _, value = item.partition("=")
            prm = replace(prm, **{name: float(value)})
        for item in args.arm:
            name, _, value = item.partition("=")
            if name in ("EI", "rho", "length"):
                arm_prm = replace(arm_prm, **{k: replace(getattr(arm_prm, k), **{name: float(value)})
                                              for k in ("link1", "link2")})
            else:
                arm_prm = replace(arm_prm, **{name: float(value)})
    except (TypeError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()

    def progress(msg):
        print(f"[{time.perf_counter() - t0:6.1f} s] {msg}", file=sys.stderr, flush=True)

    arm = FlexibleArm(arm_prm)
    if args.quick:
        K1, K2, rho = quick_design(arm, prm, progress=progress, lead=args.nominal_lead)
    else:
        K0 = DESIGNED_GAINS[args.scheme]
        if args.start:
            with open(args.start) as fh:
                g = json.load(fh)
            K0 = (g["K1"], g["K2"])
        K1, K2, rho, tags = design_for(prm, arm, k_e_set=args.k_e, gains=args.gain_margin,
                                       n_starts=args.starts,
                                       seed=args.seed, mu=args.mu, K0=K0, progress=progress,
                                       unmodelled=args.unmodelled, lead=args.nominal_lead)
        for tag, r in zip(tags, rho):
            ke, pt = tag[:2]
            print(f"# k_e = {ke:5g} p = ({pt.p[0]:.4f}, {pt.p[1]:.4f}) f = ({pt.f[0]:.2f}, "
                  f"{pt.f[1]:.2f}) {'contact' if pt.contact else 'free   '} delay {pt.delay} "
                  f"u_f x {pt.gain:g}  spectral radius {r:.5f}" + "".join(
                      f"  ({x})" for x in tag[2:]))
    progress(f"done: worst spectral radius {rho.max():.5f} over {rho.size} design points")
    fmt = lambda K: "(" + ", ".join("(" + ", ".join(f"{v:.6g}" for v in row) + ")"
                                    for row in K) + ")"
    print(f"K1 = {fmt(K1)}\nK2 = {fmt(K2)}")
    if args.out:
        with open(args.out, "w") as fh:
            json.dump({"K1": np.asarray(K1).tolist(), "K2": np.asarray(K2).tolist(),
                       "worst_spectral_radius": float(rho.max()),
                       "controller": {k: v for k, v in asdict(prm).items()
                                      if k not in ("K1", "K2")},
                       "arm": asdict(arm_prm)}, fh, indent=1)
        print(f"gains written to {args.out}", file=sys.stderr)
    return 0
