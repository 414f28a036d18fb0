"""Design and verification of the fast gains on the sampled closed loop.

The paper designs K1, K2 (eqn 19) by LQ on the fast system (eqn 15) alone; here the
judge is the whole sampled closed loop (plant + controller, one sample period),
linearized at in-contact equilibria along the task.  One job per module:

- :mod:`~flexarm.design.points`: the design points (equilibria of the task, eqn 25),
  the environments (:data:`K_E_SET`), the plane a controller assumes, and whether a
  task's equilibria exist in the model (:func:`task_validity`);
- :mod:`~flexarm.design.linearize`: the loop matrices A0, B_u, C at a design point and
  over sets of environments, and the sampled slow system alone (eqn 13);
- :mod:`~flexarm.design.optimize`: the spectral radius and its minimization over the
  structured gains (the full design and the few-seconds quick design);
- :mod:`~flexarm.design.checks`: the controller's self-checks at initialization;
- :mod:`~flexarm.design.cache`: quick designs kept on disk by their parameters' content;
- :mod:`~flexarm.design.cli`: the command ``python -m flexarm.design``.

The resolution of a controller's ``fast_gains`` into K1, K2 (including the quick
design) is one layer above, in :mod:`flexarm.gains`.
"""
from .checks import (SelfChecks, at_preset_point, goal_spectral_radius, instability_cause,
                     self_checks, slow_goal_radius, task_check)
from .cli import main
from .linearize import (GAIN_MARGIN, QUICK_PATH_START, LoopMatrices, RigidEquivalent,
                        loop_matrices, robust_matrices, slow_system_eigenvalues,
                        unmodelled_matrices)
from .optimize import (QUICK, QUICK_BEFORE, QUICK_ZERO_FALLBACK, ActingPart, QuickSettings,
                       _lse, acting_part, design_for, design_structured_gains,
                       design_threads, nominal_lead, quick_design, spectral_radius)
from .points import (BEYOND_REACH, K_E_SET, DesignPoint, goal_point, nominal_plant,
                     path_equilibria, task_validity)

__all__ = ["DesignPoint", "LoopMatrices", "loop_matrices", "spectral_radius",
           "design_structured_gains", "nominal_lead", "path_equilibria", "task_validity",
           "robust_matrices", "design_for", "K_E_SET", "GAIN_MARGIN",
           "slow_system_eigenvalues", "slow_goal_radius", "unmodelled_matrices",
           "goal_point", "BEYOND_REACH", "QUICK_PATH_START", "QUICK_ZERO_FALLBACK",
           "goal_spectral_radius", "instability_cause", "nominal_plant", "quick_design",
           "RigidEquivalent", "main", "SelfChecks", "self_checks", "task_check",
           "at_preset_point", "QuickSettings", "QUICK", "QUICK_BEFORE", "ActingPart",
           "acting_part", "design_threads"]
