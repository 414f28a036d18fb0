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
raise ``ValueError`` naming the field and its valid range.  Each bounded field carries
its range and unit (:func:`bounded`); the validation here and the FMI variable tables
(flexarm_fmi.tables) both read them (:func:`field_range`), so a range is stated once.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import NamedTuple, Optional, Tuple

__all__ = ["LinkParams", "ArmParams", "ContactParams", "bounded", "check_fields",
           "field_range", "FieldRange"]


class FieldRange(NamedTuple):
    """Valid range of a dataclass field: lo, hi (None: unbounded), lo_open (strict lower
    bound), unit (SI, FMI notation), default."""
    lo: Optional[float]
    hi: Optional[float]
    lo_open: bool
    unit: str
    default: object


def bounded(default, lo: Optional[float] = None, hi: Optional[float] = None, *,
            lo_open: bool = False, unit: str = "1"):
    """A dataclass field with a valid range [lo, hi] ((lo, hi] with lo_open) and a unit;
    a tuple value is checked element by element."""
    return field(default=default, metadata={"range": (lo, hi, lo_open), "unit": unit})


def field_range(cls, name: str) -> FieldRange:
    """The range, unit and default of field ``name`` of dataclass ``cls``."""
    f = next(f for f in fields(cls) if f.name == name)
    lo, hi, lo_open = f.metadata["range"]
    return FieldRange(lo, hi, lo_open, f.metadata["unit"], f.default)


def check_fields(obj) -> None:
    """ValueError naming the first field of ``obj`` outside its range (None passes for
    an Optional field)."""
    for f in fields(obj):
        if "range" not in f.metadata:
            continue
        lo, hi, lo_open = f.metadata["range"]
        v = getattr(obj, f.name)
        if v is None and "Optional" in str(f.type):
            continue
        if isinstance(v, tuple):
            for j, vj in enumerate(v):
                _check(f"{f.name}[{j + 1}]", vj, lo, hi, lo_open=lo_open)
        else:
            _check(f.name, v, lo, hi, lo_open=lo_open)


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

    length: float = bounded(0.5, 0.0, lo_open=True, unit="m")
    rho: float = bounded(1.0, 0.0, lo_open=True, unit="kg/m")
    EI: float = bounded(10.0, 0.0, lo_open=True, unit="N.m2")
    n_modes: int = bounded(2, 1, 6)
    damping: Tuple[float, ...] | float = bounded(0.0, 0.0, unit="N.s/m")

    def __post_init__(self) -> None:
        if not isinstance(self.n_modes, int) or isinstance(self.n_modes, bool):
            raise ValueError(f"n_modes = {self.n_modes!r} must be an integer in [1, 6]")
        object.__setattr__(self, "damping",
                           _as_tuple("damping", self.damping, self.n_modes)
                           if 1 <= self.n_modes <= 6 else ())
        check_fields(self)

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
    m_h1: float = bounded(1.0, 0.0, unit="kg")
    m_h2: float = bounded(1.0, 0.0, unit="kg")
    J_h1: float = bounded(0.1, 0.0, unit="kg.m2")
    J_h2: float = bounded(0.1, 0.0, unit="kg.m2")
    J_h2_rotor: float = bounded(0.5, 0.0, 1.0)
    m_p: float = bounded(0.1, 0.0, unit="kg")
    J_p: float = bounded(0.0005, 0.0, unit="kg.m2")
    J_modes_1: Optional[float] = bounded(0.13383, 0.0, unit="kg.m2")
    g0: float = bounded(9.81, 0.0, unit="m/s2")

    def __post_init__(self) -> None:
        for name in ("link1", "link2"):
            if not isinstance(getattr(self, name), LinkParams):
                raise ValueError(f"{name} must be a LinkParams")
        check_fields(self)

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

    k_e: float = bounded(50.0, 0.0, unit="N/m")
    n: Tuple[float, float] = bounded((1.0, 0.0), -1.0, 1.0)
    p_o: Tuple[float, float] = bounded((0.55, 0.0), unit="m")

    def __post_init__(self) -> None:
        n = _as_tuple("n", self.n, 2)
        p_o = _as_tuple("p_o", self.p_o, 2)
        object.__setattr__(self, "n", n)
        object.__setattr__(self, "p_o", p_o)
        check_fields(self)
        if abs(math.hypot(*n) - 1.0) > 1e-9:
            raise ValueError(f"n = {n} must be a unit vector (|n| = 1 within 1e-9), "
                             f"its norm is {math.hypot(*n)!r}")
