"""Physical parameters of the flexible two-link arm and its environment (SI units).

Defaults are the arm of Siciliano & Villani (2000), section 6, completed with the data
the paper takes from De Luca & Siciliano (1991): hub inertias 0.1 kg m^2, payload
inertia 0.0005 kg m^2.

=====================  ==========  ========  =============================================
field                  default     unit      meaning
=====================  ==========  ========  =============================================
LinkParams.length      0.5         m         l_i, link length
LinkParams.rho         1.0         kg/m      rho_i, uniform linear density
LinkParams.EI          10.0        N m^2     (EI)_i, flexural rigidity
LinkParams.n_modes     2           -         m_i, clamped-mass assumed modes (eqn 2)
LinkParams.damping     0.0         N s/m     diagonal of D for this link's modes (eqn 5)
ArmParams.m_h1         1.0         kg        hub 1 mass (at the fixed base: no dynamics)
ArmParams.m_h2         1.0         kg        hub 2 mass, at the tip of link 1
ArmParams.J_h1         0.1         kg m^2    hub 1 inertia, rotates with theta_1
ArmParams.J_h2         0.1         kg m^2    hub 2 inertia (stator + rotor)
ArmParams.J_h2_rotor   0.5         -         fraction of J_h2 on the rotor (link 2 side)
ArmParams.m_p          0.1         kg        payload mass at the tip of link 2
ArmParams.J_p          0.0005      kg m^2    payload inertia
ArmParams.J_modes_1    0.13383     kg m^2    tip rotary inertia used for link 1's modes
ArmParams.g0           9.81        m/s^2     gravity, acting along -y
ContactParams.k_e      50.0        N/m       contact stiffness (eqn 23)
ContactParams.n        (1, 0)      -         unit normal of the plane (eqn 22)
ContactParams.p_o      (0.55, 0)   m         a point of the undeformed plane (eqn 23)
=====================  ==========  ========  =============================================

Derived (read-only): link mass m_i = rho_i l_i (0.5 kg), centre of mass d_i = l_i / 2
(0.25 m), inertia about the joint J_o,i = m_i l_i^2 / 3.

``J_modes_1`` is the rotary inertia at link 1's tip that the clamped-mass modes of link 1
see.  The paper's stiffness values k_11 = 38.79, k_12 = 513.37 come from 0.13383 kg m^2,
i.e. J_h2 + m_2 l_2^2 / 3 + J_p + m_p l_2^2 evaluated with the 1991 link mass 0.1 kg;
``None`` computes it from the present parameters instead (0.16717 kg m^2).  The modal
tip *mass* of link 1 is always m_h2 + m_2 + m_p, that of link 2 is m_p with inertia J_p.

All classes are frozen: change a value with :func:`dataclasses.replace`.  Invalid values
raise ``ValueError`` naming the field and its valid range.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional, Tuple

__all__ = ["LinkParams", "ArmParams", "ContactParams"]


def _check(name: str, value: float, lo: float | None, hi: float | None = None,
           lo_open: bool = False, hi_open: bool = False) -> None:
    """Raise ValueError unless ``value`` is a finite number inside the range."""
    rng = (("(" if lo_open else "[") + ("-inf" if lo is None else repr(lo)) + ", "
           + ("inf" if hi is None else repr(hi)) + (")" if hi_open or hi is None else "]"))
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} = {value!r} is not a number; valid range {rng}") from None
    bad = not math.isfinite(v)
    if lo is not None:
        bad = bad or (v <= lo if lo_open else v < lo)
    if hi is not None:
        bad = bad or (v >= hi if hi_open else v > hi)
    if bad:
        raise ValueError(f"{name} = {value!r} is outside the valid range {rng}")


def _as_tuple(name: str, value, length: int) -> Tuple[float, ...]:
    """Broadcast a scalar or check a sequence's length; returns a tuple of floats."""
    if isinstance(value, (int, float)):
        return (float(value),) * length
    t = tuple(float(v) for v in value)
    if len(t) != length:
        raise ValueError(f"{name} has {len(t)} entries; it needs {length}")
    return t


@dataclass(frozen=True)
class LinkParams:
    """One uniform Euler-Bernoulli link (eqn 1) and its assumed-modes expansion (eqn 2)."""

    length: float = 0.5
    rho: float = 1.0
    EI: float = 10.0
    n_modes: int = 2
    damping: Tuple[float, ...] | float = 0.0

    def __post_init__(self) -> None:
        _check("length", self.length, 0.0, None, lo_open=True)
        _check("rho", self.rho, 0.0, None, lo_open=True)
        _check("EI", self.EI, 0.0, None, lo_open=True)
        if not isinstance(self.n_modes, int) or isinstance(self.n_modes, bool) \
                or not 1 <= self.n_modes <= 6:
            raise ValueError(f"n_modes = {self.n_modes!r} must be an integer in [1, 6]")
        d = _as_tuple("damping", self.damping, self.n_modes)
        for j, dj in enumerate(d):
            _check(f"damping[{j + 1}]", dj, 0.0)
        object.__setattr__(self, "damping", d)

    @property
    def mass(self) -> float:
        """m_i = rho_i l_i [kg]."""
        return self.rho * self.length

    @property
    def d(self) -> float:
        """Centre of mass from the joint, d_i = l_i / 2 [m] (uniform link)."""
        return 0.5 * self.length

    @property
    def J_o(self) -> float:
        """Inertia of the undeformed link about its joint, m_i l_i^2 / 3 [kg m^2]."""
        return self.mass * self.length ** 2 / 3.0


@dataclass(frozen=True)
class ArmParams:
    """The planar two-link flexible arm: links, hubs, payload and gravity."""

    link1: LinkParams = field(default_factory=LinkParams)
    link2: LinkParams = field(default_factory=LinkParams)
    m_h1: float = 1.0
    m_h2: float = 1.0
    J_h1: float = 0.1
    J_h2: float = 0.1
    J_h2_rotor: float = 0.5
    m_p: float = 0.1
    J_p: float = 0.0005
    J_modes_1: Optional[float] = 0.13383
    g0: float = 9.81

    def __post_init__(self) -> None:
        for name in ("link1", "link2"):
            if not isinstance(getattr(self, name), LinkParams):
                raise ValueError(f"{name} must be a LinkParams")
        for name in ("m_h1", "m_h2", "J_h1", "J_h2", "m_p", "J_p"):
            _check(name, getattr(self, name), 0.0)
        _check("J_h2_rotor", self.J_h2_rotor, 0.0, 1.0)
        if self.J_modes_1 is not None:
            _check("J_modes_1", self.J_modes_1, 0.0)
        _check("g0", self.g0, 0.0)

    @property
    def links(self) -> Tuple[LinkParams, LinkParams]:
        return (self.link1, self.link2)

    @property
    def n_modes(self) -> Tuple[int, int]:
        """(m_1, m_2), modes per link."""
        return (self.link1.n_modes, self.link2.n_modes)

    @property
    def modal_tip_loads(self) -> Tuple[Tuple[float, float], Tuple[float, float]]:
        """((M_1, J_1), (M_2, J_2)): tip mass [kg] and inertia [kg m^2] of the
        clamped-mass modes of each link."""
        M1 = self.m_h2 + self.link2.mass + self.m_p
        J1 = self.J_modes_1
        if J1 is None:
            l2 = self.link2.length
            J1 = self.J_h2 + self.link2.J_o + self.J_p + self.m_p * l2 ** 2
        return ((M1, J1), (self.m_p, self.J_p))

    @property
    def D(self) -> Tuple[float, ...]:
        """Diagonal of the link damping matrix D (eqn 5) [N s/m], order delta_11..."""
        return self.link1.damping + self.link2.damping


@dataclass(frozen=True)
class ContactParams:
    """Elastically compliant plane, eqn 23: f = k_e n n^T (p - p_o) while n^T (p - p_o) > 0."""

    k_e: float = 50.0
    n: Tuple[float, float] = (1.0, 0.0)
    p_o: Tuple[float, float] = (0.55, 0.0)

    def __post_init__(self) -> None:
        _check("k_e", self.k_e, 0.0)
        n = _as_tuple("n", self.n, 2)
        p_o = _as_tuple("p_o", self.p_o, 2)
        for j, v in enumerate(n):
            _check(f"n[{j + 1}]", v, -1.0, 1.0)
        for j, v in enumerate(p_o):
            _check(f"p_o[{j + 1}]", v, None)
        if abs(math.hypot(*n) - 1.0) > 1e-9:
            raise ValueError(f"n = {n} must be a unit vector (|n| = 1 within 1e-9), "
                             f"its norm is {math.hypot(*n)!r}")
        object.__setattr__(self, "n", n)
        object.__setattr__(self, "p_o", p_o)
