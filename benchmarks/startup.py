"""Start-up costs, each in fresh processes, best of N (noise only ever adds time).

    python benchmarks/startup.py [--repeat N] [--designed]

- ``import flexarm``; ``python -m orchestrator params`` (whole process, wall);
- the controller FMU under fmpy, default parameters: fmi2Instantiate ..
  fmi2ExitInitializationMode for the first instance of a process (the FMU's imports
  included) and for a second instance in the same process (what a sweep or a second
  run pays);
- with ``--designed``: the same with ``fast_gains = 4`` and m_p = 0.3 kg (the quick
  design at initialization), once.

Not a test: times depend on the machine.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_INIT = r"""
import sys, time
from orchestrator.master import FmuInstance
params = eval(sys.argv[2])
out = []
for k in range(2):
    t0 = time.perf_counter()
    fmu = FmuInstance(sys.argv[1], f"c{k}", [])
    fmu.set(params)
    fmu.slave.setupExperiment(startTime=0.0)
    fmu.slave.enterInitializationMode()
    fmu.slave.exitInitializationMode()
    out.append(time.perf_counter() - t0)
    fmu.free()
print(*out)
"""


def _wall(cmd) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True, cwd=ROOT)
    return time.perf_counter() - t0


def _init(fmu: str, params: dict):
    res = subprocess.run([sys.executable, "-c", _INIT, fmu, repr(params)], check=True,
                         capture_output=True, text=True, cwd=ROOT)
    return [float(x) for x in res.stdout.split()]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--designed", action="store_true")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    from orchestrator.cli import default_fmu_dir, ensure_fmus
    _, ctrl = ensure_fmus(default_fmu_dir(), quiet=True)
    py = sys.executable
    imp = min(_wall([py, "-c", "import flexarm"]) for _ in range(args.repeat))
    nothing = min(_wall([py, "-c", "pass"]) for _ in range(args.repeat))
    params = min(_wall([py, "-m", "orchestrator", "params"]) for _ in range(args.repeat))
    inits = [_init(str(ctrl), {}) for _ in range(args.repeat)]
    print(f"python -c pass                          {nothing * 1e3:8.0f} ms")
    print(f"python -c 'import flexarm'              {imp * 1e3:8.0f} ms")
    print(f"python -m orchestrator params           {params * 1e3:8.0f} ms")
    print(f"controller FMU, default: first instance {min(i[0] for i in inits) * 1e3:8.0f} ms"
          f" (imports included)")
    print(f"controller FMU, default: second instance{min(i[1] for i in inits) * 1e3:8.0f} ms")
    if args.designed:
        t = _init(str(ctrl), {"fast_gains": 4, "m_p": 0.3})
        print(f"controller FMU, fast_gains = 4, m_p = 0.3: first {t[0]:.1f} s, second "
              f"{t[1]:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
