"""The fast gains a controller uses, resolved from its ``fast_gains``: the one layer
that knows both the control law (:mod:`flexarm.control`) and the design on the sampled
loop (:mod:`flexarm.design`), so that neither imports the other."""
from __future__ import annotations

from dataclasses import fields, replace
from typing import Optional, Tuple

import numpy as np

from .cases import case_params
from .control import CompositeController, ControllerParams, law_gains
from .design import cache, quick_design
from .design.optimize import QUICK
from .model import FlexibleArm
from .params import ArmParams

__all__ = ["fast_gains", "controller_for", "off_preset_point", "NOT_DESIGNED_FOR",
           "resolved"]

#: ControllerParams fields the preset fast gains do not depend on: what selects or
#: bounds u_f (fast_control, the gains' source, the actuator limit and u_f's share of
#: it), the LQ weights of fast_gains = "lq", and z_s_at_state (the loop at an
#: equilibrium is the same either way)
NOT_DESIGNED_FOR = ("fast_control", "fast_gains", "K1", "K2", "tau_max", "u_f_share",
                    "z_s_at_state", "q_z", "q_dz", "r")


def off_preset_point(arm_params: ArmParams, prm: ControllerParams) -> list:
    """Names of what differs from the point the scheme's preset fast gains were designed
    for (the default arm, the case study's slow gains, T_s, task and k_e_nominal;
    :data:`NOT_DESIGNED_FOR` aside): "arm" and ControllerParams field names, in field
    order; empty at the preset point."""
    preset = case_params(prm.scheme)
    out = ["arm"] if arm_params != ArmParams() else []
    return out + [f.name for f in fields(ControllerParams) if f.name not in NOT_DESIGNED_FOR
                  and getattr(prm, f.name) != getattr(preset, f.name)]


def resolved(arm: FlexibleArm, prm: ControllerParams) -> ControllerParams:
    """``prm`` with ``fast_gains = "auto"`` resolved: ``"designed"`` (the presets) at
    the preset point or with fast control off, else ``"quick"`` (designed for these
    parameters); other values unchanged."""
    if prm.fast_gains != "auto":
        return prm
    design = prm.fast_control and prm.K1 is None and off_preset_point(arm.params, prm)
    return replace(prm, fast_gains="quick" if design else "designed")


def fast_gains(arm: FlexibleArm, prm: ControllerParams, cache_dir=None,
               progress=None) -> Tuple[np.ndarray, np.ndarray]:
    """K1, K2 (2, m) for ``prm`` on the controller's arm model ``arm``: with
    ``fast_gains = "quick"`` (or ``"auto"`` off the preset point, :func:`resolved`) and
    no K1, K2 given, designed for these parameters by
    :func:`flexarm.design.quick_design`; otherwise :func:`flexarm.control.law_gains`
    (given, presets, or LQ on eqn 15).  ``cache_dir``: a folder of
    :mod:`flexarm.design.cache` (None: no cache); a design found there is not made
    again.  ``progress(message)`` receives one line per stage of a design."""
    prm = resolved(arm, prm)
    if prm.K1 is not None or prm.fast_gains != "quick":
        return law_gains(arm, prm)
    key = cache.design_key(arm.params, prm, QUICK) if cache_dir is not None else None
    hit = cache.load(cache_dir, key, arm.n_delta) if key is not None else None
    if hit is not None:
        if progress is not None:
            progress(f"fast gains from the design cache (worst spectral radius "
                     f"{hit[2].max():.5f}; {cache_dir}/{key[:12]}...)")
        return hit[0], hit[1]
    K1, K2, rho = quick_design(arm, prm, progress=progress)
    if key is not None and not cache.store(cache_dir, key, K1, K2, rho) and progress:
        progress(f"the design cache {cache_dir} cannot be written: the design is not kept")
    return K1, K2


def controller_for(arm: FlexibleArm, prm: ControllerParams, cache_dir: Optional[str] = None,
                   progress=None) -> CompositeController:
    """The composite controller for ``prm`` on ``arm`` with the gains of
    :func:`fast_gains` (``cache_dir``, ``progress`` as there); its ``params`` is
    ``prm`` with ``fast_gains = "auto"`` :func:`resolved` (K1, K2 as given)."""
    prm = resolved(arm, prm)
    return CompositeController(arm, prm, *fast_gains(arm, prm, cache_dir, progress))
