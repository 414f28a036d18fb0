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
import sys
from pathlib import Path

from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE,
                       fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2FMUstate)

from fmi_states import COMMANDS, WITHOUT_INSTANCE, FmuStates, end_instance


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
    states = FmuStates(2, fmi2FMUstate)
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
                    end_instance(slave)                     # loads one per FMU
                elif loaded:
                    slave.freeLibrary()
                slave, loaded, live = load(), True, False
                states.reset()
                values = f" {args[0]}" if args else ""
                print(f"--- case{values}", file=sys.stderr, flush=True)
            elif not live and cmd not in WITHOUT_INSTANCE:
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
            elif cmd in COMMANDS:
                states.run(slave, cmd, args)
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
        end_instance(slave)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
