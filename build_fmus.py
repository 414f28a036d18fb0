"""Build the two FMI 2.0 co-simulation FMUs.

    python build_fmus.py [--out DIR] [--self-contained]     # default DIR: dist/

writes DIR/FlexArmPlant.fmu and DIR/CompositeController.fmu (see flexarm_fmi.build: the
native FMI layer and the plant kernel are compiled with the system C compiler).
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
    args = ap.parse_args(argv)
    return build_into(args.out, ROOT / "fmus", prog="build_fmus.py",
                      self_contained=args.self_contained)


if __name__ == "__main__":
    raise SystemExit(main())
