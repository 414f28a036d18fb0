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
#: it), the LQ weights of fast_gains = "lq", z_s_at_state (the loop at an
#: equilibrium is the same either way) and bumpless (the washouts' first sample only)
NOT_DESIGNED_FOR = ("fast_control", "fast_gains", "K1", "K2", "tau_max", "u_f_share",
                    "z_s_at_state", "q_z", "q_dz", "r", "bumpless")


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


# --- gains files (written by flexarm.design.cli.gains_record; flexarm run --gains FILE)

#: what a gains file must match to be used: the scheme, the sample time and the arm
_MUST_MATCH = ("scheme", "T_s")
#: what it should match (the gains are designed for these): a warning when not
_SHOULD_MATCH = ("k_P", "k_D", "k_F", "k_I", "k_A", "k_V", "k_It", "k_e_nominal", "tau_w",
                 "tau_v",
                 "p_start[1]", "p_start[2]", "p_goal[1]", "p_goal[2]", "f_goal[1]",
                 "f_goal[2]")


#: slow gains a scheme's law does not use (eqns 20-21: no k_A, k_V; eqns 27-31: no k_F,
#: k_I): a gains file made with other values of them fits as well
_NOT_IN_SCHEME = {1: ("k_A", "k_V"), 2: ("k_F", "k_I")}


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
    for key in _MUST_MATCH:                  # a file's own top-level scheme and T_s
        if key not in made and isinstance(data.get(key), (int, float)):
            made[key] = data[key]
    errors, warnings = [], []
    if not made:
        warnings.append("the file does not say what its K1, K2 were designed for (no "
                        "scheme, T_s, arm or slow gains): nothing could be checked")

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
    unused = _NOT_IN_SCHEME.get(int(values.get("scheme", made.get("scheme", 0)) or 0), ())
    for name in _SHOULD_MATCH:
        if name not in unused and differ(name):
            warnings.append(f"designed for {name} = {made[name]!r}, this run has "
                            f"{values[name]!r}")
    return errors, warnings
