"""The FMU-state commands of tests/fmi_script.py (FMI 2.0) and tests/fmi3_script.py
(FMI 3.0), one implementation over either edition's calls, as tests/c_host/fmi2_host.c
and fmi3_host.c run them: gets (a new state, or into the one held), sets, frees,
frees_stale (the state just freed, again), sets_bogus / frees_bogus (a pointer that is
no state), ser, deser, mangle HOW [ARGS] (the serialized buffer damaged), save FILE,
load FILE.  mangle and load need no instance.  Also the end of a script's instance
(:func:`end_instance`)."""
from __future__ import annotations

import ctypes
import struct
from pathlib import Path

#: the commands :meth:`FmuStates.run` takes
COMMANDS = frozenset({"gets", "sets", "frees", "frees_stale", "sets_bogus", "frees_bogus",
                      "ser", "deser", "mangle", "save", "load"})

#: the commands that need no instance
WITHOUT_INSTANCE = frozenset({"mangle", "load"})

#: fmpy's method names per edition: (get, get into a state held, set, free, serialize,
#: deserialize); the get-into is the raw C call (fmpy's wrapper always makes a new state)
CALLS = {2: ("getFMUstate", "fmi2GetFMUstate", "setFMUstate", "freeFMUstate",
             "serializeFMUstate", "deSerializeFMUstate"),
         3: ("getFMUState", "fmi3GetFMUState", "setFMUState", "freeFMUState",
             "serializeFMUState", "deserializeFMUState")}


def end_instance(slave) -> None:
    """Terminate (its status ignored) and free the instance, either edition."""
    from fmpy.fmi1 import FMICallException

    try:
        slave.terminate()
    except FMICallException:
        pass
    slave.freeInstance()


def mangle(buf: bytes, args) -> bytes:
    """The buffer damaged as the C hosts' mangle does: flip (one bit in the middle),
    truncate (half), empty, grow (8 zero bytes more), garbage (4096 bytes of a fixed
    sequence), forge_f64 / forge_i32 OFFSET VALUE (a value written at a byte offset,
    the trailing FNV-1a checksum fixed)."""
    how = args[0]
    if how == "flip" and buf:
        b = bytearray(buf)
        b[len(b) // 2] ^= 1
        return bytes(b)
    if how == "truncate":
        return buf[:len(buf) // 2]
    if how == "empty":
        return b""
    if how == "grow":
        return buf + bytes(8)
    if how == "garbage":
        return bytes(((k * 2654435761) >> 13) & 0xFF for k in range(4096))
    if how in ("forge_f64", "forge_i32"):
        b = bytearray(buf)
        off, fmt = int(args[1]), "<d" if how == "forge_f64" else "<i"
        b[off:off + struct.calcsize(fmt)] = struct.pack(
            fmt, float(args[2]) if how == "forge_f64" else int(args[2]))
        h = 0xcbf29ce484222325
        for x in b[:-8]:
            h = ((h ^ x) * 0x100000001b3) & 0xFFFFFFFFFFFFFFFF
        b[-8:] = struct.pack("<Q", h)
        return bytes(b)
    return buf


class FmuStates:
    """The FMU state, the state last freed and the serialized buffer of one script run,
    for the edition ``fmi`` (2 or 3) whose fmpy state type is ``state_type``."""

    def __init__(self, fmi: int, state_type):
        self.calls, self.state_type = CALLS[fmi], state_type
        self.bogus = state_type(ctypes.addressof(ctypes.c_int(0)))
        self.reset()

    def reset(self) -> None:
        """What a new case starts from: no state, an empty buffer."""
        self.state = self.stale = None
        self.buf = b""

    def _held(self):
        return self.state if self.state is not None else self.state_type()

    def run(self, slave, cmd: str, args) -> None:
        """One of :data:`COMMANDS` on ``slave`` (fmpy's FMU2Slave / FMU3Slave); raises
        fmpy's FMICallException for a status above Warning."""
        get, get_into, set_, free, serialize, deserialize = self.calls
        if cmd == "gets":
            if self.state is None:
                self.state = getattr(slave, get)()
            else:
                getattr(slave, get_into)(slave.component, ctypes.byref(self.state))
        elif cmd == "sets":
            getattr(slave, set_)(self._held())
        elif cmd == "frees":
            self.stale = self.state_type(self.state.value if self.state is not None else None)
            getattr(slave, free)(self._held())
            self.state = None
        elif cmd == "frees_stale":
            getattr(slave, free)(self.state_type(self.stale.value if self.stale is not None
                                                 else None))
        elif cmd == "sets_bogus":
            getattr(slave, set_)(self.bogus)
        elif cmd == "frees_bogus":
            getattr(slave, free)(self.state_type(self.bogus.value))
        elif cmd == "ser":
            self.buf = getattr(slave, serialize)(self._held())
        elif cmd == "deser":
            self.state = getattr(slave, deserialize)(self.buf, self.state)
        elif cmd == "mangle":
            self.buf = mangle(self.buf, args)
        elif cmd == "save":
            Path(args[0]).write_bytes(self.buf)
        elif cmd == "load":
            self.buf = Path(args[0]).read_bytes()
        else:
            raise ValueError(f"not a state command: {cmd}")
