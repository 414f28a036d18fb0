"""Build the two FMI 2.0 co-simulation FMUs.

    python build_fmus.py [--out DIR]          # default DIR: dist/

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
    args = ap.parse_args(argv)
    from orchestrator.cli import build_into
    return build_into(args.out, ROOT / "fmus", prog="build_fmus.py")


if __name__ == "__main__":
    raise SystemExit(main())
