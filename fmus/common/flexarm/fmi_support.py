"""Generic FMI plumbing shared by the two pythonfmu slaves (no physics here).

Each FMU declares its interface once, as a tuple of :class:`Var`.  That table drives
the registration of the variables with pythonfmu (:func:`register`), the validation of
parameters and inputs against their ranges (:func:`check_range`), and the
post-processing of modelDescription.xml by ``build_fmus.py`` (units, min/max,
descriptions that pythonfmu 0.7 cannot write).

pythonfmu maps a Python exception to fmi2Fatal (with the exception's text in the log)
and ``do_step`` returning False to fmi2Discard; there is no way to return fmi2Error
from Python.  The slaves therefore raise ``ValueError`` naming the variable and its
range for bad parameters (at exitInitializationMode), and log an error and return
False from ``do_step`` for bad inputs or a diverging simulation.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Dict, Iterable, Optional, Tuple

__all__ = ["Var", "vector", "register", "get_reals", "parameters_of", "check_range", "UNITS"]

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


def check_range(var: Var, value) -> Optional[str]:
    """None if ``value`` is valid for ``var``, else a message naming it and its range."""
    lo = "-inf" if var.min is None else repr(var.min)
    hi = "inf" if var.max is None else repr(var.max)
    rng = ("(" if var.lo_open or var.min is None else "[") + lo + ", " + hi + \
          ("]" if var.max is not None else ")")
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
    return f"{var.name} = {value!r} is outside the valid range {rng}" if bad else None


def register(slave, table: Tuple[Var, ...], values: Dict[str, object]):
    """Register every variable of ``table`` with the pythonfmu slave; each variable's
    value lives in ``values[name]`` (the slave's single store).

    Returns (names, reals): the variable names indexed by value reference and the set of
    value references of Real variables, for a fast ``get_real`` (:func:`get_reals`).
    """
    from pythonfmu import Boolean, Integer, Real
    from pythonfmu.enums import Fmi2Causality, Fmi2Initial, Fmi2Variability

    kinds = {"Real": (Real, float), "Integer": (Integer, int), "Boolean": (Boolean, bool)}
    for v in table:
        cls, conv = kinds[v.type]
        values.setdefault(v.name, conv(v.start))
        initial = None
        if v.causality == "output":
            initial = Fmi2Initial.exact
        elif v.causality == "calculatedParameter":
            initial = Fmi2Initial.approx

        def getter(name=v.name):
            return values[name]

        def setter(x, name=v.name, conv=conv):
            values[name] = conv(x)

        writable = v.causality in ("parameter", "input")
        slave.register_variable(cls(
            v.name, causality=getattr(Fmi2Causality, v.causality),
            variability=getattr(Fmi2Variability, v.fmi_variability),
            initial=initial, description=v.description,
            getter=getter, setter=setter if writable else None), nested=False)
    names = [var.name for var in slave.vars.values()]
    reals = {vr for vr, var in slave.vars.items() if isinstance(var, Real)}
    return names, reals


def parameters_of(table: Tuple[Var, ...], values: Dict[str, object]) -> Dict[str, object]:
    """Snapshot of the parameter values of ``table`` (to see whether they changed)."""
    return {v.name: values[v.name] for v in table if v.causality == "parameter"}


def get_reals(values: Dict[str, object], names, vrs) -> list:
    """Values of Real variables by value reference (the store holds floats)."""
    return [values[names[vr]] for vr in vrs]
