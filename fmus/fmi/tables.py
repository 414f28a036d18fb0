"""The FMU interface contract: the variable tables of the two FMUs (their values become
models in :mod:`flexarm_fmi.convert`).

Plant ``FlexArmPlant`` and controller ``CompositeController`` connect name to name:
the controller's inputs carry the names of the plant outputs it needs, and the plant's
input ``tau`` is the controller's output.  Both describe the arm with the same
parameters (:data:`ARM_VARS`), two modes per link (the FMI interface has fixed size).
"""
from __future__ import annotations

from typing import Dict, List, Tuple

from flexarm.control import BUMPLESS_TIP_TOLERANCE, ControllerParams
from flexarm.params import ArmParams, ContactParams, LinkParams, field_range
from flexarm.presets import DESIGNED_GAINS, ROBUST_TASK_TAIL, SLOW
from flexarm.trajectory import Trajectory

from .variables import Var, check_range, vector

__all__ = ["ARM_VARS", "CONTACT_VARS", "PLANT_TABLE", "CONTROLLER_TABLE", "FAST_GAINS",
           "invalid_parameters"]

_A, _L1, _L2, _C = ArmParams(), LinkParams(), LinkParams(), ContactParams()


def _rng(cls, name: str) -> dict:
    """unit, min, max, lo_open of a dataclass field: ranges are stated there, once."""
    r = field_range(cls, name)
    return dict(unit=r.unit, min=r.lo, max=r.hi, lo_open=r.lo_open)


ARM_VARS: Tuple[Var, ...] = (
    *vector("l", (_L1.length, _L2.length), "parameter", "l_i, length of link {i}",
            **_rng(LinkParams, "length")),
    *vector("rho", (_L1.rho, _L2.rho), "parameter", "rho_i, linear density of link {i}",
            **_rng(LinkParams, "rho")),
    *vector("EI", (_L1.EI, _L2.EI), "parameter", "(EI)_i, flexural rigidity of link {i}",
            **_rng(LinkParams, "EI")),
    *vector("D", (0.0,) * 4, "parameter",
            "D, link damping (diagonal, eqn 5), mode {i} (order delta11 delta12 delta21 "
            "delta22)", **_rng(LinkParams, "damping")),
    *vector("m_h", (_A.m_h1, _A.m_h2), "parameter", "m_h{i}, mass of hub {i}",
            **_rng(ArmParams, "m_h1")),
    *vector("J_h", (_A.J_h1, _A.J_h2), "parameter", "J_h{i}, inertia of hub {i}",
            **_rng(ArmParams, "J_h1")),
    Var("J_h2_rotor", "parameter", _A.J_h2_rotor,
        "share of J_h2 on the rotor (link 2 side); the rest rides link 1's tip",
        **_rng(ArmParams, "J_h2_rotor")),
    Var("m_p", "parameter", _A.m_p, "m_p, payload mass", **_rng(ArmParams, "m_p")),
    Var("J_p", "parameter", _A.J_p, "J_p, payload inertia", **_rng(ArmParams, "J_p")),
    Var("J_modes_1", "parameter", _A.J_modes_1,
        "tip rotary inertia of link 1's clamped-mass modes (0.13383 reproduces the "
        "paper's K)", **_rng(ArmParams, "J_modes_1")),
    Var("J_modes_1_computed", "parameter", False,
        "true: compute link 1's modal tip inertia from the present parameters instead of "
        "J_modes_1", type="Boolean"),
    Var("g0", "parameter", _A.g0, "gravity acceleration, acting along -y",
        **_rng(ArmParams, "g0")),
)

CONTACT_VARS: Tuple[Var, ...] = (
    Var("k_e", "parameter", _C.k_e, "k_e, contact stiffness of the plane (eqn 23)",
        **_rng(ContactParams, "k_e")),
    *vector("n", _C.n, "parameter", "n, unit normal of the contact plane, component {i} "
            "(eqn 22)", **_rng(ContactParams, "n")),
    *vector("p_o", _C.p_o, "parameter", "p_o, a point of the undeformed plane, component "
            "{i} (eqn 23)", **_rng(ContactParams, "p_o")),
)

_Q = "theta[1..2], delta[1..4]"
PLANT_TABLE: Tuple[Var, ...] = (
    *vector("tau", (0.0, 0.0), "input", "tau_{i}, torque of joint {i} (eqn 5)", unit="N.m"),
    *vector("theta", (0.0, 0.0), "output", "theta_{i}, angle of joint {i}", unit="rad"),
    *vector("dtheta", (0.0, 0.0), "output", "dtheta_{i}/dt, rate of joint {i}",
            unit="rad/s"),
    *vector("delta", (0.0,) * 4, "output", "delta_ij, modal deflection {i} (order delta11 "
            "delta12 delta21 delta22, eqn 2)", unit="m"),
    *vector("ddelta", (0.0,) * 4, "output", "d delta_ij/dt, modal deflection rate {i}",
            unit="m/s"),
    *vector("p", (0.0, 0.0), "output", "p, tip position, component {i} (eqn 3)", unit="m"),
    *vector("dp", (0.0, 0.0), "output", "dp/dt, tip velocity, component {i} (eqn 4)",
            unit="m/s"),
    *vector("f", (0.0, 0.0), "output", "f, force of the arm on the environment, component "
            "{i} (eqn 23)", unit="N"),
    Var("energy", "output", 0.0, "total energy: kinetic + gravity + elastic + contact",
        unit="J"),
    *ARM_VARS, *CONTACT_VARS,
    Var("static_start", "parameter", True, "true: start at rest in the static equilibrium "
        "under gravity with the tip at p_start; false: start at theta_start, delta_start",
        type="Boolean"),
    *vector("p_start", (0.55, -0.55), "parameter", "p(0), initial tip position, component "
            "{i} (static start)", unit="m"),
    *vector("theta_start", (-1.396, 1.462), "parameter", "theta_{i}(0) (explicit start; "
            "default: the paper's printed state)", unit="rad"),
    *vector("delta_start", (-0.106, 0.001, -0.009, -0.0001), "parameter",
            "delta(0), component {i} (explicit start; default: the paper's printed state)",
            unit="m"),
    Var("modes_per_link", "parameter", 2, "clamped-mass modes per link in the plant "
        "(eqn 2); outputs delta, ddelta are the first two of each link, the tip and the "
        "force come from all (for unmodelled dynamics against a 2-mode controller)",
        type="Integer", min=2, max=6),
    Var("h_int", "parameter", 1e-3, "internal RK4 step; a communication step is split "
        "into ceil(step / h_int) equal substeps (at most 100000 per doStep: a longer step is "
        "refused)",
        unit="s", min=1e-6, max=0.1),
    *vector("k", (0.0,) * 4, "calculatedParameter", "k_ij, modal stiffness {i} (matrix K, "
            "eqn 5)", unit="N/m"),
    *vector("f_n", (0.0,) * 4, "calculatedParameter", "natural frequency of clamped-mass "
            "mode {i}", unit="Hz"),
    Var("epsilon", "calculatedParameter", 0.0, "epsilon = 1/sqrt(min k), singular "
        "perturbation parameter (eqn 8)", unit="1"),
    *vector("m", (0.0, 0.0), "calculatedParameter", "m_i = rho_i l_i, mass of link {i}",
            unit="kg"),
    *vector("d", (0.0, 0.0), "calculatedParameter", "d_i = l_i / 2, centre of mass of "
            "link {i}", unit="m"),
    # appended: the value references of the variables above stay those of earlier builds
    Var("zeta_unmodelled", "parameter", 0.0, "damping ratio of each link's modes beyond "
        "the second (modes_per_link > 2), D = 2 zeta omega m (0: undamped, as the paper's "
        "links; structural damping of metal links is typically 0.005-0.02)", unit="1",
        min=0.0, max=1.0),
    *vector("f_ext", (0.0, 0.0), "input", "f_ext, external force on the tip (a "
            "disturbance), base frame, component {i}; enters eqn 5 as +J^T f_ext, the path "
            "of the contact force", unit="N"),
)

#: fast_gains codes of the controller FMU
FAST_GAINS = {0: "custom", 1: "designed", 2: "paper", 3: "lq", 4: "quick", 5: "auto"}

_S1 = SLOW[1]
_T = Trajectory()
_CP = ControllerParams()
_K1, _K2 = DESIGNED_GAINS[1]
CONTROLLER_TABLE: Tuple[Var, ...] = (
    *vector("theta", (0.0, 0.0), "input", "theta_{i}, measured angle of joint {i}",
            unit="rad"),
    *vector("dtheta", (0.0, 0.0), "input", "measured rate of joint {i}", unit="rad/s"),
    *vector("delta", (0.0,) * 4, "input", "measured modal deflection {i}", unit="m"),
    *vector("ddelta", (0.0,) * 4, "input", "measured modal deflection rate {i}",
            unit="m/s"),
    *vector("f", (0.0, 0.0), "input", "measured contact force, component {i}", unit="N"),
    *vector("tau", (0.0, 0.0), "output", "tau_{i} = g_theta + J_theta^T f + u_s + u_f, "
            "joint {i} (eqns 7, 16), held over T_s", unit="N.m"),
    *vector("u_s", (0.0, 0.0), "output", "u_s, slow control, joint {i} (eqn 20 or 27)",
            unit="N.m"),
    *vector("u_f", (0.0, 0.0), "output", "u_f, fast control, joint {i} (eqn 19)",
            unit="N.m"),
    *vector("p_d", _T.p_start, "output", "p_d, desired tip position, component {i}",
            unit="m"),
    *vector("f_d", (0.0, 0.0), "output", "f_d, desired contact force, component {i}",
            unit="N"),
    *vector("p", (0.0, 0.0), "output", "p = k(theta, delta), tip position from the "
            "controller's direct kinematics, component {i} (eqn 3)", unit="m"),
    Var("scheme", "parameter", 1, "1: regulation (eqns 20-21); 2: tracking (eqns 27-31)",
        type="Integer", **_rng(ControllerParams, "scheme")),
    Var("fast_control", "parameter", True, "u_f (eqn 19) on; off: slow control only",
        type="Boolean"),
    Var("k_P", "parameter", _S1["k_P"], "k_P, position gain (N/m in scheme 1, 1/s2 in "
        "scheme 2)", **_rng(ControllerParams, "k_P")),
    Var("k_D", "parameter", _S1["k_D"], "k_D, damping gain (N.m.s/rad in scheme 1, 1/s in "
        "scheme 2)", **_rng(ControllerParams, "k_D")),
    Var("k_F", "parameter", _S1["k_F"], "k_F, force gain (eqn 21)",
        **_rng(ControllerParams, "k_F")),
    Var("k_I", "parameter", _S1["k_I"], "k_I, force integral gain (eqn 21)",
        **_rng(ControllerParams, "k_I")),
    Var("k_A", "parameter", _CP.k_A, "k_A (eqn 31)", **_rng(ControllerParams, "k_A")),
    Var("k_V", "parameter", _CP.k_V, "k_V (eqn 31)", **_rng(ControllerParams, "k_V")),
    Var("T_s", "parameter", _CP.T_s, "sampling period of the controller (at most "
        "20000 samples per doStep: a longer step is refused)", **_rng(ControllerParams, "T_s")),
    *vector("p_start", _T.p_start, "parameter", "start of p_d, component {i}",
            **_rng(Trajectory, "p_start")),
    *vector("p_goal", _T.p_goal, "parameter", "end of p_d, component {i}",
            **_rng(Trajectory, "p_goal")),
    Var("t_move", "parameter", _T.t_move, "duration of the quintic p_d",
        **_rng(Trajectory, "t_move")),
    *vector("f_goal", _T.f_goal, "parameter", "final f_d, component {i}",
            **_rng(Trajectory, "f_goal")),
    Var("t_force", "parameter", _T.t_force, "duration of the quintic f_d",
        **_rng(Trajectory, "t_force")),
    Var("fast_gains", "parameter", 5, "source of K1, K2: 0 the K1, K2 parameters; 1 "
        "designed for the scheme's preset slow gains; 2 the paper's; 3 LQ on eqn 15 with "
        "q_z, q_dz, r; 4 designed at initialization for the present parameters (a few "
        "seconds, kept in designs/ of $FLEXARM_CACHE (default ~/.cache/flexarm); the gains are "
        "published in K1, K2); 5 (default) 1 at the presets' design point (the default "
        "arm, the scheme's slow gains, T_s, task, k_e_nominal), 4 off it",
        type="Integer", min=0, max=5),
    *(Var(f"K1[{i},{j}]", "parameter", _K1[i - 1][j - 1], f"K1, fast gain on dz_f/dt_f, "
          f"row {i} column {j} (eqn 19; used when fast_gains = 0)", unit="1")
      for i in (1, 2) for j in (1, 2, 3, 4)),
    *(Var(f"K2[{i},{j}]", "parameter", _K2[i - 1][j - 1], f"K2, fast gain on z_f, row {i} "
          f"column {j} (eqn 19; used when fast_gains = 0)", unit="1")
      for i in (1, 2) for j in (1, 2, 3, 4)),
    Var("q_z", "parameter", _CP.q_z, "LQ weight on z_f (fast_gains = 3)",
        **_rng(ControllerParams, "q_z")),
    Var("q_dz", "parameter", _CP.q_dz, "LQ weight on dz_f/dt_f (fast_gains = 3)",
        **_rng(ControllerParams, "q_dz")),
    Var("r", "parameter", _CP.r, "LQ weight on u_f (fast_gains = 3)",
        **_rng(ControllerParams, "r")),
    *vector("tau_max", _CP.tau_max, "parameter", "actuator limit of joint {i}: tau is "
            "clipped to [-tau_max, tau_max]; the force integral is held while saturated",
            **_rng(ControllerParams, "tau_max")),
    Var("u_f_share", "parameter", _CP.u_f_share, "while a joint saturates the fast action "
        "yields first: |u_f[i]| <= u_f_share tau_max[i] before tau is clipped; 1: tau "
        "clipped only (the preset of both schemes)",
        **_rng(ControllerParams, "u_f_share")),
    Var("k_e_nominal", "parameter", _CP.k_e_nominal, "contact stiffness the controller "
        "assumes for its stability check (rho_goal); the control law needs no model of the "
        "environment", **_rng(ControllerParams, "k_e_nominal")),
    Var("rho_goal", "calculatedParameter", 0.0, "spectral radius of the sampled closed loop "
        "(the controller's own model and gains) at the goal equilibrium, worst of the torque "
        "applied at once, 1 ms and one sample late; above 1: unstable (a warning names the "
        "cause)", unit="1"),
    Var("z_s_at_state", "parameter", True, "evaluate eqn 12 at the measured state (true) "
        "or at delta = 0 as in the paper (false)", type="Boolean"),
    Var("tau_w", "parameter", _CP.tau_w, "washout time constant of z_f: u_f = K1 dz_f + "
        "K2 (z_f - w), w the low-pass of z_f, so u_f vanishes at rest even with a model "
        "mismatch; 0: eqn 19 as printed", **_rng(ControllerParams, "tau_w")),
    Var("tau_v", "parameter", _CP.tau_v, "washout time constant of dz_f/dt_f: u_f = K1 "
        "(dz_f - v) + K2 (z_f - w), v the low-pass of dz_f, so a slow motion gives no slow "
        "u_f; 0: eqn 19 as printed; preset 0.1 (both schemes)",
        **_rng(ControllerParams, "tau_v")),
    *ARM_VARS,
    Var("rho_slow", "calculatedParameter", 0.0, "spectral radius of the slow system alone "
        "(eqn 13 with the slow law on the equivalent rigid arm) at the goal, worst over "
        "k_e_nominal, 20 and 500 N/m (a plane where the goal lies beyond the arm's "
        "reach left out); above 1 the composite design's premise fails "
        "(a warning names the plane): u_f must then stabilize the slow loop", unit="1"),
    Var("k_It", "parameter", _CP.k_It, "integral gain along the plane: p_r gains k_It eta, "
        "eta the integral of the position error orthogonal to f_goal; removes the tip "
        "error a wrong model leaves along the plane; 0: the paper's law",
        **_rng(ControllerParams, "k_It")),
    Var("bumpless", "parameter", _CP.bumpless, "the washouts start at the first sample's "
        "z_f and dz_f/dt_f, so u_f starts at 0 (a wrong model's static z_f at the start "
        f"does not kick u_f), when that sample's tip is within "
        f"{100 * BUMPLESS_TIP_TOLERANCE:g} cm of p_start; otherwise, "
        "and with false, they start at 0 (preset: true)", type="Boolean"),
    Var("rho_robust", "calculatedParameter", 0.0, "robustness margin: worst spectral "
        "radius of the sampled loop (the torque at once, at the path's start and the goal) "
        "over two plants whose link densities differ from the controller's by 10 % both "
        "ways (of the declared model error, 10 % in every arm parameter, the corners that "
        "move link 1's first mode the most); above 1 such a plant is unstable", unit="1"),
    Var("robust_task", "calculatedParameter", False, "the task, run in process at "
        "initialization on the controller's model and the same two plants (the plane "
        "the controller assumes, from each "
        f"plant's static start, to max(t_move, t_force) + {ROBUST_TASK_TAIL:g} s), goes "
        "through on every one; "
        "false: a plant inside that model error is lost during the task, which rho_robust "
        "(equilibria) cannot see, and a warning names it", type="Boolean"),
)


def invalid_parameters(table: Tuple[Var, ...], values: Dict[str, object]) -> List[str]:
    """Messages for the parameters of ``table`` outside their ranges."""
    msgs = []
    for v in table:
        if v.causality == "parameter":
            m = check_range(v, values[v.name])
            if m:
                msgs.append(m)
    return msgs
