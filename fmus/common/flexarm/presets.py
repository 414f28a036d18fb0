"""Controller presets for the paper's case studies (section 6) on the default arm.

The paper's slow gains and its printed fast gains are kept as they are; the designed
fast gains come from :mod:`flexarm.design` (structured u_f = K1 dz_f/dt_f + K2 z_f,
largest spectral radius of the sampled closed loop minimized over the design points of
:func:`flexarm.design.path_equilibria`: nine equilibria of the task, each with the new
torque reaching the plant at once, 1 ms late and one whole 5 ms sample late, as under
masters that step the FMUs in parallel).  Regenerate with the command given beside each.

Pure data: no imports, no functions.  The case studies' ControllerParams are made from
these by :mod:`flexarm.cases`.
"""

__all__ = ["PAPER_K1", "PAPER_K2", "PAPER_SLOW", "SLOW", "U_F_SHARE", "TAU_W",
           "DESIGNED_GAINS", "PRESET_CHECKS"]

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
#: docs/controller.md).  Scheme 1: chosen so that the slow system alone (eqn 13 with
#: eqns 20-21 on the equivalent rigid arm, flexarm.design.slow_system_eigenvalues) is
#: stable on every plane, as Tikhonov's theorem asks (the previous preset k_P = 150,
#: k_D = 4, k_F = 0, k_I = 15 was not beyond k_e = 150 N/m: 1.015 at 500, and u_f had
#: to stabilize it): k_P = 300 N/m, k_D = 6, k_F = 1, k_I = 15, worst 0.9933 over
#: k_e = 20-500.  With a stable slow loop the washout of dz_f (tau_v) works in scheme 1
#: too (with the old slow gains its designs reached only 1.0033).  Scheme 2: a
#: light compliance (k_A ddp_c + k_V dp_c = f_d - f: decay rate k_V / (2 k_A) = 3.6 1/s
#: for k_e >= 9 N/m, where the paper's and the previous presets' slowest pole on soft
#: planes was about k_e / k_V), the washout of dz_f, and k_P = 200 1/s^2 (with 100 a 10 % payload mismatch left the tip 1.4 mm off: the
#: missed weight acts along the vertical plane, where there is no integral action).
SLOW = {
    1: dict(k_P=300.0, k_D=6.0, k_F=1.0, k_I=15.0, tau_v=0.1),
    2: dict(k_P=200.0, k_D=22.0, k_A=0.7, k_V=5.0, tau_v=0.1),
}

#: ControllerParams.u_f_share per scheme: while a joint saturates, u_f is bounded by
#: this share of tau_max.  Measured with benchmarks/kick_recovery.py (docs/controller.md):
#: case 1 (present presets) recovers from 20 of 25 large disturbances with 1, 19 with
#: 0.5 and 14 with 0.25 (the previous slow gains: 10 with 1 and 19 with 0.25); case 2
#: (k_P = 100) from 7 of 20 with 0.25 and 11 with 1 (k_P = 200: 6 and 7).
U_F_SHARE = {1: 1.0, 2: 1.0}


#: Washout time constant of z_f [s] the designed gains are made for (ControllerParams.tau_w).
TAU_W = 0.1

#: Designed fast gains (K1, K2) for the SLOW gains of each scheme and TAU_W, over the
#: task's path (27 design points) in every environment of flexarm.design.K_E_SET, and
#: for scheme 2 also with u_f scaled by 0.7 and 1.4 (flexarm.design.GAIN_MARGIN); worst
#: spectral radius in brackets.  Each design started from the previous one.
DESIGNED_GAINS = {
    # python -m flexarm.design --scheme 1  (0.99667, 135 points; best from zero gains)
    1: (((-1.57725, 0.047354, -0.0695957, 0.0609565), (-0.881472, 0.108804, -0.104157, 0.0188621)),
        ((0.581521, -0.0585406, 0.106106, -0.7662), (0.338164, 0.156751, 0.0665574, -0.518468))),
    # python -m flexarm.design --scheme 2 --starts 0 --start FILE  (0.99564, 405 points;
    # started from the quick design for these slow gains)
    2: (((0.562011, 0.168674, 0.525943, -0.026798), (0.149996, -0.00920184, 0.147245, -0.00326796)),
        ((3.88365, 0.956875, 2.43674, 0.0483487), (-0.0257673, -0.0855866, 1.14839, -0.0444166))),
}


#: The controller's self-checks at each scheme's preset point (default arm, the case's
#: parameters, DESIGNED_GAINS, h_int = 1 ms): rho_goal with the torque at once, 1 ms and
#: one sample late (flexarm.design.goal_spectral_radius), rho_slow on k_e = 50, 20, 500
#: N/m (flexarm.design.slow_goal_radius), and the task inside the model on the nominal
#: plane (flexarm.design.task_validity: None).  flexarm.design.self_checks returns these
#: instead of computing them (about 60 ms) at that point; tests/test_design.py recomputes them.
PRESET_CHECKS = {
    1: dict(rho_goal=(0.9925946005231006, 0.992109723926357, 0.989943547601773),
            rho_slow=(0.9854944768160888, 0.9933427625945871, 0.9928746891431487),
            k_e=(50.0, 20.0, 500.0), validity=None),
    2: dict(rho_goal=(0.9872660645027045, 0.9872647204308773, 0.987258892807758),
            rho_slow=(0.9828224844275588, 0.9825560649932445, 0.9843387500203872),
            k_e=(50.0, 20.0, 500.0), validity=None),
}
