"""Values of FMI variables as the command line gives them, and the error of a run that
cannot be set up; light (no fmpy), for the commands that only validate or list."""
from __future__ import annotations

__all__ = ["SimulationError", "parse_value"]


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
