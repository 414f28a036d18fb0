"""The fast gains a controller uses, resolved from its ``fast_gains``: the one layer
that knows both the control law (:mod:`flexarm.control`) and the design on the sampled
loop (:mod:`flexarm.design`), so that neither imports the other."""
from __future__ import annotations

from typing import Tuple

import numpy as np

from .control import CompositeController, ControllerParams, law_gains
from .design import quick_design
from .model import FlexibleArm

__all__ = ["fast_gains", "controller_for"]


def fast_gains(arm: FlexibleArm, prm: ControllerParams) -> Tuple[np.ndarray, np.ndarray]:
    """K1, K2 (2, m) for ``prm`` on the controller's arm model ``arm``: with
    ``fast_gains = "quick"`` (and no K1, K2 given) designed for these parameters by
    :func:`flexarm.design.quick_design` (a few seconds); otherwise
    :func:`flexarm.control.law_gains` (given, presets, or LQ on eqn 15)."""
    if prm.K1 is None and prm.fast_gains == "quick":
        K1, K2, _ = quick_design(arm, prm)
        return K1, K2
    return law_gains(arm, prm)


def controller_for(arm: FlexibleArm, prm: ControllerParams) -> CompositeController:
    """The composite controller for ``prm`` on ``arm`` with the gains of
    :func:`fast_gains`; its ``params`` is ``prm`` unchanged (fast_gains, K1, K2 as
    given), as the controller FMU publishes them."""
    return CompositeController(arm, prm, *fast_gains(arm, prm))


# --- gains files (written by flexarm.design.cli.gains_record; flexarm run --gains FILE)

#: what a gains file must match to be used: the scheme, the sample time and the arm
_MUST_MATCH = ("scheme", "T_s")
#: what it should match (the gains are designed for these): a warning when not
_SHOULD_MATCH = ("k_P", "k_D", "k_F", "k_I", "k_A", "k_V", "k_e_nominal", "tau_w", "tau_v",
                 "p_start[1]", "p_start[2]", "p_goal[1]", "p_goal[2]", "f_goal[1]",
                 "f_goal[2]")


def designed_for(data: dict) -> dict:
    """name -> value of what a gains file's K1, K2 were designed for (files written
    before ``designed_for``: from their ``controller`` and ``arm`` dicts); {} if the
    file does not say."""
    from . import names
    from .params import ArmParams, LinkParams
    from .trajectory import Trajectory

    if isinstance(data.get("designed_for"), dict):
        return dict(data["designed_for"])
    try:
        c, a = dict(data["controller"]), dict(data["arm"])
        c["trajectory"] = Trajectory(**c.get("trajectory", {}))
        prm = ControllerParams(**{k: tuple(v) if isinstance(v, list) else v
                                  for k, v in c.items()})
        links = {k: LinkParams(**{f: tuple(v) if isinstance(v, list) else v
                                  for f, v in a.pop(k).items()}) for k in ("link1", "link2")}
        arm = ArmParams(**links, **a)
    except (KeyError, TypeError, ValueError):
        return {}
    return {**names.arm_values(arm), **names.controller_values(prm)}


def gains_file_mismatch(data: dict, values) -> tuple:
    """(errors, warnings) of using a gains file's content ``data`` with the controller
    values ``values`` (name -> value, the controller FMU's): an error for another
    scheme, T_s or arm (the gains stabilize nothing else: one line naming both), a
    warning for other slow gains, k_e_nominal, washouts or task."""
    made = designed_for(data)
    errors, warnings = [], []

    def differ(name):
        a, b = made.get(name), values.get(name)
        if a is None or b is None:
            return False
        if isinstance(a, bool) or isinstance(b, bool):
            return bool(a) != bool(b)
        return abs(float(a) - float(b)) > 1e-12 * max(1.0, abs(float(a)))

    from .names import ARM_NAMES

    for name in _MUST_MATCH + tuple(ARM_NAMES):
        if differ(name):
            errors.append(f"designed for {name} = {made[name]!r}, this run has {name} = "
                          f"{values[name]!r}")
    for name in _SHOULD_MATCH:
        if differ(name):
            warnings.append(f"designed for {name} = {made[name]!r}, this run has "
                            f"{values[name]!r}")
    return errors, warnings
