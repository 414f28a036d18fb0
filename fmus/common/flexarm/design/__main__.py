"""``python -m flexarm.design``: see :func:`flexarm.design.cli.main`."""
from .cli import main

raise SystemExit(main())
