"""flexarm orchestrator: an fmpy master that runs the paper's case studies through the
FMUs, writes results and figures, and compares against in-process references."""
