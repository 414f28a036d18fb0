"""Controller presets for the paper's case studies (section 6) on the default arm.

The paper's slow gains and its printed fast gains are kept as they are; the designed
fast gains come from :mod:`flexarm.design` (structured u_f = K1 dz_f/dt_f + K2 z_f,
largest spectral radius of the sampled closed loop minimized over the design points of
:func:`flexarm.design.path_equilibria`).  Regenerate with the command given beside each.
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
    1: (((-4.15797, -0.0476784, -0.0109304, -0.0255713), (-4.77815, 0.991275, -1.55994, 0.020889)),
        ((6.21712, 2.05515, 0.97123, -2.92802), (1.60589, -4.75404, 1.83776, -0.829405))),
    # python -m flexarm.design --scheme 2 --set k_D=22
    2: (((-0.205646, 0.420585, 0.418836, 0.157935), (-0.0482814, 0.116856, 0.202487, 0.0369918)),
        ((2.87681, 0.511668, -0.512447, 0.790758), (2.65273, -1.02769, -0.670038, -0.1989))),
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
