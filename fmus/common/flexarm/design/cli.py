"""The command ``python -m flexarm.design``: design the fast gains for given slow gains
and arm, print them as a presets literal and optionally write a gains file."""
from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import asdict

import numpy as np

from .. import names
from ..cases import scheme_defaults
from ..control import ControllerParams
from ..model import FlexibleArm
from ..params import ArmParams
from ..presets import DESIGNED_GAINS
from .optimize import design_for, quick_design
from .points import K_E_SET

__all__ = ["main", "resolve", "gains_record"]


class _Parser(argparse.ArgumentParser):
    """Usage errors as one line and exit status 2 (as the orchestrator's)."""

    def error(self, message):
        self.exit(2, f"error: {message} (see {self.prog} --help)\n")


#: what the design does not take, and why (a parameter of the controller FMU that the
#: design sets itself, or of the plant alone)
_NOT_HERE = "the design computes K1, K2 (--start FILE starts from a gains file)"


def gains_record(arm_params, prm: ControllerParams, K1, K2, worst: float) -> dict:
    """The content of a gains file: K1, K2 (2, m), the worst spectral radius over the
    design points, and what they were designed for: ``scheme``, ``T_s`` [s] and
    ``designed_for`` (every arm and controller parameter by the names of --set,
    :mod:`flexarm.names`), besides the dataclasses as dicts (``controller``, ``arm``)."""
    return {"K1": np.asarray(K1).tolist(), "K2": np.asarray(K2).tolist(),
            "worst_spectral_radius": float(worst), "scheme": prm.scheme, "T_s": prm.T_s,
            "designed_for": {**names.arm_values(arm_params), **names.controller_values(prm)},
            "controller": {k: v for k, v in asdict(prm).items() if k not in ("K1", "K2")},
            "arm": asdict(arm_params)}


def resolve(items, scheme: int = 1, flag: str = "--set"):
    """(ArmParams, ControllerParams) of the design from ``arm.NAME=VALUE``,
    ``controller.NAME=VALUE`` and ``env.k_e=VALUE`` items (each a string, or (flag,
    string) to name another flag in a message), the names ``--set`` of the
    orchestrator takes (:mod:`flexarm.names`; ``env.k_e`` is the controller's
    k_e_nominal here), on the default arm and the preset slow gains of ``scheme`` (or of
    ``controller.scheme``).  ValueError with one line naming the item, as ``--set``'s."""
    arm_names = names.ARM_NAMES
    ctrl_names = {**names.CONTROLLER_NAMES, **arm_names}
    groups = {"arm": arm_names, "controller": ctrl_names,
              "env": {p.split(".", 1)[1]: None for p in names.PAIRS}}
    not_here = {f"K{k}[{i},{j}]" for k in (1, 2) for i in (1, 2) for j in (1, 2, 3, 4)}
    over = {}
    for item in items:
        flag, item = item if isinstance(item, tuple) else (flag, item)
        target, dot, rest = item.partition(".")
        name, eq, value = rest.partition("=")
        if target == "plant" and dot and eq and name:
            alt = (f"env.k_e (the controller's k_e_nominal) and --k-e" if name == "k_e" else
                   f"arm.{name} (plant and controller) or controller.{name}"
                   if name in arm_names else None)
            raise ValueError(f"{flag} {item!r}: the design is for the controller's model "
                             "of the arm and plane; plant parameters do not enter it"
                             + (f": use {alt}" if alt else ""))
        if not dot or not eq or target not in groups or not name:
            raise ValueError(names.malformed(flag, item, groups))
        if target == "controller" and (name in not_here or name == "fast_gains"):
            raise ValueError(f"{flag} {item!r}: {_NOT_HERE}")
        if name not in groups[target]:
            raise ValueError(names.unknown_name(flag, item, target, name, groups,
                                                "flexarm params"))
        if target == "env":
            target, name = "controller", names.PAIRS["env." + name]["controller"]
        try:
            over[name] = names.check_value(name, groups[target][name], value)
        except ValueError as exc:
            raise ValueError(f"{flag} {item!r}: {exc}") from None
    scheme = int(over.get("scheme", scheme))
    values = {**names.arm_values(ArmParams()),
              **names.controller_values(ControllerParams(scheme=scheme,
                                                         **scheme_defaults(scheme))),
              **over}
    return names.arm_params(values), names.controller_params(values)


def main(argv=None, prog: str = "python -m flexarm.design") -> int:
    """``flexarm design --scheme 1 --set controller.k_F=50 --set arm.EI[1]=20``: design
    the fast gains and print them as a presets literal.  Names as ``--set`` of ``flexarm
    run`` takes them: arm.NAME (the arm the controller models), controller.NAME,
    env.k_e (the controller's k_e_nominal); list them with ``flexarm params``.
    ``--quick`` designs in a few seconds from the presets (what the controller FMU does
    with fast_gains = 4); ``--out FILE`` writes a gains file for ``flexarm run --gains
    FILE``."""
    ap = _Parser(prog=prog, description=main.__doc__)
    ap.add_argument("--scheme", type=int, default=1, choices=(1, 2))
    ap.add_argument("--set", action="append", default=[], metavar="GROUP.NAME=VALUE",
                    help="arm.NAME, controller.NAME or env.k_e, as flexarm run --set "
                    "(e.g. arm.EI[1]=20, controller.k_P=50, arm.m_p=0.3)")
    ap.add_argument("--arm", action="append", default=[], metavar="NAME=VALUE",
                    help="the same as --set arm.NAME=VALUE")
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
    try:
        arm_prm, prm = resolve(args.set + [("--arm", f"arm.{a}") for a in args.arm],
                               args.scheme)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    from ..feasibility import path_demand, static_torque
    arm = FlexibleArm(arm_prm)
    errors, warnings = (sum(m, []) for m in zip(static_torque(arm, prm),
                                                path_demand(arm, prm)))
    if errors:
        print(f"error: {'; '.join(errors)}", file=sys.stderr)
        return 2
    for w in warnings:
        print(f"warning: {w}", file=sys.stderr)
    t0 = time.perf_counter()

    def progress(msg):
        print(f"[{time.perf_counter() - t0:6.1f} s] {msg}", file=sys.stderr, flush=True)

    if args.quick:
        K1, K2, rho = quick_design(arm, prm, progress=progress, lead=args.nominal_lead)
    else:
        K0 = DESIGNED_GAINS[prm.scheme]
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
            json.dump(gains_record(arm_prm, prm, K1, K2, rho.max()), fh, indent=1)
        print(f"gains written to {args.out}", file=sys.stderr)
    return 0
