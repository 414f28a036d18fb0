"""Controller presets for the paper's case studies (section 6) on the default arm.

The paper's slow gains and its printed fast gains are kept as they are; the designed
fast gains come from :mod:`flexarm.design` (structured u_f = K1 dz_f/dt_f + K2 z_f,
largest spectral radius of the sampled closed loop minimized over the design points of
:func:`flexarm.design.path_equilibria`: nine equilibria of the task, each with the new
torque reaching the plant at once, 1 ms late and one whole 5 ms sample late, as under
masters that step the FMUs in parallel).  Regenerate with the command given beside each.
"""

#: Fast gains printed in section 6 (the paper's LQ design on eqn 15, weights unknown).
PAPER_K1 = ((-0.0372, -0.0204, -0.0375, 0.1495), (0.0573, 0.0903, 0.0080, -0.7856))
PAPER_K2 = ((-0.1033, -0.0132, -0.0059, -0.0053), (-0.0882, 0.0327, -0.0537, -0.0217))

#: Slow gains of section 6.
PAPER_SLOW = {
    1: dict(k_P=100.0, k_D=4.0, k_F=100.0, k_I=500.0),
    2: dict(k_P=100.0, k_D=22.0, k_A=0.7813, k_V=13.75),
}

#: Slow gains used by default: the paper's, except scheme 1's force gains (see README).
SLOW = {
    1: dict(k_P=100.0, k_D=4.0, k_F=30.0, k_I=150.0),
    2: dict(k_P=100.0, k_D=22.0, k_A=0.7813, k_V=13.75),
}

#: Designed fast gains (K1, K2) for the SLOW gains of each scheme.
DESIGNED_GAINS = {
    # python -m flexarm.design --scheme 1 --set k_F=30 --set k_I=150
    1: (((-3.51675, 0.173151, -0.293243, 0.0212038), (-4.18038, 0.620352, -0.548468, 0.00332297)),
        ((4.5964, 1.25084, 0.867345, 0.537648), (3.57879, 0.0492408, 2.00342, -0.125754))),
    # python -m flexarm.design --scheme 2 --set k_D=22
    2: (((-0.254169, 0.513577, 0.491319, -0.011848), (0.0601355, 0.00300521, 0.159997, -0.00586228)),
        ((5.10608, 0.852301, -0.691063, -0.0781524), (2.51093, -1.02172, 0.080353, -0.127443))),
}


def case_params(case: int, paper: bool = False, **overrides):
    """ControllerParams of the paper's case study ``case`` (1: regulation, scheme 1;
    2: tracking, scheme 2).

    ``paper=True`` gives the paper's slow gains with its printed K1, K2 (unstable on
    this model, see the README); otherwise the default slow gains with the designed
    fast gains.  ``overrides`` replace any field.
    """
    from .control import ControllerParams
    if case not in (1, 2):
        raise ValueError(f"case = {case!r} must be 1 or 2")
    if paper:
        base = dict(PAPER_SLOW[case], fast_gains="paper")
    else:
        base = dict(SLOW[case], fast_gains="designed")
    base.update(overrides)
    return ControllerParams(scheme=case, **base)
