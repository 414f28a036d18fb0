"""Size and start-up of a self-contained FMU against a plain one (the plant FMU).

    python benchmarks/self_contained.py [--repeat N]

Builds FlexArmPlant.fmu both ways into a temporary folder, prints the sizes of the
archives and of the unzipped FMUs, and the wall time of a fresh C-host process that
instantiates, initializes and takes one step (Python started by the FMU, numpy and
scipy imported: from the build environment for the plain FMU, from the FMU's resources
for the self-contained one), best of N, the two kinds interleaved.

Not a test: times depend on the machine.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _size(path: Path) -> float:
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file()) / 1e6


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    import fmpy
    from fmpy import read_model_description

    from flexarm_fmi.build import FMUS, _slave_scripts_dir, build_fmu

    with tempfile.TemporaryDirectory() as td:
        td = Path(td)
        host = td / "host"
        inc = Path(fmpy.__file__).parent / "c-code"
        subprocess.run(["cc", "-O1", "-I", str(inc), str(ROOT / "tests/c_host/fmi2_host.c"),
                        "-o", str(host), "-ldl", "-lm"], check=True)
        script = _slave_scripts_dir() / FMUS["FlexArmPlant"][0]
        kinds = {}
        for label, sc in (("plain", False), ("self-contained", True)):
            t0 = time.perf_counter()
            path = build_fmu("FlexArmPlant", script, td / label, self_contained=sc)
            build_s = time.perf_counter() - t0
            d = td / f"{label}-unzipped"
            zipfile.ZipFile(path).extractall(d)
            md = read_model_description(str(path))
            kinds[label] = (path, d, md.guid, build_s, [])
        env = {"PATH": "/usr/bin:/bin", "FLEXARM_PYTHONPATH": "/nonexistent"}
        for _ in range(args.repeat):
            for label, (path, d, guid, _, times) in kinds.items():
                e = env if label == "self-contained" else {"PATH": "/usr/bin:/bin"}
                t0 = time.perf_counter()
                res = subprocess.run([str(host), str(d), "FlexArmPlant", guid],
                                     input="inst\nsetup 0\nenter\nexit\nstep 0 0.01\n",
                                     capture_output=True, text=True, env=e)
                times.append(time.perf_counter() - t0)
                if res.returncode != 0 or "3" in res.stdout.split()[1::2]:
                    print(res.stdout, res.stderr, file=sys.stderr)
                    return 1
        print(f"{'FMU':<16}{'archive MB':>11}{'unzipped MB':>13}{'build s':>9}"
              f"{'C host: start to first step, best s':>38}")
        for label, (path, d, _, build_s, times) in kinds.items():
            print(f"{label:<16}{path.stat().st_size / 1e6:>11.1f}{_size(d):>13.1f}"
                  f"{build_s:>9.1f}{min(times):>38.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
