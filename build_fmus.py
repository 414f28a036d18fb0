"""Build the two FMI 2.0 co-simulation FMUs.

    python build_fmus.py [--out DIR]          # default DIR: dist/

writes DIR/FlexArmPlant.fmu and DIR/CompositeController.fmu (see flexarm_fmi.build: the
native FMI layer and the plant kernel are compiled with the system C compiler).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "dist"), help="output folder (default dist/)")
    args = ap.parse_args(argv)
    from flexarm_fmi.build import BuildError, build_fmus
    try:
        paths = build_fmus(Path(args.out), ROOT / "fmus")
    except BuildError as exc:
        print(f"build_fmus.py: {exc}", file=sys.stderr)
        return 2
    for f in paths:
        print(f)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
