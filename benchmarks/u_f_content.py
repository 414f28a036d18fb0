"""What |u_f| is made of after 1 s, from the paper's printed initial state.

    python benchmarks/u_f_content.py [--case 1] [--gains FILE]

The paper's claim (Figs 10 and 18) is that u_f dies out much faster than u; the issue's
marks are |u_f| below 10 % of its peak from 1 s on and below 1 % from 6 s on.  This
script runs the case in process (flexarm.closedloop.simulate_closed_loop, controller
5 ms, plant RK4 1 ms, 10 s) with the presets or with the K1, K2 of a gains file
(``python -m flexarm.design --out FILE``), and prints the time of first contact and, from 1 s on:

- the largest |u_f| and the largest |.| of its parts below and above 1 Hz (split by a
  zero-phase 2nd-order Butterworth filter, flexarm.closedloop.above);
- the strongest frequency of u_f's part above 1 Hz over 1-3 s;
- the largest |.| above 1 Hz of u_s, of u_f and of their sum: when the slow law reacts
  to the links' vibration (it measures the tip p = k(theta, delta) and the hub rates)
  and u_f cancels that reaction, u_s and u_f each carry the vibration and their sum
  does not;
- for scheme 1, the parts above 1 Hz of the slow law's two terms,
  J_bar^T k_P p and k_D dtheta (eqn 20);
- the slowest modes of the sampled loop at the goal on k_e_nominal with these gains
  (flexarm.design.loop_matrices): decay rate [1/s] and frequency [Hz].  From the peak
  of |u_f| (0.11 s in case 1) to 1 s, a mode in u_f falls to 10 % only if it decays at
  ln(10) / 0.89 s = 2.6 1/s or faster; and the radius there with and without u_f.
"""
from __future__ import annotations

import argparse
import json

import numpy as np

from flexarm import PAPER_DELTA0, PAPER_THETA0, ArmParams, FlexibleArm, Plant
from flexarm.cases import case_params
from flexarm.closedloop import above, simulate_closed_loop
from flexarm.control import CompositeController
from flexarm.design import goal_point, loop_matrices, nominal_plant


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", type=int, default=1, choices=(1, 2))
    ap.add_argument("--gains", help="a gains file of python -m flexarm.design --out "
                    "(its K1, K2; the slow gains stay the case's presets)")
    args = ap.parse_args(argv)
    kw = {}
    if args.gains:
        with open(args.gains) as fh:
            g = json.load(fh)
        kw = dict(K1=tuple(map(tuple, g["K1"])), K2=tuple(map(tuple, g["K2"])))
    arm = FlexibleArm(ArmParams())
    prm = case_params(args.case, **kw)
    ctrl = CompositeController(arm, prm)
    x0 = np.r_[PAPER_THETA0, PAPER_DELTA0, np.zeros(arm.n_q)]
    r = simulate_closed_loop(Plant(arm), ctrl, 10.0, x0=x0)
    if r.error:
        print(f"the run stopped: {r.error}")
        return 1
    high = lambda u: above(u, prm.T_s)
    norm = lambda u: np.linalg.norm(u, axis=1)
    k1 = int(round(1.0 / prm.T_s))
    after = lambda u: norm(u)[k1:].max()
    u = norm(r.u_f)
    print(f"case {args.case}, {'gains ' + args.gains if args.gains else 'presets'}: |u_f| "
          f"peak {u.max():.3f} N m at {r.t[u.argmax()]:.3f} s; from 1 s on at most "
          f"{u[k1:].max():.3f} N m ({u[k1:].max() / u.max():.1%}), below 1 Hz "
          f"{after(r.u_f - high(r.u_f)):.3f}, above 1 Hz {after(high(r.u_f)):.3f}")
    touch = np.flatnonzero(np.linalg.norm(r.f, axis=1) > 0)
    print("first contact at " + (f"{r.t[touch[0]]:.3f} s" if touch.size else "none"))
    seg = high(r.u_f)[k1:3 * k1]                   # 1-3 s
    spec = np.abs(np.fft.rfft(seg * np.hanning(len(seg))[:, None], axis=0)).sum(axis=1)
    freq = np.fft.rfftfreq(len(seg), prm.T_s)
    print(f"u_f above 1 Hz over 1-3 s: strongest at {freq[spec.argmax()]:.2f} Hz")
    print(f"above 1 Hz from 1 s on: u_s {after(high(r.u_s)):.3f}, u_f "
          f"{after(high(r.u_f)):.3f}, u_s + u_f {after(high(r.u_s + r.u_f)):.3f} N m")
    if prm.scheme == 1:
        n = arm.n_q
        Jt = np.array([arm.overbar_terms(th, np.zeros(2)).J[:, :2] for th in r.x[:, :2]])
        tip = np.einsum("kij,ki->kj", Jt, prm.k_P * high(r.p))
        hub = prm.k_D * high(r.x[:, n:n + 2])
        print(f"  slow-law terms above 1 Hz from 1 s on: J_bar^T k_P p {after(tip):.3f}, "
              f"k_D dtheta {after(hub):.3f} N m")
    plant = nominal_plant(arm, prm)
    M = loop_matrices(plant, prm, goal_point(plant.contact, prm.trajectory))
    lam = np.linalg.eigvals(M.A0 + M.B_u @ np.hstack([ctrl.K1, ctrl.K2]) @ M.C)
    s = np.log(lam.astype(complex)) / prm.T_s
    s = s[s.imag >= -1e-9]
    s = s[np.argsort(-s.real)][:5]
    print(f"slowest modes at the goal on k_e_nominal = {prm.k_e_nominal:g} N/m: " + ", ".join(
        f"{-v.real:.2f} 1/s at {v.imag / (2 * np.pi):.2f} Hz" for v in s))
    print(f"spectral radius there {np.abs(lam).max():.4f}; without u_f (K1 = K2 = 0) "
          f"{np.abs(np.linalg.eigvals(M.A0)).max():.4f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
