"""Run a script of FMI calls through fmpy: the Python twin of tests/c_host/fmi2_host.c
(same commands, same output: one line per command with its status and values;
``case NAME`` starts the next case of a batch, see tests/c_host/fmi2_host.c).

    python tests/fmi_script.py DIR MODEL GUID < script

Each call's status is read from fmpy's FMICallException (fmpy raises above
fmi2Warning); -1 means no instance.  Messages go to stderr.  The process returns
normally (no os._exit): a crash at exit shows as a non-zero exit status.
"""
from __future__ import annotations

import ctypes
import math
import sys
from pathlib import Path

from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE,
                       fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2FMUstate)


def _log(env, name, status, category, message):
    print(f"[{name.decode()} {status} {category.decode()}] "
          f"{message.decode(errors='replace').replace('%%', '%')}", file=sys.stderr)


def _num(s: str) -> float:
    return float(s)                         # 'nan', 'inf', '-inf' parse as such


def main(argv) -> int:
    dir_, model, guid = argv[1:4]
    def load():
        return FMU2Slave(guid=guid, unzipDirectory=dir_, modelIdentifier=model,
                         instanceName="fmpy_host")

    slave = load()
    loaded = True                           # fmpy's freeInstance also unloads the library
    from fmpy import calloc, free
    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(_log)
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    live = False
    state = stale = None
    buf = b""
    bogus = fmi2FMUstate(ctypes.addressof(ctypes.c_int(0)))
    for line in sys.stdin:
        tok = line.split()
        if not tok:
            continue
        cmd, args = tok[0], tok[1:]
        values = ""
        try:
            s = 0
            if cmd in ("inst", "inst_me", "inst_guid", "inst_uri"):
                kind = 0 if cmd == "inst_me" else 1
                g = args[0] if cmd == "inst_guid" else guid
                uri = args[0] if cmd == "inst_uri" else \
                    Path(dir_, "resources").resolve().as_uri()
                if not loaded:                      # freed (and unloaded) before
                    slave, loaded = load(), True
                comp = slave.fmi2Instantiate(slave.instanceName.encode(), kind, g.encode(),
                                             uri.encode(), ctypes.byref(cb), 0, 1)
                if comp:
                    slave.component, live = comp, True
                s = 0 if comp else 3
            elif cmd == "case":                 # the next case of a batch, in a
                if live:                            # freshly loaded library as fmpy
                    _end(slave)                     # loads one per FMU
                elif loaded:
                    slave.freeLibrary()
                slave, loaded, live = load(), True, False
                state = stale = None
                buf = b""
                values = f" {args[0]}" if args else ""
                print(f"--- case{values}", file=sys.stderr, flush=True)
            elif not live and cmd not in ("mangle", "load"):
                s = -1
            elif cmd == "setup":
                slave.setupExperiment(startTime=_num(args[0]))
            elif cmd == "enter":
                slave.enterInitializationMode()
            elif cmd == "exit":
                slave.exitInitializationMode()
            elif cmd == "term":
                slave.terminate()
            elif cmd == "reset":
                slave.reset()
            elif cmd == "free":
                slave.freeInstance()
                live = loaded = False
            elif cmd == "step":
                slave.doStep(_num(args[0]), _num(args[1]))
            elif cmd == "setr":
                slave.setReal([int(args[0])], [_num(args[1])])
            elif cmd == "seti":
                slave.setInteger([int(args[0])], [int(args[1])])
            elif cmd == "setb":
                slave.fmi2SetBoolean(slave.component, (ctypes.c_uint * 1)(int(args[0])), 1,
                                     (ctypes.c_int * 1)(int(args[1])))
            elif cmd in ("getr", "geti", "getb"):
                vrs = [int(a) for a in args]
                get = {"getr": slave.getReal, "geti": slave.getInteger,
                       "getb": slave.getBoolean}[cmd]
                vals = get(vrs)
                values = "".join(f" {float(v)!r}" if cmd == "getr" else f" {int(v)}"
                                 for v in vals)
            elif cmd == "gets":
                state = slave.getFMUstate() if state is None else _get_into(slave, state)
            elif cmd == "sets":
                slave.setFMUstate(state if state is not None else fmi2FMUstate())
            elif cmd == "frees":
                stale = fmi2FMUstate(state.value if state is not None else None)
                slave.freeFMUstate(state if state is not None else fmi2FMUstate())
                state = None
            elif cmd == "frees_stale":
                slave.freeFMUstate(fmi2FMUstate(stale.value if stale is not None else None))
            elif cmd == "sets_bogus":
                slave.setFMUstate(bogus)
            elif cmd == "frees_bogus":
                slave.freeFMUstate(fmi2FMUstate(bogus.value))
            elif cmd == "ser":
                buf = slave.serializeFMUstate(state if state is not None else fmi2FMUstate())
            elif cmd == "deser":
                state = slave.deSerializeFMUstate(buf, state)
            elif cmd == "mangle":
                how = args[0]
                if how == "flip" and buf:
                    b = bytearray(buf)
                    b[len(b) // 2] ^= 1
                    buf = bytes(b)
                elif how == "truncate":
                    buf = buf[:len(buf) // 2]
                elif how == "empty":
                    buf = b""
                elif how == "grow":
                    buf = buf + bytes(8)
                elif how == "garbage":
                    buf = bytes(((k * 2654435761) >> 13) & 0xFF for k in range(4096))
                elif how in ("forge_f64", "forge_i32"):   # a value written at a byte
                    import struct                          # offset, checksum fixed
                    b = bytearray(buf)
                    off, fmt = int(args[1]), "<d" if how == "forge_f64" else "<i"
                    b[off:off + struct.calcsize(fmt)] = struct.pack(
                        fmt, float(args[2]) if how == "forge_f64" else int(args[2]))
                    h = 0xcbf29ce484222325
                    for x in b[:-8]:
                        h = ((h ^ x) * 0x100000001b3) & 0xFFFFFFFFFFFFFFFF
                    b[-8:] = struct.pack("<Q", h)
                    buf = bytes(b)
            elif cmd == "save":
                Path(args[0]).write_bytes(buf)
            elif cmd == "load":
                buf = Path(args[0]).read_bytes()
            elif cmd == "rstatus":
                t = ctypes.c_double()
                r = slave.fmi2GetRealStatus(slave.component, 2, ctypes.byref(t))
                s = int(r)
                if s == 0:
                    values = f" {t.value!r}"
            else:
                print(f"unknown command {cmd}", file=sys.stderr)
                return 1
        except FMICallException as exc:
            s = int(exc.status)
        print(f"{cmd} {s}{values}", flush=True)
    if live:
        _end(slave)
    return 0


def _end(slave):
    """fmi2Terminate (its status ignored) and fmi2FreeInstance."""
    try:
        slave.terminate()
    except FMICallException:
        pass
    slave.freeInstance()


def _get_into(slave, state):
    """fmi2GetFMUstate into an existing state (FMI 2.0 allows reuse)."""
    slave.fmi2GetFMUstate(slave.component, ctypes.byref(state))
    return state


if __name__ == "__main__":
    sys.exit(main(sys.argv))
