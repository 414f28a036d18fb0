"""What the master's FMU instances of both editions share
(:class:`orchestrator.master.FmuInstance`, :class:`orchestrator.fmi3.FmuInstance3`)."""
from __future__ import annotations

import shutil

from fmpy.fmi1 import FMICallException

__all__ = ["Instance"]


class Instance:
    """An instantiated FMU of either edition: ``slave`` (fmpy's FMU2Slave or FMU3Slave),
    ``unzip_dir`` (its extracted folder), ``alive``."""

    def free(self) -> None:
        """Terminate (where the FMU's state allows it) and free the instance."""
        if self.alive:
            try:
                self.slave.terminate()
            except FMICallException:
                pass                     # e.g. after an Error status: freeing still works
            self.slave.freeInstance()
        self.alive = False
        shutil.rmtree(self.unzip_dir, ignore_errors=True)
