"""Python half of the native FMI layer (``fmi2native.c``, and ``fmi3native.c`` for the
FMI 3.0 edition): the base class of the two slaves, the same for both editions.

The native layer owns the FMI state machine and the value access; this class owns the
values and the lifecycle that both FMUs share:

- one buffer per base type (``real`` float64, ``integer`` int32 for Integer and Boolean),
  read and written by the native layer directly; the value reference of a variable is its
  index in :attr:`Slave.TABLE`;
- the variable table in the form the native layer checks calls against
  (``_info``: type, flags, offset per value reference; ``_range``: min, max);
- ``fmi_*`` methods called by the native layer, each returning an FMI status as an int
  (0 OK, 1 Warning, 2 Discard, 3 Error) and never raising: an exception becomes
  fmi2Error with its message logged;
- a model rebuilt only when its parameters changed (:meth:`configure`), also for reads of
  outputs and calculated parameters in Initialization Mode.

A subclass sets ``TABLE`` and implements :meth:`configure`, :meth:`initialize`,
:meth:`step`, :meth:`publish`, :meth:`internal_state` and :meth:`restore_internal`.
"""
from __future__ import annotations

import ctypes
import math
from typing import Dict, Tuple

import numpy as np

from .variables import Var, fmi3_variables

__all__ = ["Slave", "FmiError", "OK", "WARNING", "DISCARD", "ERROR"]

OK, WARNING, DISCARD, ERROR = 0, 1, 2, 3

# flags of the native table (fmi2native.c)
_SET_INST, _SET_INIT, _SET_STEP, _LO_OPEN, _HAS_MIN, _HAS_MAX, _COMPUTED = (
    1, 2, 4, 8, 16, 32, 64)
_TYPES = {"Real": 0, "Integer": 1, "Boolean": 2}

_LOGGER = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_int, ctypes.c_char_p,
                           ctypes.c_char_p)


class NativeStepper(ctypes.Structure):
    """Mirror of ``NativeStepper`` in fmi2native.c: doStep's fast path.  The native layer
    advances the state buffer ``x`` with the inputs ``u`` held by ``int advance(const void
    *model, double *x, const double *u, double h, int n)`` in n = substeps(h, h_int)
    equal substeps (at most ``max_substeps``), marks the computed values stale and
    returns fmi2OK; when advance returns non-zero (x unchanged) it calls
    :meth:`Slave.fmi_do_step`, which repeats the step and reports.  advance = 0: none.
    Optionally the outputs are computed natively: ``real[map[2 i]] =
    x[map[2 i + 1]]`` (int32 pairs, ``n_map`` of them) and ``void observe(const void
    *model, const double *x, double *obs)`` into ``real[obs_offset:]``; observe = 0: they
    are marked stale, for :meth:`Slave.publish` on the next read.  Optionally (``n_u`` >
    0, at most 16) advance gets the inputs gathered from ``real`` at the int32 offsets
    ``u_map`` instead of the buffer ``u``."""
    _fields_ = [("advance", ctypes.c_uint64), ("model", ctypes.c_uint64),
                ("x", ctypes.c_uint64), ("u", ctypes.c_uint64),
                ("h_int", ctypes.c_double), ("max_substeps", ctypes.c_double),
                ("observe", ctypes.c_uint64), ("map", ctypes.c_uint64),
                ("n_map", ctypes.c_int32), ("obs_offset", ctypes.c_int32),
                ("u_map", ctypes.c_uint64), ("n_u", ctypes.c_int32),
                ("reserved", ctypes.c_int32)]


class NativeSampler(ctypes.Structure):
    """Mirror of ``NativeSampler`` in fmi2native.c: doStep's fast path for a sampled law.
    The native layer takes every sample t_k = k T_s in [t, t + h) by ``int sample(const
    void *law, double *state, const double *u, double *y)`` on a copy of ``state``
    (float64, state[0] = k, ``n_state`` values), reading the inputs at ``u`` and writing
    the outputs at ``y``, and commits the copy; when a sample returns non-zero, or the
    step holds more than ``max_samples`` samples, it calls :meth:`Slave.fmi_do_step`,
    which repeats the step and reports.  sample = 0: none."""
    _fields_ = [("sample", ctypes.c_uint64), ("law", ctypes.c_uint64),
                ("state", ctypes.c_uint64), ("u", ctypes.c_uint64), ("y", ctypes.c_uint64),
                ("T_s", ctypes.c_double), ("max_samples", ctypes.c_double),
                ("n_state", ctypes.c_double)]


class FmiError(Exception):
    """An error to report as fmi2Error with this message (the instance enters Error)."""


def _flags(v: Var) -> int:
    f = 0
    if v.causality == "parameter":
        f |= _SET_INST | _SET_INIT
        if v.fmi_variability == "tunable":
            f |= _SET_STEP
    elif v.causality == "input":
        f |= _SET_INST | _SET_INIT | _SET_STEP
    else:
        f |= _COMPUTED
    if v.min is not None:
        f |= _HAS_MIN | (_LO_OPEN if v.lo_open else 0)
    if v.max is not None:
        f |= _HAS_MAX
    return f


class Slave:
    """Base class of a co-simulation slave driven by ``fmi2native.c``.

    Parameters (passed by the native layer): instance name, the FMU's resources folder,
    the address of the native logger and of the native instance (0, 0 for use without
    the native layer, e.g. in tests).
    """

    TABLE: Tuple[Var, ...] = ()

    def __init__(self, instance_name: str, resources: str = "", log_address: int = 0,
                 component: int = 0):
        self.instance_name = instance_name
        self.resources = resources
        self._component = component
        self._logger = _LOGGER(log_address) if log_address else None
        table = self.TABLE
        self.vr: Dict[str, int] = {v.name: i for i, v in enumerate(table)}
        info = np.zeros((len(table), 3), dtype=np.int32)
        rng = np.zeros((len(table), 2))
        n = {"Real": 0, "Integer": 0}
        for i, v in enumerate(table):
            store = "Real" if v.type == "Real" else "Integer"
            info[i] = (_TYPES[v.type], _flags(v), n[store])
            n[store] += 1
            rng[i] = (-math.inf if v.min is None else v.min,
                      math.inf if v.max is None else v.max)
        self._info, self._range = info, rng
        self.real = np.zeros(n["Real"])
        self.integer = np.zeros(n["Integer"], dtype=np.int32)
        #: [0]: computed values stale (publish them); [1]: outputs stale after native
        #: steps, computed by the native stepper's observe on the next read
        self.flags = np.zeros(2, dtype=np.int32)
        #: optional native fast path of doStep (see set_native_stepper)
        self._native = NativeStepper()
        self._native_keep = None
        self._sampler = NativeSampler()
        self._sampler_keep = None
        #: [vr] 1 once the host has set the variable (native layer; cleared by reset)
        self._was_set = np.zeros(len(table), dtype=np.uint8)
        #: FMI 3.0: [vr] the element count of the variable whose value reference is vr
        #: (its first element), 0 for an array's other elements
        self._dims = np.zeros(len(table), dtype=np.int32)
        for v3 in fmi3_variables(table):
            self._dims[v3.first] = v3.size
        #: the edition's call names in messages (fmi_edition)
        self.fmi = "fmi2"
        #: name -> (buffer, offset) for by-name access
        self._where = {v.name: (self.real if v.type == "Real" else self.integer, info[i, 2])
                       for i, v in enumerate(table)}
        params = [v for v in table if v.causality == "parameter"]
        self._p_real = np.array([info[self.vr[v.name], 2] for v in params
                                 if v.type == "Real"], dtype=np.intp)
        self._p_int = np.array([info[self.vr[v.name], 2] for v in params
                                if v.type != "Real"], dtype=np.intp)
        # what the native layer reads once (fmi2native.c: take_layout)
        self._n_vars = len(table)
        self._n_real, self._n_integer = n["Real"], n["Integer"]
        self._addr_info, self._addr_range = info.ctypes.data, rng.ctypes.data
        self._addr_real, self._addr_integer = self.real.ctypes.data, self.integer.ctypes.data
        self._addr_flags = self.flags.ctypes.data
        self._addr_native = ctypes.addressof(self._native)
        self._addr_sampler = ctypes.addressof(self._sampler)
        self._addr_was_set = self._was_set.ctypes.data
        self._addr_dims = self._dims.ctypes.data
        self._names_blob = b"".join(v.name.encode() + b"\0" for v in table)
        self._load_starts()

    # ------------------------------------------------------------------ values
    def set_native_stepper(self, stepper, x: np.ndarray = None, u: np.ndarray = None,
                           h_int: float = 0.0, max_substeps: int = 0, keep=None,
                           observe: int = 0, x_outputs=(), obs_offset: int = 0) -> None:
        """Register doStep's native fast path (:class:`NativeStepper`), or remove it with
        ``stepper`` None.  ``stepper`` = (address of advance, address of its model);
        ``x``, ``u``: float64 C-contiguous buffers of the state and the held inputs;
        ``keep``: what owns the model, kept alive here as long as it is registered;
        ``observe``: address of the model's observe function, with ``x_outputs`` the
        (offset in :attr:`real`, index in x) pairs of the outputs that are entries of x
        and ``obs_offset`` where observe writes (0: the outputs are marked stale).
        ``u`` may instead be the offsets in :attr:`real` of the inputs (an integer
        array, at most 16), gathered there before each native step."""
        N = self._native
        N.advance = 0
        self._native_keep = None
        if stepper is None:
            return
        gather = u is not None and np.issubdtype(np.asarray(u).dtype, np.integer)
        if gather:
            u = np.ascontiguousarray(u, dtype=np.int32)
            if not (0 < u.size <= 16 and u.min() >= 0 and u.max() < self.real.size):
                raise ValueError("the native stepper's input offsets point outside real")
        for name, a in (("x", x),) + ((("u", u),) if not gather else ()):
            if a.dtype != np.float64 or not a.flags.c_contiguous:
                raise ValueError(f"the native stepper's {name} must be float64, contiguous")
        pairs = np.ascontiguousarray(np.array(x_outputs, dtype=np.int32).reshape(-1, 2))
        if pairs.size and (pairs[:, 0].min() < 0 or pairs[:, 0].max() >= self.real.size
                           or pairs[:, 1].min() < 0 or pairs[:, 1].max() >= x.size):
            raise ValueError("the native stepper's output map points outside the buffers")
        self._native_keep = (keep, x, u, pairs)
        N.model, N.x, N.u = stepper[1], x.ctypes.data, 0 if gather else u.ctypes.data
        N.h_int, N.max_substeps = float(h_int), float(max_substeps)
        N.observe, N.map, N.n_map = int(observe), pairs.ctypes.data, len(pairs)
        N.obs_offset = int(obs_offset)
        N.u_map, N.n_u = (u.ctypes.data, u.size) if gather else (0, 0)
        N.advance = stepper[0]

    def set_native_sampler(self, sampler, state: np.ndarray = None, u: np.ndarray = None,
                           y: np.ndarray = None, T_s: float = 0.0, max_samples: int = 0,
                           keep=None) -> None:
        """Register doStep's native fast path for a sampled law (:class:`NativeSampler`),
        or remove it with ``sampler`` None.  ``sampler`` = (address of sample, address of
        its law); ``state`` (at most 64 values), ``u``, ``y``: float64 contiguous
        buffers; ``keep``: what owns the law, kept alive while it is registered."""
        S = self._sampler
        S.sample = 0
        self._sampler_keep = None
        if sampler is None:
            return
        for name, a in (("state", state), ("u", u), ("y", y)):
            if a.dtype != np.float64 or not a.flags.c_contiguous:
                raise ValueError(f"the native sampler's {name} must be float64, contiguous")
        if state.size > 64:
            raise ValueError("the native sampler's state has more than 64 values")
        self._sampler_keep = (keep, state, u, y)
        S.law, S.state, S.u, S.y = sampler[1], state.ctypes.data, u.ctypes.data, y.ctypes.data
        S.T_s, S.max_samples, S.n_state = float(T_s), float(max_samples), float(state.size)
        S.sample = sampler[0]

    def was_set(self, name: str) -> bool:
        """Whether the host has set this variable (since instantiation or reset)."""
        return bool(self._was_set[self.vr[name]])

    def _load_starts(self) -> None:
        self.set_native_stepper(None)
        self.set_native_sampler(None)
        self._was_set[:] = 0
        for v in self.TABLE:
            self[v.name] = v.start
        self.mode = "instantiated"
        self.start_time = 0.0
        self._built_from = None
        self.flags[:] = (1, 0)

    def __getitem__(self, name: str):
        buf, i = self._where[name]
        x = buf[i]
        return float(x) if buf is self.real else int(x)

    def __setitem__(self, name: str, value) -> None:
        buf, i = self._where[name]
        buf[i] = value

    def values(self) -> Dict[str, object]:
        """Every variable by name (Booleans as bool)."""
        out = {}
        for v in self.TABLE:
            x = self[v.name]
            out[v.name] = bool(x) if v.type == "Boolean" else x
        return out

    def _parameter_key(self) -> bytes:
        return self.real[self._p_real].tobytes() + self.integer[self._p_int].tobytes()

    def log(self, message: str, status: int = OK, category: str = "") -> None:
        """Send a message to the host's logger (no-op without the native layer)."""
        if self._logger is not None:
            self._logger(self._component, status, category.encode(), message.encode())

    # ------------------------------------------------------------------ subclass API
    def resolve_defaults(self) -> None:
        """Before the model is built in Initialization Mode: give parameters the host
        left alone values that depend on others (write them into the buffers)."""

    def configure(self, values: Dict[str, object]) -> None:
        """Build the model from the parameter values; raise ValueError naming the bad
        parameter and its valid range."""
        raise NotImplementedError

    def initialize(self) -> None:
        """Set the initial internal state from the configured model (and publish)."""
        raise NotImplementedError

    def step(self, t: float, h: float) -> int:
        """Advance from t to t + h; return OK, or DISCARD after logging why."""
        raise NotImplementedError

    def publish(self) -> None:
        """Write outputs and calculated parameters into the buffers."""
        raise NotImplementedError

    def internal_state(self) -> np.ndarray:
        """The internal state not held in the buffers, as float64."""
        raise NotImplementedError

    def restore_internal(self, arr: np.ndarray) -> None:
        """Inverse of :meth:`internal_state` (the model is configured)."""
        raise NotImplementedError

    # ------------------------------------------------------------------ helpers
    def _ensure_configured(self) -> bool:
        """Rebuild the model if the parameters changed since the last build; returns
        whether it was rebuilt."""
        key = self._parameter_key()
        if key == self._built_from:
            return False
        self._built_from = None
        self.set_native_stepper(None)            # they point into the model being replaced
        self.set_native_sampler(None)
        try:
            self.configure(self.values())
        except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
            raise FmiError(f"invalid parameters: {exc}") from None
        self._built_from = self._parameter_key()   # configure may publish parameters
        return True

    def _guard(self, what: str, fn, *args) -> int:
        """fn(*args) as an FMI status; an exception is logged as fmi2Error, prefixed with
        ``what.format(*args)``."""
        try:
            r = fn(*args)
            return OK if r is None else int(r)
        except FmiError as exc:
            self.log(f"{what.format(*args)}: {exc}", ERROR)
        except Exception as exc:                          # noqa: BLE001 (FMI boundary)
            self.log(f"{what.format(*args)}: {type(exc).__name__}: {exc}", ERROR)
        return ERROR

    # ------------------------------------------------------------------ FMI (native)
    def fmi_edition(self, version: int) -> int:
        """The native layer's edition (2 or 3): the call names the messages use."""
        self.fmi = f"fmi{int(version)}"
        return OK

    def _call_name(self, call: str) -> str:
        """The name of an FMI call in this edition (``call`` without the prefix)."""
        if self.fmi == "fmi3":
            call = {"GetFMUstate": "GetFMUState", "SetFMUstate": "SetFMUState"}.get(call, call)
        return self.fmi + call

    def fmi_setup_experiment(self, start: float, stop_defined: int, stop: float) -> int:
        self.start_time = float(start)
        return OK

    def fmi_enter_initialization_mode(self) -> int:
        self.mode = "initialization"
        return OK

    def _refresh(self) -> None:
        if self.mode == "initialization":
            self.resolve_defaults()
            if self._ensure_configured() or self.flags[0]:
                self.initialize()
        else:
            self.publish()
        self.flags[:] = 0

    def fmi_refresh(self) -> int:
        return self._guard("values", self._refresh)

    def _exit_init(self) -> None:
        self.mode = "initialization"
        self.resolve_defaults()
        if self._ensure_configured() or self.flags[0]:
            self.initialize()
        self.flags[0] = 0
        self.mode = "step"

    def fmi_exit_initialization_mode(self) -> int:
        return self._guard(self._call_name("ExitInitializationMode"), self._exit_init)

    def fmi_do_step(self, t: float, h: float) -> int:
        return self._guard(self._call_name("DoStep") + " at t = {0:.9g} s", self.step, t, h)

    def fmi_reset(self) -> int:
        return self._guard(self._call_name("Reset"), self._load_starts)

    def fmi_get_state(self):
        """The internal state as bytes (the native layer copies the buffers itself):
        empty before initialization has ended; None, after logging why, when it cannot
        be taken."""
        if self.mode != "step":
            return b""
        try:
            return np.ascontiguousarray(self.internal_state(), dtype=np.float64).tobytes()
        except Exception as exc:                          # noqa: BLE001 (FMI boundary)
            self.log(f"{self._call_name('GetFMUstate')}: {type(exc).__name__}: {exc}", ERROR)
            return None

    _MODES = ("instantiated", "initialization", "step")

    def _set_state(self, data: bytes, time: float, start_time: float, mode: int) -> None:
        """Restore the internal state ``data`` of a state taken in ``mode`` (0 before
        initialization, 1 in it, 2 after it); the buffers hold the state's values."""
        self.start_time = float(start_time)
        if mode < 2:
            if data:
                raise FmiError("a state taken before initialization ended holds no "
                               "internal state")
            self.set_native_stepper(None)
            self.set_native_sampler(None)
            self.mode, self._built_from = self._MODES[mode], None
            self.flags[:] = (1, 0)
            return
        if len(data) % 8:
            raise FmiError("the internal state is not a float64 array")
        arr = np.frombuffer(data, dtype=np.float64).copy()
        if not np.all(np.isfinite(arr)):
            raise FmiError("the state holds non-finite values")
        self.mode = "initialization"          # rebuild from the restored parameters
        self._ensure_configured()
        self.restore_internal(arr)
        self.mode = "step"
        self.flags[0] = 1

    def fmi_set_state(self, data: bytes, time: float, start_time: float, mode: int) -> int:
        return self._guard(self._call_name("SetFMUstate"), self._set_state, data, time,
                           start_time, mode)
