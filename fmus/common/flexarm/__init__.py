"""flexarm: physics and control laws of Siciliano & Villani (2000), "Parallel force and
position control of flexible manipulators", IEE Proc. Control Theory Appl. 147(6).

One source of truth for the plant FMU, the controller FMU, the orchestrator and the
tests.  Pure Python (numpy, scipy); no mutable module-level state.
"""
from .contact import contact_energy, contact_force, penetration
from .model import DynamicsTerms, FlexibleArm, RigidTerms
from .modes import LinkModes, clamped_mass_modes
from .params import ArmParams, ContactParams, LinkParams
from .plant import Plant
from .statics import StaticState, rigid_inverse_kinematics, static_equilibrium

__version__ = "0.1.0"

#: Joint angles and deflections printed in section 6 for p(0) = [0.55, -0.55] m.
PAPER_THETA0 = (-1.396, 1.462)
PAPER_DELTA0 = (-0.106, 0.001, -0.009, -0.0001)

__all__ = [
    "ArmParams", "ContactParams", "LinkParams", "LinkModes", "clamped_mass_modes",
    "FlexibleArm", "DynamicsTerms", "RigidTerms", "Plant", "StaticState",
    "static_equilibrium", "rigid_inverse_kinematics", "contact_force", "contact_energy",
    "penetration", "PAPER_THETA0", "PAPER_DELTA0", "__version__",
]
