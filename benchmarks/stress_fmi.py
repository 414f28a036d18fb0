"""Stress the FMUs' native layer: processes that load, run and exit, and
instantiate/free cycles in one process.

    python benchmarks/stress_fmi.py [--processes 500] [--cycles 500] [--jobs 2]

1. For each FMU and each host (the C host of tests/c_host, and a plain fmpy script),
   ``--processes`` processes each instantiate, initialize, take 100 steps, terminate, free
   and return normally.  Reported: how many exited non-zero (a crash at exit shows here).
2. In one fmpy process, ``--cycles`` load / instantiate / initialize / 10 steps / free /
   unload cycles of each FMU (fmpy's own pattern).  Reported: resident memory before and
   after (after 20 warm-up cycles) and per cycle (fmpy's own load/unload of a library
   accounts for about 2.3 KB a cycle), the growth of the Python heap per cycle over the
   second half of the cycles (tracemalloc), and the growth of sys.path.
Exit status 1 when a process failed, the Python heap grew by more than 1 KB a cycle, or
sys.path grew.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import zipfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
HOST_SRC = ROOT / "tests" / "c_host" / "fmi2_host.c"
SCRIPT = ROOT / "tests" / "fmi_script.py"
RUN = "inst\nsetup 0\nenter\nexit\n" + "".join(f"step {k * 1e-3!r} 0.001\n" for k in range(100)) \
    + "term\nfree\n"

_CYCLES = r'''
import gc, json, os, sys
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

def rss_kb():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") // 1024

path, n = sys.argv[1], int(sys.argv[2])
md = read_model_description(path)
unzip = extract(path)

def cycle():
    # fmpy's own pattern: load the library, instantiate, run, free (which unloads it)
    s = FMU2Slave(guid=md.guid, unzipDirectory=unzip,
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName="cycle")
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    for k in range(10):
        s.doStep(k * 1e-3, 1e-3)
    s.terminate()
    s.freeInstance()

import tracemalloc
for _ in range(20):
    cycle()
gc.collect()
m0, p0 = rss_kb(), len(sys.path)
tracemalloc.start()
for _ in range(n // 2):
    cycle()
gc.collect()
h_half = tracemalloc.get_traced_memory()[0]
for _ in range(n - n // 2):
    cycle()
gc.collect()
h_end = tracemalloc.get_traced_memory()[0]
print(json.dumps({"rss_before_kb": m0, "rss_after_kb": rss_kb(),
                  "heap_per_cycle_b": (h_end - h_half) / max(1, n - n // 2),
                  "sys_path_growth": len(sys.path) - p0}))
'''


def build_host(d: Path) -> str:
    import fmpy
    exe = d / "fmi2_host"
    subprocess.run(["cc", "-O1", "-I", str(Path(fmpy.__file__).parent / "c-code"),
                    str(HOST_SRC), "-o", str(exe), "-ldl", "-lm"], check=True)
    return str(exe)


def extract(fmu: Path, d: Path):
    from fmpy import read_model_description
    out = d / fmu.stem
    zipfile.ZipFile(fmu).extractall(out)
    md = read_model_description(str(fmu))
    return str(out), md.coSimulation.modelIdentifier, md.guid


def one_process(host: str, fmu) -> int:
    d, model, guid = fmu
    if host == "fmpy":
        cmd, env = [sys.executable, str(SCRIPT), d, model, guid], None
    else:
        cmd, env = [host, d, model, guid], {"PATH": "/usr/bin:/bin"}
    res = subprocess.run(cmd, input=RUN, capture_output=True, text=True, env=env,
                         timeout=120)
    ok = res.returncode == 0 and all(ln.split()[1] == "0" for ln in res.stdout.splitlines())
    return 0 if ok else (res.returncode or 1)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--processes", type=int, default=500)
    ap.add_argument("--cycles", type=int, default=500)
    ap.add_argument("--jobs", type=int, default=2, help="processes run at once")
    ap.add_argument("--fmu-dir", default=None, help="folder of the FMUs (default: build)")
    args = ap.parse_args(argv)
    if args.processes < 0 or args.cycles < 0 or args.jobs < 1:
        print("stress_fmi.py: --processes and --cycles must be >= 0, --jobs >= 1",
              file=sys.stderr)
        return 2
    failed = False
    with tempfile.TemporaryDirectory(prefix="flexarm_stress_") as td:
        td = Path(td)
        if args.fmu_dir:
            fmu_dir = Path(args.fmu_dir)
        else:
            from flexarm_fmi.build import build_fmus
            fmu_dir = td / "fmus"
            build_fmus(fmu_dir, ROOT / "fmus")
        host = build_host(td)
        print(f"{'FMU':<22}{'host':<8}{'processes':>10}{'non-zero exits':>16}")
        for name in ("FlexArmPlant", "CompositeController"):
            fmu = extract(fmu_dir / f"{name}.fmu", td / "x y#+é")
            for label, h in (("C", host), ("fmpy", "fmpy")):
                with ThreadPoolExecutor(args.jobs) as pool:
                    codes = list(pool.map(lambda _: one_process(h, fmu), range(args.processes)))
                bad = sum(c != 0 for c in codes)
                failed |= bad > 0
                print(f"{name:<22}{label:<8}{args.processes:>10}{bad:>16}"
                      + (f"   exit codes {sorted(set(c for c in codes if c))}" if bad else ""))
        if args.cycles:
            print(f"\n{'FMU':<22}{'cycles':>8}{'RSS before':>12}{'RSS after':>12}"
                  f"{'RSS/cycle':>11}{'heap/cycle':>12}{'sys.path growth':>17}")
            for name in ("FlexArmPlant", "CompositeController"):
                res = subprocess.run([sys.executable, "-c", _CYCLES,
                                      str(fmu_dir / f"{name}.fmu"), str(args.cycles)],
                                     capture_output=True, text=True, timeout=3600)
                if res.returncode != 0:
                    print(f"{name}: the cycle process failed ({res.returncode}):\n{res.stderr}")
                    failed = True
                    continue
                r = json.loads(res.stdout.strip().splitlines()[-1])
                per = (r["rss_after_kb"] - r["rss_before_kb"]) / args.cycles
                failed |= r["heap_per_cycle_b"] > 1024 or r["sys_path_growth"] != 0
                print(f"{name:<22}{args.cycles:>8}{r['rss_before_kb']:>9} KB"
                      f"{r['rss_after_kb']:>9} KB{per:>8.2f} KB{r['heap_per_cycle_b']:>10.1f} B"
                      f"{r['sys_path_growth']:>17}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
