"""Values of FMI variables as the command line gives them, and the error of a run that
cannot be set up; light (no fmpy), for the commands that only validate or list."""
from __future__ import annotations

from flexarm.names import parse_value

__all__ = ["SimulationError", "parse_value", "settable_value"]


class SimulationError(RuntimeError):
    """A co-simulation that could not be set up (bad parameter name or value)."""


def settable_value(fmu, name: str, value):
    """(variable, value parsed for its type) of parameter or input ``name`` of ``fmu``
    (an instance of either edition: ``vars``, ``names``, ``name``); SimulationError with
    one line naming the FMU when it has no such variable or the value does not parse."""
    v = fmu.vars.get(name)
    if v is None or v.causality not in ("parameter", "input"):
        valid = ", ".join(fmu.names("parameter"))
        raise SimulationError(f"{fmu.name} has no parameter '{name}' (parameters: {valid})")
    try:
        return v, parse_value(v.type, name, value)
    except ValueError as exc:
        raise SimulationError(f"{fmu.name}.{exc}") from None
