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
