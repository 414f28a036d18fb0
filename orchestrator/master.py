"""An fmpy master for the flexarm closed loop, in the shape of fmpy.simulation: the
wiring (:class:`Connection`, outputs to inputs by name), a :class:`Recorder` and the
loop (:meth:`CoSimulation.run`).

At every controller sample t_k = k T_s (controller first):

1. copy the plant outputs at t_k to the controller inputs (name to name),
2. step the controller over [t_k, t_k + T_s): it samples its inputs at t_k,
3. copy its output tau to the plant input, held over the sample,
4. step the plant T_s / h_plant times with h_plant (before each step a :class:`Source`
   sets the plant's f_ext, the external tip force of a disturbance, when it changes),
5. record the outputs every output interval (default T_s; any multiple of h_plant).

Times are counted in integer plant steps (t = i h_plant), never accumulated.  Either
FMI edition: :func:`open_fmu` chooses the instance once, by the FMU's fmiVersion
(:class:`FmuInstance` for FMI 2.0, :class:`orchestrator.fmi3.FmuInstance3` for FMI 3.0,
with the same interface), and the loop is the same.  Both
FMUs are instantiated with logging on; their log reaches :attr:`CoSimulation.log`.  A
failing FMU call ends the run with one readable message; what was recorded stays.
"""
from __future__ import annotations

import ctypes
import time
from ctypes import byref
from dataclasses import dataclass, field
from functools import partial
from typing import Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2ValueReference)

from flexarm.closedloop import TipForce, tip_force_schedule
from flexarm.plant import substeps

from .instance import Instance
from .values import SimulationError, parse_value, settable_value

__all__ = ["FmuInstance", "open_fmu", "CoSimulation", "CoSimResult", "connections",
           "wired_outputs", "Connection", "Source", "RealBlock", "Recorder",
           "checked", "SimulationError", "parse_value"]

_STATUS = ["OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING"]


def open_fmu(path: str, instance_name: str, log: List[str]):
    """The instance of the FMU at ``path`` for its edition (FMI 2.0 or 3.0)."""
    md = read_model_description(path)            # read once, kept by the instance
    if md.fmiVersion.startswith("3"):
        from .fmi3 import FmuInstance3
        return FmuInstance3(path, instance_name, log, md)
    return FmuInstance(path, instance_name, log, md)


class FmuInstance(Instance):
    """One instantiated FMU: its FMU2Slave, value references and captured log."""

    edition = 2

    def __init__(self, path: str, instance_name: str, log: List[str], md=None):
        from fmpy import calloc, free
        from fmpy.logging import addLoggerProxy

        self.name = instance_name
        self.md = read_model_description(path) if md is None else md
        self.unzip_dir = extract(path)
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.vr = {n: v.valueReference for n, v in self.vars.items()}
        self.slave = FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzip_dir,
                               modelIdentifier=self.md.coSimulation.modelIdentifier,
                               instanceName=instance_name)

        def _log(env, inst, status, category, message):
            log.append(f"{inst.decode()} [{_STATUS[status]}] {message.decode(errors='replace')}")

        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(_log)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        addLoggerProxy(byref(cb))
        self._callbacks = cb                     # keep alive while the FMU lives
        self.slave.instantiate(callbacks=cb, loggingOn=True)
        self.alive = True

    def names(self, causality: str) -> List[str]:
        return [v.name for v in self.md.modelVariables if v.causality == causality]

    def set(self, values: Dict[str, object]) -> None:
        """Set parameters by name, each with the setter of its type."""
        for name, value in values.items():
            v, x = settable_value(self, name, value)
            setter = {"Real": self.slave.setReal, "Integer": self.slave.setInteger,
                      "Boolean": self.slave.setBoolean}[v.type]
            setter([v.valueReference], [x])

    def get(self, names: Sequence[str]) -> Dict[str, object]:
        """Values by name, each with the getter of its type (e.g. the parameters an FMU
        published at initialization)."""
        out = {}
        for name in names:
            v = self.vars[name]
            getter = {"Real": self.slave.getReal, "Integer": self.slave.getInteger,
                      "Boolean": self.slave.getBoolean}[v.type]
            out[name] = getter([v.valueReference])[0]
        return out

    def real_io(self, names: Sequence[str]):
        """(get, put): fmi2GetReal / fmi2SetReal of ``names`` from / into the doubles at
        an address (a ctypes.c_void_p), straight into the binary without argument
        conversion (:func:`_unconverted`); each returns the status."""
        args = (ctypes.c_void_p(self.slave.component), _vr_array([self.vr[x] for x in names]),
                ctypes.c_size_t(len(names)))         # made once; the calls keep them alive
        dll = self.slave.dll
        return (partial(_unconverted(dll, "fmi2GetReal"), *args),
                partial(_unconverted(dll, "fmi2SetReal"), *args))

    def step_function(self):
        """doStep(t, h, noSetFMUStatePriorToCurrentPoint) -> status, straight into the
        binary: t and h as ctypes.c_double, the flag an int."""
        return partial(_unconverted(self.slave.dll, "fmi2DoStep"),
                       ctypes.c_void_p(self.slave.component))

    def initialize(self, start: float = 0.0) -> None:
        """setupExperiment, enter and exit Initialization Mode."""
        self.slave.setupExperiment(None, start)
        self.slave.enterInitializationMode()
        self.slave.exitInitializationMode()

    def reset(self) -> None:
        self.slave.reset()


def _vr_array(vrs):
    return (fmi2ValueReference * len(vrs))(*vrs)


def _unconverted(dll, name: str):
    """Function ``name`` of the binary ``dll`` (loaded by fmpy) called without argument
    conversion: each argument must be a ctypes object of the C type (a Python int passes
    as a C int); returns the int status.  fmpy's prototypes convert and check every
    argument on every call, which costs more than the plant's step."""
    return ctypes.CFUNCTYPE(ctypes.c_int)(ctypes.cast(getattr(dll, name), ctypes.c_void_p).value)


class RealBlock:
    """Real variables ``names`` of one instance read or written in one FMI call from or
    into memory at a given address: ``get(p)`` (fmi2GetReal, fmi3GetFloat64) and
    ``put(p)`` (fmi2SetReal, fmi3SetFloat64) take ``p``, a ctypes.c_void_p to len(names)
    doubles (e.g. a row of the record, :meth:`Recorder.row`), and return the binary's
    status (the loop checks them; the instance's ``real_io`` makes them); ``read`` and
    ``write`` do the same and raise FMICallException above Warning, as fmpy's wrappers
    do."""

    def __init__(self, fmu: FmuInstance, names: Sequence[str]):
        self.fmu, self.names = fmu, list(names)
        self.get, self.put = fmu.real_io(self.names)

    def read(self, p: ctypes.c_void_p) -> None:
        checked("GetReal", self.get(p))

    def write(self, p: ctypes.c_void_p) -> None:
        checked("SetReal", self.put(p))


def checked(function: str, status: int) -> None:
    """Raise FMICallException (fmpy's) for a status above Warning."""
    if status > 1:
        raise FMICallException(function=function, status=status)


def connections(source: FmuInstance, target: FmuInstance) -> List[Tuple[str, str]]:
    """(output of source, input of target) pairs with the same name."""
    outs = set(source.names("output"))
    return [(n, n) for n in target.names("input") if n in outs]


def wired_outputs(source: FmuInstance, target: FmuInstance) -> List[str]:
    """The outputs of ``source`` in the order the loop reads them: those connected to
    ``target`` first, in the order of its inputs (so that a read's first values are the
    target's inputs, set without a copy: :class:`Connection`), then the others."""
    first = [a for a, _ in connections(source, target)]
    return first + [x for x in source.names("output") if x not in first]


class Connection:
    """The wiring from the outputs of one instance to the inputs of another with the
    same names: ``pairs`` are (output, input) names; ``put(address)`` sets the inputs
    from the values the source's outputs (a :class:`RealBlock` of
    :func:`wired_outputs`) were read into at ``address`` (returns the status)."""

    def __init__(self, outputs: RealBlock, target: FmuInstance):
        self.pairs = connections(outputs.fmu, target)
        if [a for a, _ in self.pairs] != outputs.names[:len(self.pairs)]:
            raise ValueError("the outputs must be read in wired_outputs order")
        self.inputs = RealBlock(target, [b for _, b in self.pairs])
        self.put = self.inputs.put


class Source:
    """A :class:`Connection` from a source function instead of another instance's
    outputs: ``transfer(i)`` sets the inputs ``names`` of ``target`` to ``values[i]``
    (row i of an (n, len(names)) array, e.g. by plant step), in one fmi2SetReal, only
    when they differ from the values last set."""

    def __init__(self, values: np.ndarray, target: FmuInstance, names: Sequence[str]):
        self.inputs = RealBlock(target, names)
        self._values = np.ascontiguousarray(values, dtype=float)
        self._last = None

    def transfer(self, i: int) -> None:
        v = self._values[i]
        if self._last is None or not np.array_equal(v, self._last):
            self.inputs.write(ctypes.c_void_p(v.ctypes.data))
            self._last = v


class Recorder:
    """The outputs of the plant and the controller (two :class:`RealBlock`) on the grid
    t_r = r every h, r = 0 .. n_steps // every (fmpy.simulation's Recorder on the
    plant's fixed step), read straight into the record: :meth:`row` is where plant step
    i (or, ``controller=True``, the sample at plant step i) reads into, as a
    ctypes.c_void_p: row i // every on the grid, else a scratch row; :meth:`hold`
    copies the controller outputs of row ``r_from`` to row r (a row's controller
    outputs are those computed at t_r, or held over it).  Rows never reached stay NaN."""

    def __init__(self, plant: RealBlock, controller: RealBlock, n_steps: int, every: int,
                 h: float):
        self._p, self._c = plant, controller
        self.every, self.h = every, h
        n_rows = n_steps // every + 1
        self.P = np.full((n_rows + 1, len(plant.names)), np.nan)    # + a scratch row
        self.C = np.full((n_rows + 1, len(controller.names)), np.nan)
        self.scratch = n_rows
        self._base = {False: (self.P.ctypes.data, self.P.strides[0]),
                      True: (self.C.ctypes.data, self.C.strides[0])}

    def index(self, i: int) -> int:
        """The row of plant step i: i // every on the grid, else the scratch row."""
        return self.scratch if i % self.every else i // self.every

    def row(self, i: int, controller: bool = False) -> ctypes.c_void_p:
        base, stride = self._base[controller]
        return ctypes.c_void_p(base + self.index(i) * stride)

    def hold(self, r: int, r_from: int) -> None:
        self.C[r] = self.C[r_from]

    def result(self, last: int):
        """(time (N,) [s], columns {'plant.x' / 'controller.x': (N,)}, units) of the
        rows up to plant step ``last``."""
        cut = slice(0, last // self.every + 1)
        cols = {f"plant.{n}": self.P[cut, j] for j, n in enumerate(self._p.names)}
        cols.update({f"controller.{n}": self.C[cut, j]
                     for j, n in enumerate(self._c.names)})
        units = {f"{prefix}.{n}": block.fmu.vars[n].unit or "1"
                 for prefix, block in (("plant", self._p), ("controller", self._c))
                 for n in block.names}
        return np.arange(cut.stop) * (self.every * self.h), cols, units


@dataclass
class CoSimResult:
    """Recorded outputs at t = i h_plant: ``columns`` maps 'plant.x' / 'controller.x'
    to arrays, ``units`` each column to its unit; ``error`` is None or the message that
    ended the run, ``failed_at`` the start [s] of the step that failed, ``diverged``
    whether it failed because the simulation left the model's validity (fmi2Discard),
    ``interrupted`` whether the progress callback asked it to stop."""
    time: np.ndarray
    columns: Dict[str, np.ndarray]
    error: Optional[str]
    wall_time: float
    log: List[str] = field(default_factory=list)
    units: Dict[str, str] = field(default_factory=dict)
    failed_at: Optional[float] = None
    diverged: bool = False
    interrupted: bool = False
    #: the disturbances applied (:class:`flexarm.closedloop.TipForce`), if any
    disturbance: Tuple[TipForce, ...] = ()

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def vector(self, name: str, n: int) -> np.ndarray:
        """(N, n) array of name[1..n]."""
        return np.column_stack([self.columns[f"{name}[{i}]"] for i in range(1, n + 1)])


class CoSimulation:
    """Plant and controller FMUs stepped controller first; see the module docstring.

    Parameters
    ----------
    plant_fmu, controller_fmu : paths of FlexArmPlant.fmu and CompositeController.fmu
    plant_params, controller_params : parameter values by FMI name
    h_plant : plant communication step [s]; must divide the controller's T_s
    """

    def __init__(self, plant_fmu: str, controller_fmu: str,
                 plant_params: Optional[Dict[str, object]] = None,
                 controller_params: Optional[Dict[str, object]] = None,
                 h_plant: float = 1e-3):
        self.log: List[str] = []
        self.h_plant = float(h_plant)
        self.plant = self.controller = None
        try:
            self.plant = open_fmu(plant_fmu, "plant", self.log)
            self.controller = open_fmu(controller_fmu, "controller", self.log)
            self._initialize(plant_params, controller_params)
        except BaseException:
            self.free()
            raise

    def _initialize(self, plant_params, controller_params) -> None:
        """Set the parameters, then setupExperiment / enter / exit initialization."""
        try:
            self.plant.set(plant_params or {})
            self.controller.set(controller_params or {})
            # getReal is not allowed before initialization: the value set, else the start
            T_s = float((controller_params or {}).get("T_s", self.controller.vars["T_s"].start))
            self.n_sub = substeps(T_s, self.h_plant)
            if abs(self.n_sub * self.h_plant - T_s) > 1e-9 * T_s:
                raise SimulationError(f"h_plant = {self.h_plant} s must divide the "
                                      f"controller's T_s = {T_s} s")
            for fmu in (self.plant, self.controller):
                fmu.initialize(0.0)
        except FMICallException as exc:
            raise SimulationError(self._message(exc)) from None

    def reset(self, plant_params: Optional[Dict[str, object]] = None,
              controller_params: Optional[Dict[str, object]] = None) -> None:
        """fmi2Reset both FMUs and initialize them again with new parameters (one pair
        of instances serves many runs, e.g. in a sweep)."""
        self.log.clear()
        for fmu in (self.plant, self.controller):
            fmu.reset()
        self._initialize(plant_params, controller_params)

    def _message(self, exc: Exception, who: Optional[str] = None) -> str:
        """The FMU's own last error message (or the exception's text), prefixed with the
        instance name."""
        for m in reversed(self.log):
            name, _, rest = m.partition(" [")
            level, _, text = rest.partition("] ")
            if level in ("ERROR", "FATAL", "DISCARD") and (who is None or name == who):
                return f"{name}: {text}"
        return f"{who}: {exc}" if who else str(exc)

    def run(self, t_end: float, output_interval: Optional[float] = None,
            progress: Optional[Callable[[float], None]] = None,
            disturbance: Sequence[TipForce] = ()) -> CoSimResult:
        """Simulate [0, t_end]; record every ``output_interval`` s (a multiple of
        h_plant; default the controller's T_s).  ``progress(fraction done)`` is called
        after every controller sample; a true return value stops the run there (the
        result is ``interrupted``, its record up to that sample).  ``disturbance``:
        external tip forces (:class:`~flexarm.closedloop.TipForce`, times multiples of
        h_plant) on the plant's input f_ext, by
        :func:`~flexarm.closedloop.tip_force_schedule` (the in-process loop's rule),
        recorded as the columns plant.f_ext[1..2] (the force held over the plant step
        from each row's time)."""
        h, n_sub = self.h_plant, self.n_sub
        oi = n_sub * h if output_interval is None else float(output_interval)
        every = substeps(oi, h)
        if abs(every * h - oi) > 1e-9 * oi:
            raise SimulationError(f"output interval {oi} s must be a multiple of the plant "
                                  f"step {h} s")
        n_samples = int(round(t_end / (n_sub * h)))
        disturbance = tuple(disturbance)
        try:
            F = tip_force_schedule(disturbance, h, n_samples * n_sub + 1) if disturbance \
                else None
        except ValueError as exc:
            raise SimulationError(f"disturbance {exc}") from None
        # the wiring: both instances' outputs, read in one call each straight into the
        # record, the connected ones first, so each sets the other's inputs from there
        p_out = RealBlock(self.plant, wired_outputs(self.plant, self.controller))
        c_out = RealBlock(self.controller, wired_outputs(self.controller, self.plant))
        to_controller, to_plant = Connection(p_out, self.controller), Connection(c_out,
                                                                                 self.plant)
        rec = Recorder(p_out, c_out, n_samples * n_sub, every, h)
        row = rec.row
        f_ext = None if F is None else Source(F, self.plant, ["f_ext[1]", "f_ext[2]"])
        p_step, c_step = self.plant.step_function(), self.controller.step_function()
        get_p, get_c, put_c, put_p = p_out.get, c_out.get, to_controller.put, to_plant.put

        error, diverged, last, failing, t = None, False, 0, "plant", 0.0
        interrupted, i_c = False, None                # i_c: the last sample's plant step
        within = every < n_sub                        # rows inside a sample
        # the times and step sizes of the doStep calls, as C doubles set in place
        t_c, T_s, t_p, h_p = (ctypes.c_double(), ctypes.c_double(n_sub * h),
                              ctypes.c_double(), ctypes.c_double(h))
        wall = time.perf_counter()
        try:                                          # (s := call()) > 1: it failed
            y_p = row(0)                              # where the plant at t_k is read
            if (s := get_p(y_p)) > 1: checked("GetReal", s)     # the plant at t_0
            for k in range(n_samples):
                i0 = k * n_sub                        # t_k = i0 h (integer counting)
                failing, t = "controller", i0 * h
                if (s := put_c(y_p)) > 1: checked("SetReal", s)  # 1. plant at t_k
                t_c.value = t
                if (s := c_step(t_c, T_s, 1)) > 1: checked("DoStep", s)  # 2. sample
                y_c = row(i0, True)
                if (s := get_c(y_c)) > 1: checked("GetReal", s)
                i_c, failing = i0, "plant"
                if (s := put_p(y_c)) > 1: checked("SetReal", s)  # 3. tau, held
                for i in range(i0, i0 + n_sub):       # 4. the plant in steps of h
                    if f_ext is not None:
                        t = i * h
                        f_ext.transfer(i)             # the force held over this step
                    t_p.value = i * h
                    if (s := p_step(t_p, h_p, 1)) > 1:
                        t = i * h
                        checked("DoStep", s)
                    if within and (i + 1) % every == 0 and i + 1 < i0 + n_sub:
                        if (s := get_p(row(i + 1))) > 1: checked("GetReal", s)
                        rec.hold((i + 1) // every, rec.index(i0))  # 5. record, tau held
                y_p = row(i0 + n_sub)
                if (s := get_p(y_p)) > 1: checked("GetReal", s)  # t_k+1 (and 5.)
                last = i0 + n_sub
                if progress is not None and progress((k + 1) / n_samples):
                    t = last * h                      # asked to stop (e.g. Ctrl-C)
                    error, interrupted = f"interrupted at t = {t:.6g} s", True
                    break
        except FMICallException as exc:
            diverged = getattr(exc, "status", None) == 2
            text = self._message(exc, failing)
            error = text + ("" if "t = " in text else f" (in the step from t = {t:.6g} s)")
        if i_c is not None and i_c != last and last % every == 0:
            rec.hold(last // every, rec.index(i_c))   # the last row: tau held over it
        wall = time.perf_counter() - wall
        times, cols, units = rec.result(last)
        if F is not None:
            for j in (0, 1):
                name = f"plant.f_ext[{j + 1}]"
                cols[name], units[name] = F[:last + 1:every, j].copy(), "N"
        return CoSimResult(times, cols, error, wall, list(self.log), units,
                           t if error else None, bool(error) and diverged, interrupted,
                           tuple(disturbance))

    def free(self) -> None:
        """Terminate and free both FMUs (together, also after a failure)."""
        for fmu in (self.plant, self.controller):
            if fmu is not None:
                fmu.free()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.free()
