"""The paper's case studies (section 6) as controller parameters: case 1, regulation
with scheme 1; case 2, tracking with scheme 2; from the data of :mod:`flexarm.presets`."""
from __future__ import annotations

from .control import ControllerParams
from .presets import PAPER_SLOW, SLOW, U_F_SHARE

__all__ = ["case_params", "scheme_defaults"]


def scheme_defaults(scheme: int) -> dict:
    """The ControllerParams fields a scheme's preset sets (SLOW and U_F_SHARE)."""
    return dict(SLOW[scheme], u_f_share=U_F_SHARE[scheme])


def case_params(case: int, paper: bool = False, **overrides) -> ControllerParams:
    """ControllerParams of the paper's case study ``case`` (1: regulation, scheme 1;
    2: tracking, scheme 2).

    ``paper=True`` gives the paper's slow gains with its printed K1, K2 (unstable on
    this model, see the README); otherwise the default slow gains with the designed
    fast gains.  ``overrides`` replace any field.
    """
    if case not in (1, 2):
        raise ValueError(f"case = {case!r} must be 1 or 2")
    if paper:
        base = dict(PAPER_SLOW[case], fast_gains="paper", tau_w=0.0, tau_v=0.0)
    else:
        base = dict(scheme_defaults(case), fast_gains="designed")
    base.update(overrides)
    return ControllerParams(scheme=case, **base)
