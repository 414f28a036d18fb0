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

#: Slow gains (and the washout of dz_f, tau_v) used by default, retuned for
#: environments the controller is not told about (k_e from 20 to 500 N/m, see
#: docs/controller.md): scheme 1 without the proportional force term (k_F k_e adds to
#: the normal stiffness of the slow law and breaks the time-scale separation on stiff
#: planes) and with k_P = 150 N/m (with 100 the slowest pole, on k_e = 20 at the goal,
#: decayed at 0.63 1/s and left the tip 1.8 mm off after 10 s; 150: 1.0 1/s, every k_e
#: settles; 200 was faster still but recovered from 13 of 25 large disturbances,
#: against 19 with 150 and 25 with 100, benchmarks/kick_recovery.py); scheme 2 with a
#: light compliance (k_A ddp_c + k_V dp_c = f_d - f: decay rate k_V / (2 k_A) = 3.6 1/s
#: for k_e >= 9 N/m, where the paper's and the previous presets' slowest pole on soft
#: planes was about k_e / k_V), the washout of dz_f, and k_P = 200 1/s^2 (with 100 a 10 % payload mismatch left the tip 1.4 mm off: the
#: missed weight acts along the vertical plane, where there is no integral action).
SLOW = {
    1: dict(k_P=150.0, k_D=4.0, k_F=0.0, k_I=15.0, tau_v=0.0),
    2: dict(k_P=200.0, k_D=22.0, k_A=0.7, k_V=5.0, tau_v=0.1),
}

#: ControllerParams.u_f_share per scheme: while a joint saturates, u_f is bounded by
#: this share of tau_max.  Measured with benchmarks/kick_recovery.py (docs/controller.md):
#: case 1 recovers from 19 of 25 large disturbances with 0.25 and from 10 with 1 (k_P =
#: 100: 25 and 10); case 2 (k_P = 100) from 7 of 20 with 0.25 and 11 with 1 (k_P = 200:
#: 6 and 7).
U_F_SHARE = {1: 0.25, 2: 1.0}


def scheme_defaults(scheme: int) -> dict:
    """The ControllerParams fields a scheme's preset sets (SLOW and U_F_SHARE)."""
    return dict(SLOW[scheme], u_f_share=U_F_SHARE[scheme])


#: Washout time constant of z_f [s] the designed gains are made for (ControllerParams.tau_w).
TAU_W = 0.1

#: Designed fast gains (K1, K2) for the SLOW gains of each scheme and TAU_W, over the
#: task's path (27 design points) in every environment of flexarm.design.K_E_SET, and
#: for scheme 2 also with u_f scaled by 0.7 and 1.4 (flexarm.design.GAIN_MARGIN); worst
#: spectral radius in brackets.  Each design started from the previous one.
DESIGNED_GAINS = {
    # python -m flexarm.design --scheme 1 --starts 8 --start FILE  (0.99737, 135 points;
    # FILE the k_P = 100 presets (0.99738 from them); best: the first random start)
    1: (((0.040724, 0.974617, -1.06828, -0.00416748), (-0.610789, 0.19148, -0.214785, -0.000780929)),
        ((1.91189, 2.26184, 1.05186, -0.778265), (1.05827, 0.684722, 0.100172, -0.200148))),
    # python -m flexarm.design --scheme 2 --starts 0 --start FILE  (0.99564, 405 points;
    # started from the quick design for these slow gains)
    2: (((0.562011, 0.168674, 0.525943, -0.026798), (0.149996, -0.00920184, 0.147245, -0.00326796)),
        ((3.88365, 0.956875, 2.43674, 0.0483487), (-0.0257673, -0.0855866, 1.14839, -0.0444166))),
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
        base = dict(PAPER_SLOW[case], fast_gains="paper", tau_w=0.0)
    else:
        base = dict(scheme_defaults(case), fast_gains="designed")
    base.update(overrides)
    return ControllerParams(scheme=case, **base)
