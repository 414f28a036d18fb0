"""Run a script of FMI 3.0 calls through fmpy's FMU3Slave: the Python twin of
tests/c_host/fmi3_host.c (same commands, same output; value reference tokens VR or VR*N,
see there).

    python tests/fmi3_script.py DIR MODEL TOKEN < script

Each call's status is read from fmpy's FMICallException (fmpy raises above Warning); -1
means no instance.  Messages go to stderr.  The process returns normally.
"""
from __future__ import annotations

import ctypes
import os
import sys
from pathlib import Path

from fmpy.fmi1 import FMICallException
from fmpy.fmi3 import (FMU3Slave, fmi3Float64, fmi3FMUState, fmi3IntermediateUpdateCallback,
                       fmi3LogMessageCallback, fmi3ValueReference)


def _log(env, status, category, message):
    print(f"[fmpy_host {status} {category.decode()}] {message.decode(errors='replace')}",
          file=sys.stderr)


def _vr(tok: str):
    """(value reference, element count) of a token VR or VR*N."""
    vr, _, n = tok.partition("*")
    return int(vr), int(n or 1)


def main(argv) -> int:
    dir_, model, token = argv[1:4]

    def load():
        return FMU3Slave(guid=token, unzipDirectory=dir_, modelIdentifier=model,
                         instanceName="fmpy_host")

    slave, loaded, live = load(), True, False
    cb = fmi3LogMessageCallback(_log)
    state = stale = None
    buf, start, last = b"", 0.0, 0.0
    bogus = fmi3FMUState(ctypes.addressof(ctypes.c_int(0)))
    res = os.path.join(dir_, "resources") + os.sep
    for line in sys.stdin:
        tok = line.split()
        if not tok:
            continue
        cmd, args = tok[0], tok[1:]
        values = ""
        try:
            s = 0
            if cmd in ("inst", "inst_guid", "inst_uri", "inst_em", "inst_me"):
                if not loaded:
                    slave, loaded = load(), True
                g = args[0] if cmd == "inst_guid" else token
                r = args[0] if cmd == "inst_uri" else res
                if cmd == "inst_me":
                    comp = slave.fmi3InstantiateModelExchange(
                        b"fmpy_host", g.encode(), r.encode(), False, True, None, cb)
                else:
                    comp = slave.fmi3InstantiateCoSimulation(
                        b"fmpy_host", g.encode(), r.encode(), False, True, cmd == "inst_em",
                        False, (fmi3ValueReference * 0)(), 0, None, cb,
                        fmi3IntermediateUpdateCallback())
                if comp:
                    slave.component, live = comp, True
                s = 0 if comp else 3
            elif cmd == "case":
                if live:
                    _end(slave)
                elif loaded:
                    slave.freeLibrary()
                slave, loaded, live = load(), True, False
                state = stale = None
                buf, start = b"", 0.0
                values = f" {args[0]}" if args else ""
                print(f"--- case{values}", file=sys.stderr, flush=True)
            elif not live and cmd not in ("mangle", "load"):
                s = -1
            elif cmd == "setup":
                start = float(args[0])
            elif cmd == "enter":
                slave.enterInitializationMode(startTime=start)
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
                ev, _, _, last = slave.doStep(float(args[0]), float(args[1]))
                values = f" {int(ev)}"
            elif cmd in ("setr", "seti", "setb"):
                vr, n = _vr(args[0])
                x = float(args[1]) if cmd == "setr" else int(args[1])
                set_ = {"setr": slave.setFloat64, "seti": slave.setInt32,
                        "setb": lambda v, xs: slave.setBoolean(v, [bool(y) for y in xs])}[cmd]
                set_([vr], [x] * n)
            elif cmd in ("getr", "geti", "getb"):
                vrs = [_vr(a) for a in args]
                get = {"getr": slave.getFloat64, "geti": slave.getInt32,
                       "getb": slave.getBoolean}[cmd]
                vals = get([v for v, _ in vrs], nValues=sum(n for _, n in vrs))
                values = "".join(f" {float(v)!r}" if cmd == "getr" else f" {int(v)}"
                                 for v in vals)
            elif cmd == "getf32":
                vr, n = _vr(args[0])
                slave.getFloat32([vr], nValues=n)
            elif cmd == "gets":
                if state is None:
                    state = slave.getFMUState()
                else:
                    slave.fmi3GetFMUState(slave.component, ctypes.byref(state))
            elif cmd == "sets":
                slave.setFMUState(state if state is not None else fmi3FMUState())
            elif cmd == "frees":
                stale = fmi3FMUState(state.value if state is not None else None)
                slave.freeFMUState(state if state is not None else fmi3FMUState())
                state = None
            elif cmd == "frees_stale":
                slave.freeFMUState(fmi3FMUState(stale.value if stale is not None else None))
            elif cmd == "sets_bogus":
                slave.setFMUState(bogus)
            elif cmd == "frees_bogus":
                slave.freeFMUState(fmi3FMUState(bogus.value))
            elif cmd == "ser":
                buf = slave.serializeFMUState(state if state is not None else fmi3FMUState())
            elif cmd == "deser":
                state = slave.deserializeFMUState(buf, state)
            elif cmd == "mangle":
                buf = _mangle(buf, args)
            elif cmd == "save":
                Path(args[0]).write_bytes(buf)
            elif cmd == "load":
                buf = Path(args[0]).read_bytes()
            elif cmd == "rstatus":
                values = f" {last!r}"
            elif cmd == "event":
                slave.enterEventMode()
            elif cmd == "stepmode":
                slave.enterStepMode()
            elif cmd == "update":
                r = slave.updateDiscreteStates()
                values = f" {r[5]!r}" if r[4] else " -1.0"
            elif cmd == "setclock":
                vr, _ = _vr(args[0])
                slave.setClock([vr], [True])
            elif cmd == "interval":
                vr, _ = _vr(args[0])
                iv = (fmi3Float64 * 1)()
                q = (ctypes.c_int * 1)()
                slave.fmi3GetIntervalDecimal(slave.component, (fmi3ValueReference * 1)(vr),
                                             1, iv, q)
                values = f" {iv[0]!r} {q[0]}"
            elif cmd == "config":
                slave.enterConfigurationMode()
            else:
                print(f"unknown command {cmd}", file=sys.stderr)
                return 1
        except FMICallException as exc:
            s = int(exc.status)
        print(f"{cmd} {s}{values}", flush=True)
    if live:
        _end(slave)
    return 0


def _mangle(buf: bytes, args) -> bytes:
    """The buffer damaged as fmi3_host.c's mangle does."""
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
        import struct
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


def _end(slave):
    """fmi3Terminate (its status ignored) and fmi3FreeInstance."""
    try:
        slave.terminate()
    except FMICallException:
        pass
    slave.freeInstance()


if __name__ == "__main__":
    sys.exit(main(sys.argv))
