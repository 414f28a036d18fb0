"""Build the two co-simulation FMUs, as FMI 2.0 (the default) and/or FMI 3.0.

    python build_fmus.py [--out DIR] [--self-contained] [--fmi 2|3|both]   # DIR: dist/

writes DIR/FlexArmPlant.fmu and DIR/CompositeController.fmu (FMI 2.0) and, with --fmi 3
or both, DIR/fmi3/FlexArmPlant.fmu and DIR/fmi3/CompositeController.fmu (FMI 3.0), all
from the same variable tables and slaves (see flexarm_fmi.build: the native FMI layer
and the plant kernel are compiled with the system C compiler).
"""
from __future__ import annotations

import argparse
from pathlib import Path

ROOT = Path(__file__).resolve().parent


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "dist"), help="output folder (default dist/)")
    from orchestrator.cli import SELF_CONTAINED_HELP, build_into
    ap.add_argument("--self-contained", action="store_true", help=SELF_CONTAINED_HELP)
    ap.add_argument("--fmi", choices=("2", "3", "both"), default="2",
                    help="FMI edition: 2 (default, into DIR), 3 (into DIR/fmi3) or both")
    args = ap.parse_args(argv)
    return build_into(args.out, ROOT / "fmus", prog="build_fmus.py",
                      self_contained=args.self_contained, fmi=args.fmi)


if __name__ == "__main__":
    raise SystemExit(main())
