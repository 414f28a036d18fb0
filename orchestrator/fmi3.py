"""The master's FMI 3.0 instance: the same interface as :class:`~orchestrator.master.
FmuInstance` (FMI 2.0) over fmpy's ``FMU3Slave``, so that the master loop drives either
edition the same way (the instance is chosen once, by the FMU's fmiVersion, in
:func:`orchestrator.master.open_fmu`).

The master works in the scalar names of the variable tables (``theta[1]``, ``K1[1,2]``):
here each element of an FMI 3.0 array is a scalar view onto (array value reference,
row-major index).  A :class:`~orchestrator.master.RealBlock` reads or writes whole arrays
in one fmi3GetFloat64/fmi3SetFloat64 call (nValues = their total), so its names must be
whole arrays in element order (the outputs, the inputs and f_ext are).  Setting one
element of a parameter array sets the whole array (the others keep the values last set,
or their start values): FMI 3.0 sets arrays whole.  The instance is made with
eventModeUsed = false: the controller samples inside fmi3DoStep, as in FMI 2.0.
"""
from __future__ import annotations

import ctypes
from dataclasses import dataclass
from typing import Callable, Dict, List, Sequence, Tuple

from fmpy import extract, read_model_description
from fmpy.fmi3 import FMU3Slave, fmi3Boolean, fmi3Float64, fmi3ValueReference

from .instance import Instance
from .values import SimulationError, settable_value

__all__ = ["FmuInstance3", "ScalarView"]

_STATUS = ["OK", "WARNING", "DISCARD", "ERROR", "FATAL"]
#: FMI 3.0 type -> the FMI 2.0 name the master and parse_value use
_TYPES = {"Float64": "Real", "Int32": "Integer", "Boolean": "Boolean"}


@dataclass(frozen=True)
class ScalarView:
    """One element of an FMI 3.0 variable, under its FMI 2.0 name: ``valueReference``
    is the array's, ``index`` the element's row-major position, ``size`` the array's
    element count (1 for a scalar)."""
    name: str
    type: str
    causality: str
    variability: str
    unit: str
    start: object
    valueReference: int
    index: int
    size: int


def _elements(v) -> List[Tuple[str, int]]:
    """(scalar name, row-major index) of the elements of FMI 3.0 variable ``v``."""
    shape = [int(d.start) for d in (v.dimensions or [])]
    if not shape:
        return [(v.name, 0)]
    if len(shape) == 1:
        return [(f"{v.name}[{i}]", i - 1) for i in range(1, shape[0] + 1)]
    return [(f"{v.name}[{i},{j}]", (i - 1) * shape[1] + (j - 1))
            for i in range(1, shape[0] + 1) for j in range(1, shape[1] + 1)]


def _starts(v, n: int) -> list:
    """The start values of ``v``'s n elements (fmpy keeps an array's as text)."""
    s = v.start
    if s is None:
        return [0] * n
    items = s.split() if isinstance(s, str) else [s]
    conv = {"Float64": float, "Int32": int,
            "Boolean": lambda x: x in (True, "true", "1", 1)}[v.type]
    vals = [conv(x) for x in items]
    return vals if len(vals) == n else vals * n


class FmuInstance3(Instance):
    """One instantiated FMI 3.0 FMU: its FMU3Slave, scalar views and captured log
    (:class:`~orchestrator.master.FmuInstance`'s interface; ``free`` is
    :class:`~orchestrator.instance.Instance`'s)."""

    edition = 3

    def __init__(self, path: str, instance_name: str, log: List[str], md=None):
        self.name = instance_name
        self.md = read_model_description(path) if md is None else md
        self.unzip_dir = extract(path)
        self.vars: Dict[str, ScalarView] = {}
        self._array: Dict[int, list] = {}         # value reference -> the values set
        for v in self.md.modelVariables:
            if v.type not in _TYPES:
                continue                           # the Clock
            els = _elements(v)
            self._array[v.valueReference] = _starts(v, len(els))
            for name, k in els:
                self.vars[name] = ScalarView(name, _TYPES[v.type], v.causality,
                                             v.variability, getattr(v, "unit", None) or "1",
                                             self._array[v.valueReference][k],
                                             v.valueReference, k, len(els))
        self.vr = {n: v.valueReference for n, v in self.vars.items()}
        self.slave = FMU3Slave(guid=self.md.guid, unzipDirectory=self.unzip_dir,
                               modelIdentifier=self.md.coSimulation.modelIdentifier,
                               instanceName=instance_name)

        def _log(env, status, category, message):
            log.append(f"{instance_name} [{_STATUS[status]}] "
                       f"{message.decode(errors='replace')}")

        self.slave.instantiate(loggingOn=True, logMessage=_log)   # eventModeUsed = false
        self.alive = True

    def names(self, causality: str) -> List[str]:
        return [n for n, v in self.vars.items() if v.causality == causality]

    def _arrays_of(self, names: Sequence[str]) -> List[int]:
        """The value references of the arrays that ``names`` make up, whole and in
        element order (a RealBlock's one call)."""
        out, k = [], 0
        names = list(names)
        while k < len(names):
            v = self.vars[names[k]]
            run = [self.vars[n] for n in names[k:k + v.size]]
            if v.index != 0 or len(run) != v.size or any(
                    r.valueReference != v.valueReference or r.index != i
                    for i, r in enumerate(run)):
                raise SimulationError(f"{self.name}: {names[k]} is not the start of a "
                                      "whole FMI 3.0 array in order")
            out.append(v.valueReference)
            k += v.size
        return out

    def set(self, values: Dict[str, object]) -> None:
        """Set parameters by scalar name, each array whole with the setter of its type."""
        touched: Dict[int, tuple] = {}        # vr -> (type, the new values)
        for name, value in values.items():
            v, x = settable_value(self, name, value)
            # staged on a copy: the array's values change only once the FMU has them
            if v.valueReference not in touched:
                touched[v.valueReference] = (v.type, list(self._array[v.valueReference]))
            touched[v.valueReference][1][v.index] = x
        for vr, (typ, vals) in touched.items():
            setter = {"Real": self.slave.setFloat64, "Integer": self.slave.setInt32,
                      "Boolean": self.slave.setBoolean}[typ]
            setter([vr], vals)
            self._array[vr] = vals

    def get(self, names: Sequence[str]) -> Dict[str, object]:
        """Values by scalar name (each array read whole)."""
        out = {}
        for name in names:
            v = self.vars[name]
            getter = {"Real": self.slave.getFloat64, "Integer": self.slave.getInt32,
                      "Boolean": self.slave.getBoolean}[v.type]
            out[name] = getter([v.valueReference], nValues=v.size)[v.index]
        return out

    def real_io(self, names: Sequence[str]) -> Tuple[Callable, Callable]:
        """(get, put): fmi3GetFloat64 / fmi3SetFloat64 of the arrays ``names`` make up,
        from / into the doubles at an address (a ctypes.c_void_p), straight into the
        binary without argument conversion; each returns the status."""
        vrs = self._arrays_of(names)
        vp = ctypes.c_void_p
        # made once, kept alive by the closures
        args = (vp(self.slave.component), (fmi3ValueReference * len(vrs))(*vrs),
                ctypes.c_size_t(len(vrs)))
        n = ctypes.c_size_t(len(names))
        get, put = (ctypes.CFUNCTYPE(ctypes.c_int)(
            ctypes.cast(getattr(self.slave.dll, f), vp).value)
            for f in ("fmi3GetFloat64", "fmi3SetFloat64"))
        return (lambda p: get(*args, p, n)), (lambda p: put(*args, p, n))

    def step_function(self) -> Callable:
        """doStep(t, h, noSetFMUStatePriorToCurrentPoint) -> status, straight into the
        binary: t and h as ctypes.c_double, the flag an int (fmi3DoStep's out-arguments
        made once)."""
        vp = ctypes.c_void_p
        f = ctypes.CFUNCTYPE(ctypes.c_int)(ctypes.cast(self.slave.dll.fmi3DoStep, vp).value)
        comp = vp(self.slave.component)
        out = (fmi3Boolean(), fmi3Boolean(), fmi3Boolean(), fmi3Float64())
        r0, r1, r2, r3 = (vp(ctypes.addressof(x)) for x in out)

        def step(t, h, no_set=1):
            return f(comp, t, h, no_set, r0, r1, r2, r3)   # the flag: a C int 0 or 1
        step.out = out                   # eventHandlingNeeded, ..., lastSuccessfulTime
        return step

    def initialize(self, start: float = 0.0) -> None:
        """fmi3EnterInitializationMode (with the start time) and exit."""
        self.slave.enterInitializationMode(startTime=start)
        self.slave.exitInitializationMode()

    def reset(self) -> None:
        """fmi3Reset (the parameters return to their start values)."""
        self.slave.reset()
        for v in self.md.modelVariables:
            if v.valueReference in self._array:
                self._array[v.valueReference] = _starts(v, len(self._array[v.valueReference]))

