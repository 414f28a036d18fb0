"""References for the co-simulation: the same sampled loop in-process (physics package
only, no FMUs) and a high-accuracy integration of the plant (scipy solve_ivp, DOP853,
rtol 1e-10) with the control held over each sample.

Parameters are taken by FMI name and converted with flexarm_fmi.convert, the same
conversion the FMUs use.
"""
from __future__ import annotations

from typing import Dict, Sequence

import numpy as np
from scipy.integrate import solve_ivp

from flexarm.closedloop import (ClosedLoopResult, TipForce, sample_steps,
                                simulate_closed_loop, tip_force_schedule)

from flexarm_fmi import convert

from .scenarios import checked_values

__all__ = ["build_inprocess", "inprocess_models", "run_inprocess", "run_high_accuracy"]


def inprocess_models(plant_values: Dict, ctrl_values: Dict, controller: bool = True):
    """(plant, controller, x0) of the FMUs' values (every variable by FMI name), by
    :mod:`flexarm_fmi.convert`, the conversion the FMUs make.  ``controller=False``
    builds no control law (which designs its gains when fast_gains = 4): None."""
    plant = convert.plant(plant_values)
    ctrl = convert.controller(ctrl_values) if controller else None
    return plant, ctrl, convert.plant_initial_state(plant, plant_values)


def build_inprocess(plant_over: Dict, ctrl_over: Dict, controller: bool = True):
    """(plant, controller, x0, plant values, controller values) from FMI-name overrides:
    :func:`~orchestrator.scenarios.checked_values`, then :func:`inprocess_models`.

    Raises ValueError naming a parameter outside its range."""
    pv, cv = checked_values(plant_over, ctrl_over)
    return (*inprocess_models(pv, cv, controller), pv, cv)


def run_inprocess(plant, ctrl, x0, t_end: float, h_int: float,
                  disturbance: Sequence[TipForce] = ()) -> ClosedLoopResult:
    """The loop of the FMU co-simulation, with the plant's fixed-step RK4 at h_int and
    the external tip forces ``disturbance`` on its steps (as the master applies them)."""
    return simulate_closed_loop(plant, ctrl, t_end, h_int=h_int, x0=x0,
                                disturbance=disturbance)


def run_high_accuracy(plant, ctrl, x0, t_end: float, rtol: float = 1e-10,
                      disturbance: Sequence[TipForce] = (),
                      h_int: float = 1e-3) -> ClosedLoopResult:
    """The same sampled loop with the plant integrated by DOP853 at rtol (atol rtol/100)
    over each sample, the control held; the external tip forces ``disturbance`` held
    over the plant steps of h_int [s] they act on (:func:`tip_force_schedule`), each
    stretch of one force integrated on its own, so that a pulse's edges are not
    smoothed over."""
    T_s = ctrl.params.T_s
    nsub, h = sample_steps(T_s, h_int)
    F = tip_force_schedule(disturbance, h, (int(round(t_end / T_s)) + 1) * nsub) \
        if disturbance else None
    k = [0]                                          # the sample being integrated

    def advance(x, tau):
        if F is None:
            stretches = [(0.0, T_s, None)]
        else:                      # the plant steps of this sample, equal forces joined
            Fk = F[k[0] * nsub:(k[0] + 1) * nsub]
            cut = [0] + [j for j in range(1, nsub) if np.any(Fk[j] != Fk[j - 1])] + [nsub]
            stretches = [(a * h, b * h, Fk[a]) for a, b in zip(cut, cut[1:])]
        k[0] += 1
        for t0, t1, f_ext in stretches:
            sol = solve_ivp(lambda t, y: plant.derivative(y, tau, f_ext), (t0, t1), x,
                            method="DOP853", rtol=rtol, atol=rtol * 1e-2)
            if not sol.success:
                raise FloatingPointError(sol.message)
            x = sol.y[:, -1]
        return x

    return simulate_closed_loop(plant, ctrl, t_end, h_int=T_s, x0=x0, advance=advance)
