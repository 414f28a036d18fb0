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
           "DESIGNED_GAINS", "PRESET_CHECKS", "ROBUST_TASK_TAIL"]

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
#: docs/controller.md) and for a plant whose arm parameters differ from the model by up
#: to 10 % (docs/robustness.md, "A wrong model").  Scheme 1: chosen so that the slow
#: system alone (eqn 13 with eqns 20-21 on the equivalent rigid arm,
#: flexarm.design.slow_system_eigenvalues) is stable on every plane, as Tikhonov's
#: theorem asks (an earlier preset k_P = 150, k_D = 4, k_F = 0, k_I = 15 was not beyond
#: k_e = 150 N/m: 1.015 at 500, and u_f had to stabilize it): k_P = 300 N/m, k_F = 1,
#: k_I = 15, and k_D = 8 (with the previous 6 the slow pair on k_e = 500 at the path's
#: start decayed at only 0.85 1/s, and no fast design held both that plane and the
#: wrong plants: 1.00041; with 8 it decays at 2.00 1/s).  With a stable slow loop the
#: washout of dz_f (tau_v) works in scheme 1 too.  Scheme 2: a light compliance
#: (k_A ddp_c + k_V dp_c = f_d - f) with k_V = 7 (its pair on k_e = 500 decays at 4.63
#: 1/s, with the previous 5 at 3.09, and again only the faster one lets a design hold
#: the wrong plants: 1.00082 with 5), the washout of dz_f, and k_P = 200 1/s^2 (with
#: 100 a 10 % payload mismatch left the tip 1.4 mm off: the missed weight acts along the
#: vertical plane, where there is no integral action).
SLOW = {
    1: dict(k_P=300.0, k_D=8.0, k_F=1.0, k_I=15.0, tau_v=0.1),
    2: dict(k_P=200.0, k_D=22.0, k_A=0.7, k_V=7.0, tau_v=0.1),
}

#: ControllerParams.u_f_share per scheme: while a joint saturates, u_f is bounded by
#: this share of tau_max.  Measured with benchmarks/kick_recovery.py (docs/robustness.md,
#: "Large disturbances"): case 1 (present presets) recovers from 14 of 25 large
#: disturbances with 1, 15 with 0.5, 0.25 and 0.15, 13 with 0.35: no share clearly
#: better (with k_D = 6 and its fast gains: 20 with 1, 19 with 0.5, 14 with 0.25);
#: case 2 from 12 of 20 with 1 and 5-8 with the smaller shares (k_V = 5: 7 with 1).
U_F_SHARE = {1: 1.0, 2: 1.0}


#: Washout time constant of z_f [s] the designed gains are made for (ControllerParams.tau_w).
TAU_W = 0.1

#: Designed fast gains (K1, K2) for the SLOW gains of each scheme and TAU_W, by one
#: minimax over every set at once (flexarm.design.design_for): the task's path (27
#: design points: nine equilibria, the torque at once, 1 ms and 5 ms late) in every
#: environment of flexarm.design.K_E_SET, for scheme 2 also with u_f scaled by 0.7 and
#: 1.4 (flexarm.design.GAIN_MARGIN); the undamped third modes (54 points); and the
#: model error, 10 % in every arm parameter (the start, middle, goal and a free-space
#: point on flexarm.design.checks.UNCERTAINTY_SET's plants and on drawn ones).  Worst
#: spectral radius per set in brackets (presets' points / model error / undamped third
#: modes); the files beside the commands keep the draws and the command.
DESIGNED_GAINS = {
    # OPENBLAS_NUM_THREADS=1 python benchmarks/robust_presets_design.py --scheme 1
    #   --set k_D=8 --start benchmarks/robust_presets_scheme1_round2.json
    #   (benchmarks/robust_presets_scheme1_kD8.json; 0.99888 / 0.99861 / 0.99918)
    1: (((-2.311381943945566, 0.29953242344211284, -0.20359096383178527, 0.047599900213560496),
         (-1.6395753354888902, 0.3287704588958712, -0.3092395997985003, 0.02730626241367986)),
        ((0.1822970180033587, -0.8462688217453281, 0.019523588635531094, -0.6221858613725962),
         (0.03348339958098317, -1.1303768618182655, -0.6296387325672139, -0.7391963481101994))),
    # OPENBLAS_NUM_THREADS=1 python benchmarks/robust_presets_design.py --scheme 2
    #   --set k_V=7 --start benchmarks/robust_presets_scheme2_round2.json
    #   (benchmarks/robust_presets_scheme2_kV7.json; 0.99948 / 0.99912 / 0.99981)
    2: (((1.248939822299463, 0.09744417301541491, 0.5532280578346247, -0.029664994763694066),
         (0.16786748114474515, -0.025503964976295087, 0.13665098692770014, -0.0031844132529373435)),
        ((3.718024444946732, -0.3324482808991291, 4.540966986741199, 0.1467798100796169),
         (0.11218451298969315, -0.22461107591162122, 0.9866051875213793, -0.02582336742699839))),
}


#: flexarm.design.checks.robust_task runs the task on the model-error plants for
#: max(t_move, t_force) + this long [s]: the motion, the force ramp and the start of the
#: rest, where a run the motion loses is lost
ROBUST_TASK_TAIL = 3.0


#: The controller's self-checks at each scheme's preset point (default arm, the case's
#: parameters, DESIGNED_GAINS, h_int = 1 ms): rho_goal with the torque at once, 1 ms and
#: one sample late (flexarm.design.goal_spectral_radius), rho_slow on k_e = 50, 20, 500
#: N/m (flexarm.design.slow_goal_radius), and the task inside the model on the nominal
#: plane (flexarm.design.task_validity: None).  flexarm.design.self_checks returns these
#: instead of computing them (about 60 ms) at that point; tests/test_design.py recomputes them.
PRESET_CHECKS = {
    1: dict(rho_goal=(0.99122360289333, 0.9915083538346182, 0.992418439167093),
            rho_slow=(0.9896180448814127, 0.9950546811407248, 0.9852874127365334),
            k_e=(50.0, 20.0, 500.0), validity=None),
    2: dict(rho_goal=(0.9848295135143958, 0.9848252331369948, 0.9848061739311007),
            rho_slow=(0.9760618526086849, 0.9756966328244498, 0.9767276774472184),
            k_e=(50.0, 20.0, 500.0), validity=None),
}
