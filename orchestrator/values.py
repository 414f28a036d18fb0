"""Values of FMI variables as the command line gives them, and the error of a run that
cannot be set up; light (no fmpy), for the commands that only validate or list."""
from __future__ import annotations

from flexarm.names import parse_value

__all__ = ["SimulationError", "parse_value"]


class SimulationError(RuntimeError):
    """A co-simulation that could not be set up (bad parameter name or value)."""
