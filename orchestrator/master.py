"""An fmpy master for the flexarm closed loop.

At every controller sample t_k = k T_s (controller first):

1. copy the plant outputs at t_k to the controller inputs (name to name),
2. step the controller over [t_k, t_k + T_s): it samples its inputs at t_k,
3. copy its output tau to the plant input, held over the sample,
4. step the plant T_s / h_plant times with h_plant,
5. record the outputs every output interval (default T_s; any multiple of h_plant).

Times are counted in integer plant steps (t = i h_plant), never accumulated.  Both
FMUs are instantiated with logging on; their log reaches :attr:`CoSimulation.log`.  A
failing FMU call ends the run with one readable message; what was recorded stays.
"""
from __future__ import annotations

import ctypes
import shutil
import time
from ctypes import byref
from dataclasses import dataclass, field
from typing import Callable, Dict, List, Optional, Tuple

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2ValueReference)

__all__ = ["FmuInstance", "CoSimulation", "CoSimResult", "connections", "SimulationError",
           "parse_value"]

_STATUS = ["OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING"]


class SimulationError(RuntimeError):
    """A co-simulation that could not be set up (bad parameter name or value)."""


def parse_value(type_name: str, name: str, raw):
    """A value for an FMI variable of type 'Real', 'Integer' or 'Boolean' (Boolean:
    true/false/1/0); ValueError naming the variable when ``raw`` does not fit."""
    if type_name == "Boolean":
        s = str(raw).strip().lower()
        if s not in ("1", "0", "true", "false"):
            raise ValueError(f"{name} = {raw!r} is not a Boolean (true/false/1/0)")
        return s in ("1", "true")
    try:
        x = float(raw)
    except (TypeError, ValueError):
        raise ValueError(f"{name} = {raw!r} is not a number") from None
    if type_name == "Integer":
        if x != int(x):
            raise ValueError(f"{name} = {raw!r} is not an integer")
        return int(x)
    return x


class FmuInstance:
    """One instantiated FMU: its FMU2Slave, value references and captured log."""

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


def connections(source: FmuInstance, target: FmuInstance) -> List[Tuple[str, str]]:
    """(output of source, input of target) pairs with the same name."""
    outs = set(source.names("output"))
    return [(n, n) for n in target.names("input") if n in outs]


@dataclass
class CoSimResult:
    """Recorded outputs at t = i h_plant: ``columns`` maps 'plant.x' / 'controller.x'
    to arrays, ``units`` each column to its unit; ``error`` is None or the message that
    ended the run, ``failed_at`` the start [s] of the step that failed, ``diverged``
    whether it failed because the simulation left the model's validity (fmi2Discard)."""
    time: np.ndarray
    columns: Dict[str, np.ndarray]
    error: Optional[str]
    wall_time: float
    log: List[str] = field(default_factory=list)
    units: Dict[str, str] = field(default_factory=dict)
    failed_at: Optional[float] = None
    diverged: bool = False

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
            self.plant = FmuInstance(plant_fmu, "plant", self.log)
            self.controller = FmuInstance(controller_fmu, "controller", self.log)
            self._initialize(plant_params, controller_params)
        except BaseException:
            self.free()
            raise
        self.to_controller = connections(self.plant, self.controller)
        self.to_plant = connections(self.controller, self.plant)

    def _initialize(self, plant_params, controller_params) -> None:
        """Set the parameters, then setupExperiment / enter / exit initialization."""
        try:
            self.plant.set(plant_params or {})
            self.controller.set(controller_params or {})
            # getReal is not allowed before initialization: the value set, else the start
            T_s = float((controller_params or {}).get("T_s", self.controller.vars["T_s"].start))
            self.n_sub = int(round(T_s / self.h_plant))
            if self.n_sub < 1 or abs(self.n_sub * self.h_plant - T_s) > 1e-9 * T_s:
                raise SimulationError(f"h_plant = {self.h_plant} s must divide the "
                                      f"controller's T_s = {T_s} s")
            for fmu in (self.plant, self.controller):
                fmu.slave.setupExperiment(None, 0.0)
                fmu.slave.enterInitializationMode()
                fmu.slave.exitInitializationMode()
        except FMICallException as exc:
            raise SimulationError(self._message(exc)) from None

    def reset(self, plant_params: Optional[Dict[str, object]] = None,
              controller_params: Optional[Dict[str, object]] = None) -> None:
        """fmi2Reset both FMUs and initialize them again with new parameters (one pair
        of instances serves many runs, e.g. in a sweep)."""
        self.log.clear()
        for fmu in (self.plant, self.controller):
            fmu.slave.reset()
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
            progress: Optional[Callable[[float], None]] = None) -> CoSimResult:
        """Simulate [0, t_end]; record every ``output_interval`` s (a multiple of
        h_plant; default the controller's T_s)."""
        p, c = self.plant, self.controller
        p_out, c_out = p.names("output"), c.names("output")
        p_vr, c_vr = [p.vr[n] for n in p_out], [c.vr[n] for n in c_out]
        in_c = [c.vr[b] for _, b in self.to_controller]
        from_p = [p_out.index(a) for a, _ in self.to_controller]
        in_p = [p.vr[b] for _, b in self.to_plant]
        from_c = [c_out.index(a) for a, _ in self.to_plant]
        h, n_sub = self.h_plant, self.n_sub
        oi = n_sub * h if output_interval is None else float(output_interval)
        every = int(round(oi / h))
        if every < 1 or abs(every * h - oi) > 1e-9 * oi:
            raise SimulationError(f"output interval {oi} s must be a multiple of the plant "
                                  f"step {h} s")

        n_samples = int(round(t_end / (n_sub * h)))
        n_steps = n_samples * n_sub
        n_rows = n_steps // every + 1
        P = np.full((n_rows, len(p_out)), np.nan)
        C = np.full((n_rows, len(c_out)), np.nan)
        # the loop calls fmpy's bound FMI functions with arrays made once (fmpy's
        # getReal/setReal build new ctypes arrays on every call)
        pc, cc = p.slave.component, c.slave.component
        p_do, c_do = p.slave.fmi2DoStep, c.slave.fmi2DoStep
        p_get, c_get = p.slave.fmi2GetReal, c.slave.fmi2GetReal
        p_set, c_set = p.slave.fmi2SetReal, c.slave.fmi2SetReal
        vr_p, y_p = _vr_array(p_vr), (ctypes.c_double * len(p_vr))()
        vr_c, y_c = _vr_array(c_vr), (ctypes.c_double * len(c_vr))()
        vr_in_c, u_c = _vr_array(in_c), (ctypes.c_double * len(in_c))()
        vr_in_p, u_p = _vr_array(in_p), (ctypes.c_double * len(in_p))()
        y_p_np, y_c_np = np.ctypeslib.as_array(y_p), np.ctypeslib.as_array(y_c)
        u_c_np, u_p_np = np.ctypeslib.as_array(u_c), np.ctypeslib.as_array(u_p)
        from_p, from_c = np.array(from_p, dtype=np.intp), np.array(from_c, dtype=np.intp)
        n_pv, n_cv, n_uc, n_up = len(p_vr), len(c_vr), len(in_c), len(in_p)
        error, last, who, t_call, diverged = None, 0, "plant", 0.0, False
        wall = time.perf_counter()
        try:
            p_get(pc, vr_p, n_pv, y_p)                # plant outputs at t_0
            P[0] = y_p_np
            for k in range(n_samples):
                i0 = k * n_sub                        # t_k = i0 h (integer counting)
                # 1-3: controller first: sample the plant at t_k, hold tau over T_s
                u_c_np[:] = y_p_np[from_p]
                who, t_call = "controller", i0 * h
                c_set(cc, vr_in_c, n_uc, u_c)
                c_do(cc, i0 * h, n_sub * h, 1)
                c_get(cc, vr_c, n_cv, y_c)
                u_p_np[:] = y_c_np[from_c]
                who = "plant"
                p_set(pc, vr_in_p, n_up, u_p)
                if i0 % every == 0:
                    C[i0 // every] = y_c_np
                # 4-5: the plant in n_sub steps of h; read it where it is recorded and
                # at the next sample
                for j in range(n_sub):
                    i = i0 + j + 1
                    t_call = (i - 1) * h
                    p_do(pc, t_call, h, 1)
                    if i % every == 0 or j == n_sub - 1:
                        p_get(pc, vr_p, n_pv, y_p)
                        if i % every == 0:
                            P[i // every] = y_p_np
                            C[i // every] = y_c_np    # held until the next sample
                last = i0 + n_sub
                if progress is not None:
                    progress((k + 1) / n_samples)
        except FMICallException as exc:
            diverged = getattr(exc, "status", None) == 2
            text = self._message(exc, who)
            error = text + ("" if "t = " in text else f" (in the step from t = {t_call:.6g} s)")
        wall = time.perf_counter() - wall
        cut = slice(0, last // every + 1)
        cols = {f"plant.{n}": P[cut, j] for j, n in enumerate(p_out)}
        cols.update({f"controller.{n}": C[cut, j] for j, n in enumerate(c_out)})
        units = {f"{prefix}.{n}": fmu.vars[n].unit or "1"
                 for prefix, fmu, names in (("plant", p, p_out), ("controller", c, c_out))
                 for n in names}
        return CoSimResult(np.arange(cut.stop) * (every * h), cols, error, wall,
                           list(self.log), units, t_call if error else None,
                           bool(error) and diverged)

    def free(self) -> None:
        """Terminate and free both FMUs (together, also after a failure)."""
        for fmu in (self.plant, self.controller):
            if fmu is not None:
                fmu.free()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.free()
