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

from fmpy.fmi1 import FMICallException
from fmpy.fmi3 import (FMU3Slave, fmi3Float64, fmi3FMUState, fmi3IntermediateUpdateCallback,
                       fmi3LogMessageCallback, fmi3ValueReference)

from fmi_states import COMMANDS, WITHOUT_INSTANCE, FmuStates, end_instance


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
    states = FmuStates(3, fmi3FMUState)
    start, last = 0.0, 0.0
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
                    end_instance(slave)
                elif loaded:
                    slave.freeLibrary()
                slave, loaded, live = load(), True, False
                states.reset()
                start = 0.0
                values = f" {args[0]}" if args else ""
                print(f"--- case{values}", file=sys.stderr, flush=True)
            elif not live and cmd not in WITHOUT_INSTANCE:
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
            elif cmd in COMMANDS:
                states.run(slave, cmd, args)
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
        end_instance(slave)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
