"""References for the co-simulation: the same sampled loop in-process (physics package
only, no FMUs) and a high-accuracy integration of the plant (scipy solve_ivp, DOP853,
rtol 1e-10) with the control held over each sample.

Parameters are taken by FMI name and converted with flexarm_fmi.tables, the same
conversion the FMUs use.
"""
from __future__ import annotations

from typing import Dict

from scipy.integrate import solve_ivp

from flexarm import FlexibleArm, Plant
from flexarm.closedloop import ClosedLoopResult, simulate_closed_loop
from flexarm.gains import controller_for

from flexarm_fmi import tables

from .scenarios import table_values

__all__ = ["build_inprocess", "run_inprocess", "run_high_accuracy"]


def build_inprocess(plant_over: Dict, ctrl_over: Dict, controller: bool = True):
    """(plant, controller, x0, plant values, controller values) from FMI-name overrides.
    ``controller=False`` validates the controller's parameters without building its law
    (which designs its gains when fast_gains = 4) and returns None for it.

    Raises ValueError naming a parameter outside its range."""
    pv = table_values(tables.PLANT_TABLE, plant_over)
    cv = table_values(tables.CONTROLLER_TABLE, ctrl_over)
    for table, vals in ((tables.PLANT_TABLE, pv), (tables.CONTROLLER_TABLE, cv)):
        msgs = tables.invalid_parameters(table, vals)
        if msgs:
            raise ValueError("; ".join(msgs))
    plant = Plant(FlexibleArm(tables.arm_params(pv)), tables.contact_params(pv))
    ctrl_arm, ctrl_prm = FlexibleArm(tables.arm_params(cv)), tables.controller_params(cv)
    tables.check_reach(ctrl_arm, ctrl_prm.trajectory)        # as the controller FMU does
    ctrl = controller_for(ctrl_arm, ctrl_prm) if controller else None
    return plant, ctrl, tables.plant_initial_state(plant, pv), pv, cv


def run_inprocess(plant, ctrl, x0, t_end: float, h_int: float) -> ClosedLoopResult:
    """The loop of the FMU co-simulation, with the plant's fixed-step RK4 at h_int."""
    return simulate_closed_loop(plant, ctrl, t_end, h_int=h_int, x0=x0)


def run_high_accuracy(plant, ctrl, x0, t_end: float, rtol: float = 1e-10) -> ClosedLoopResult:
    """The same sampled loop with the plant integrated by DOP853 at rtol (atol rtol/100)
    over each sample, the control held."""
    T_s = ctrl.params.T_s

    def advance(x, tau):
        sol = solve_ivp(lambda t, y: plant.derivative(y, tau), (0.0, T_s), x,
                        method="DOP853", rtol=rtol, atol=rtol * 1e-2)
        if not sol.success:
            raise FloatingPointError(sol.message)
        return sol.y[:, -1]

    return simulate_closed_loop(plant, ctrl, t_end, h_int=T_s, x0=x0, advance=advance)
