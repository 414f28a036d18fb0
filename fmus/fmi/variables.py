"""FMI variable descriptions (no physics here).

Each FMU declares its interface once, as a tuple of :class:`Var` (``tables.py``).  That
table drives the slave's buffers and the native layer's checks (``slave.py``,
``fmi2native.c``), modelDescription.xml and the documentation (``build.py``), and the
orchestrator's parameter listing and validation (:func:`check_range`).
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Dict, Iterable, Optional, Tuple

__all__ = ["Var", "vector", "check_range", "range_text", "UNITS", "Fmi3Var",
           "fmi3_variables"]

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


#: FMI 3.0 type names of the table's types
FMI3_TYPES = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}

_ELEMENT = re.compile(r"^(\w+)\[(\d+)(?:,(\d+))?\]$")


@dataclass(frozen=True)
class Fmi3Var:
    """One FMI 3.0 variable made of the table's scalars ``first .. first + size - 1``:
    a scalar (``shape`` ()) or an array (``shape`` (n,) or (rows, columns), its elements
    in row-major order, FMI 3.0's flattening).  Its value reference is ``first``, the
    index of its first element in the table (FMI 3.0 value references need not be
    contiguous), so both editions share one table and one set of buffers."""
    name: str
    first: int
    shape: Tuple[int, ...]
    var: Var                      # the first element: causality, type, unit, range

    #: the elements' start values, in order
    starts: Tuple[object, ...] = ()

    @property
    def size(self) -> int:
        return math.prod(self.shape)


def fmi3_variables(table: Tuple[Var, ...]) -> Tuple[Fmi3Var, ...]:
    """The FMI 3.0 variables of ``table``: consecutive scalars ``x[1]``, ``x[2]``, ...
    (or ``x[i,j]``, row-major), which must share type, causality, unit, range and
    variability, become the array ``x`` (FMI 3.0's <Dimension>); the others stay
    scalars.  ValueError for a run that cannot be one array."""
    out, i = [], 0
    while i < len(table):
        m = _ELEMENT.match(table[i].name)
        if not m:
            out.append(Fmi3Var(table[i].name, i, (), table[i], (table[i].start,)))
            i += 1
            continue
        base, j = m.group(1), i
        idx = []
        while j < len(table):
            mj = _ELEMENT.match(table[j].name)
            if not mj or mj.group(1) != base:
                break
            v = table[j]
            key = ("type", "causality", "unit", "min", "max", "lo_open", "fmi_variability")
            if any(getattr(v, k) != getattr(table[i], k) for k in key):
                raise ValueError(f"{v.name}: the elements of {base} differ in type, "
                                 "causality, unit, range or variability (an FMI 3.0 array "
                                 "has one of each)")
            idx.append((int(mj.group(2)),) + ((int(mj.group(3)),) if mj.group(3) else ()))
            j += 1
        shape = tuple(max(k[d] for k in idx) for d in range(len(idx[0])))
        want = [(a,) for a in range(1, shape[0] + 1)] if len(shape) == 1 else \
            [(a, b) for a in range(1, shape[0] + 1) for b in range(1, shape[1] + 1)]
        if idx != want:
            raise ValueError(f"the elements of {base} are not {base}[1..] in row-major "
                             "order")
        out.append(Fmi3Var(base, i, shape, table[i], tuple(v.start for v in table[i:j])))
        i = j
    names = [v.name for v in out]
    if len(set(names)) != len(names):
        raise ValueError("an FMI 3.0 variable name occurs twice: "
                         + ", ".join(sorted({n for n in names if names.count(n) > 1})))
    return tuple(out)
