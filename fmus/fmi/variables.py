"""FMI variable descriptions (no physics here).

Each FMU declares its interface once, as a tuple of :class:`Var` (``tables.py``).  That
table drives the slave's buffers and the native layer's checks (``slave.py``,
``fmi2native.c``), modelDescription.xml and the documentation (``build.py``), and the
orchestrator's parameter listing and validation (:func:`check_range`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Dict, Iterable, Optional, Tuple

__all__ = ["Var", "vector", "check_range", "range_text", "UNITS"]

#: Unit definitions used by the FMUs: name -> SI base-unit exponents
#: (kg, m, s, A, K, mol, cd, rad).
UNITS: Dict[str, Dict[str, int]] = {
    "m": {"m": 1}, "m/s": {"m": 1, "s": -1}, "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1}, "N": {"kg": 1, "m": 1, "s": -2},
    "N.m": {"kg": 1, "m": 2, "s": -2}, "J": {"kg": 1, "m": 2, "s": -2},
    "kg": {"kg": 1}, "kg/m": {"kg": 1, "m": -1}, "kg.m2": {"kg": 1, "m": 2},
    "N.m2": {"kg": 1, "m": 3, "s": -2}, "N/m": {"kg": 1, "s": -2},
    "N.s/m": {"kg": 1, "s": -1}, "m/s2": {"m": 1, "s": -2}, "s": {"s": 1},
    "Hz": {"s": -1}, "1": {},
    "N.m.s/rad": {"kg": 1, "m": 2, "s": -1, "rad": -1}, "1/s": {"s": -1},
    "1/s2": {"s": -2}, "N.s2/m": {"kg": 1}, "N.s": {"kg": 1, "m": 1, "s": -1},
}


@dataclass(frozen=True)
class Var:
    """One scalar FMI variable.

    type: 'Real', 'Integer' or 'Boolean'; causality: 'parameter', 'calculatedParameter',
    'input', 'output'; variability: 'fixed', 'tunable', 'discrete', 'continuous'.
    ``min``/``max`` are physical bounds (written to the XML, checked for parameters and
    inputs); ``lo_open`` makes the lower bound strict.
    """
    name: str
    causality: str
    start: object
    description: str
    unit: Optional[str] = None
    type: str = "Real"
    variability: Optional[str] = None
    min: Optional[float] = None
    max: Optional[float] = None
    lo_open: bool = False

    @property
    def fmi_variability(self) -> str:
        if self.variability is not None:
            return self.variability
        if self.causality in ("parameter", "calculatedParameter"):
            return "fixed"
        return "continuous" if self.type == "Real" else "discrete"


def vector(name: str, starts: Iterable, causality: str, description: str, **kw) -> Tuple[Var, ...]:
    """Variables name[1], name[2], ... (FMI 2 structured naming).  ``description`` may
    contain ``{i}`` for the 1-based index."""
    return tuple(Var(f"{name}[{i}]", causality, s, description.format(i=i), **kw)
                 for i, s in enumerate(starts, 1))


def range_text(var: Var) -> str:
    """The valid range of ``var`` as text, e.g. '[0.0, inf)' or '(0.0, 0.1]'."""
    if var.type == "Boolean":
        return "{false, true}"
    lo = "-inf" if var.min is None else repr(var.min)
    hi = "inf" if var.max is None else repr(var.max)
    return (("(" if var.lo_open or var.min is None else "[") + lo + ", " + hi
            + ("]" if var.max is not None else ")"))


def check_range(var: Var, value) -> Optional[str]:
    """None if ``value`` is valid for ``var``, else a message naming it and its range."""
    if var.type == "Real":
        v = float(value)
        bad = not math.isfinite(v)
    else:
        v = value
        bad = False
    if var.min is not None:
        bad = bad or (v <= var.min if var.lo_open else v < var.min)
    if var.max is not None:
        bad = bad or v > var.max
    return f"{var.name} = {value!r} is outside the valid range {range_text(var)}" \
        if bad else None
