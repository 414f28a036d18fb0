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
import shutil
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

from .values import SimulationError, parse_value

__all__ = ["FmuInstance", "open_fmu", "CoSimulation", "CoSimResult", "connections", "Connection",
           "Source", "RealBlock", "Recorder", "SimulationError", "parse_value"]

_STATUS = ["OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING"]


def open_fmu(path: str, instance_name: str, log: List[str]):
    """The instance of the FMU at ``path`` for its edition (FMI 2.0 or 3.0)."""
    if read_model_description(path).fmiVersion.startswith("3"):
        from .fmi3 import FmuInstance3
        return FmuInstance3(path, instance_name, log)
    return FmuInstance(path, instance_name, log)


class FmuInstance:
    """One instantiated FMU: its FMU2Slave, value references and captured log."""

    edition = 2

    def __init__(self, path: str, instance_name: str, log: List[str]):
        from fmpy import calloc, free
        from fmpy.logging import addLoggerProxy

        self.name = instance_name
        self.md = read_model_description(path)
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
            v = self.vars.get(name)
            if v is None or v.causality not in ("parameter", "input"):
                valid = ", ".join(self.names("parameter"))
                raise SimulationError(f"{self.name} has no parameter '{name}' "
                                      f"(parameters: {valid})")
            try:
                x = parse_value(v.type, name, value)
            except ValueError as exc:
                raise SimulationError(f"{self.name}.{exc}") from None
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

    def real_io(self, names: Sequence[str], buf):
        """(read, write): fmi2GetReal / fmi2SetReal of ``names`` into / from the ctypes
        array ``buf``, straight into the binary (:func:`_checked`)."""
        vr, n = _vr_array([self.vr[x] for x in names]), len(names)
        return (_checked("fmi2GetReal", partial(self.slave.dll.fmi2GetReal,
                                                self.slave.component, vr, n, buf)),
                _checked("fmi2SetReal", partial(self.slave.dll.fmi2SetReal,
                                                self.slave.component, vr, n, buf)))

    def step_function(self):
        """doStep(t, h, noSetFMUStatePriorToCurrentPoint) -> status, straight into the
        binary (fmpy's argument types)."""
        return partial(self.slave.dll.fmi2DoStep, self.slave.component)

    def initialize(self, start: float = 0.0) -> None:
        """setupExperiment, enter and exit Initialization Mode."""
        self.slave.setupExperiment(None, start)
        self.slave.enterInitializationMode()
        self.slave.exitInitializationMode()

    def reset(self) -> None:
        self.slave.reset()

    def free(self) -> None:
        """Terminate (where the FMU's state allows it) and free the instance."""
        if self.alive:
            try:
                self.slave.terminate()
            except FMICallException:
                pass                     # e.g. after fmi2Error: freeing still works
            self.slave.freeInstance()
        self.alive = False
        shutil.rmtree(self.unzip_dir, ignore_errors=True)


def _vr_array(vrs):
    return (fmi2ValueReference * len(vrs))(*vrs)


def _checked(name: str, call):
    """``call`` (a function of the FMU's binary, fmpy's argument types) that raises
    FMICallException above fmi2Warning, as fmpy's wrappers do, without their per-call
    layer (the loop's calls go straight to the binary)."""
    def checked(*args):
        status = call(*args)
        if status > 1:
            raise FMICallException(function=name, status=status)
    return checked


class RealBlock:
    """Real variables of one instance read or written in one FMI call, with the ctypes
    arrays made once (fmpy's getReal/setReal build new ones on every call): ``values``
    (n,) is a numpy view of the buffer, ``read()`` fills it from the FMU (fmi2GetReal),
    ``write()`` sends it (fmi2SetReal)."""

    def __init__(self, fmu: FmuInstance, names: Sequence[str]):
        self.fmu, self.names = fmu, list(names)
        buf = (ctypes.c_double * len(self.names))()
        self.values = np.ctypeslib.as_array(buf)
        self.read, self.write = fmu.real_io(self.names, buf)


def connections(source: FmuInstance, target: FmuInstance) -> List[Tuple[str, str]]:
    """(output of source, input of target) pairs with the same name."""
    outs = set(source.names("output"))
    return [(n, n) for n in target.names("input") if n in outs]


class Connection:
    """The wiring from the outputs of one instance (a :class:`RealBlock`, read by the
    loop) to the inputs of another with the same names: ``pairs`` are (output, input)
    names, ``transfer()`` copies the values last read and sets them."""

    def __init__(self, outputs: RealBlock, target: FmuInstance):
        self.pairs = connections(outputs.fmu, target)
        self.inputs = RealBlock(target, [b for _, b in self.pairs])
        self._source, self._target = outputs.values, self.inputs.values
        self._index = np.array([outputs.names.index(a) for a, _ in self.pairs],
                               dtype=np.intp)
        self._write = self.inputs.write

    def transfer(self) -> None:
        self._target[:] = self._source[self._index]
        self._write()


class Source:
    """A :class:`Connection` from a source function instead of another instance's
    outputs: ``transfer(i)`` sets the inputs ``names`` of ``target`` to ``values[i]``
    (row i of an (n, len(names)) array, e.g. by plant step), in one fmi2SetReal, only
    when they differ from the values last set."""

    def __init__(self, values: np.ndarray, target: FmuInstance, names: Sequence[str]):
        self.inputs = RealBlock(target, names)
        self._values = np.asarray(values, dtype=float)
        self._last = None

    def transfer(self, i: int) -> None:
        v = self._values[i]
        if self._last is None or not np.array_equal(v, self._last):
            self.inputs.values[:] = v
            self.inputs.write()
            self._last = v


class Recorder:
    """The outputs of the plant and the controller (two :class:`RealBlock`) on the grid
    t_r = r every h, r = 0 .. n_steps // every (fmpy.simulation's Recorder on the
    plant's fixed step): :meth:`plant`, :meth:`controller` and :meth:`sample` (both)
    copy the values last read into row r; a row's controller outputs are those computed
    at t_r, or held over it.  Rows never reached stay NaN."""

    def __init__(self, plant: RealBlock, controller: RealBlock, n_steps: int, every: int,
                 h: float):
        self._p, self._c = plant, controller
        self.every, self.h = every, h
        n_rows = n_steps // every + 1
        self.P = np.full((n_rows, len(plant.names)), np.nan)
        self.C = np.full((n_rows, len(controller.names)), np.nan)
        self._y_p, self._y_c = plant.values, controller.values

    def plant(self, r: int) -> None:
        self.P[r] = self._y_p

    def controller(self, r: int) -> None:
        self.C[r] = self._y_c

    def sample(self, r: int) -> None:
        self.P[r] = self._y_p
        self.C[r] = self._y_c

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
        # the wiring: both instances' outputs, read in one call each, to the other's inputs
        p_out = RealBlock(self.plant, self.plant.names("output"))
        c_out = RealBlock(self.controller, self.controller.names("output"))
        to_controller, to_plant = Connection(p_out, self.controller), Connection(c_out,
                                                                                 self.plant)
        rec = Recorder(p_out, c_out, n_samples * n_sub, every, h)
        f_ext = None if F is None else Source(F, self.plant, ["f_ext[1]", "f_ext[2]"])
        # doStep straight into the binaries (fmpy's argument types), statuses checked here
        p_step, c_step = self.plant.step_function(), self.controller.step_function()

        error, diverged, last, failing, t = None, False, 0, "plant", 0.0
        interrupted = False
        wall = time.perf_counter()
        try:
            p_out.read()                              # the plant at t_0
            rec.plant(0)
            for k in range(n_samples):
                i0 = k * n_sub                        # t_k = i0 h (integer counting)
                failing, t = "controller", i0 * h
                to_controller.transfer()              # 1. the plant outputs at t_k
                status = c_step(t, n_sub * h, 1)      # 2. the controller samples at t_k
                if status > 1:
                    raise FMICallException(function="fmi2DoStep", status=status)
                c_out.read()
                failing = "plant"
                to_plant.transfer()                   # 3. tau, held over the sample
                if i0 % every == 0:
                    rec.controller(i0 // every)
                for i in range(i0 + 1, i0 + n_sub + 1):    # 4. the plant in steps of h
                    t = (i - 1) * h
                    if f_ext is not None:
                        f_ext.transfer(i - 1)         # the force held over this step
                    status = p_step(t, h, 1)
                    if status > 1:
                        raise FMICallException(function="fmi2DoStep", status=status)
                    if i % every == 0:                # 5. record (tau held)
                        p_out.read()
                        rec.sample(i // every)
                if (i0 + n_sub) % every:
                    p_out.read()                      # the plant at t_k+1, for step 1
                last = i0 + n_sub
                if progress is not None and progress((k + 1) / n_samples):
                    t = last * h                      # asked to stop (e.g. Ctrl-C)
                    error, interrupted = f"interrupted at t = {t:.6g} s", True
                    break
        except FMICallException as exc:
            diverged = getattr(exc, "status", None) == 2
            text = self._message(exc, failing)
            error = text + ("" if "t = " in text else f" (in the step from t = {t:.6g} s)")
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
