"""flexarm_fmi: the FMI 2.0 layer of the flexarm FMUs (no physics here).

- :mod:`.variables`: the description of one FMI variable (:class:`Var`), units;
- :mod:`.tables`: the variable tables of the two FMUs;
- :mod:`.convert`: their values to the models of :mod:`flexarm` (the one conversion,
  used by both FMUs and the orchestrator);
- :mod:`.slave`: the Python half of the native layer, base class of both slaves;
- ``fmi2native.c``: the native FMI 2.0 co-simulation layer (state machine, value access,
  FMU states, embedding of CPython);
- :mod:`.build`: builds the FMUs (modelDescription, native compile, packaging).
"""
