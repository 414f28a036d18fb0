"""A short run of benchmarks/stress_fmi.py: load-run-exit processes of both FMUs in the
C host and in fmpy all exit 0, and instantiate/free cycles neither grow sys.path nor
the Python heap (the full run: 500 processes and 500 cycles, reported in the README)."""
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[1]
#: the Python heap's growth per instantiate/free cycle [B] the short run must stay
#: below: 60 cycles, measured over the last 30, give 707 B (plant) and 364 B
#: (controller) here, so this is within 1.5x of the measurement; the README's +18 B,
#: +32 B are for 500 cycles, which this run does not repeat
HEAP_PER_CYCLE_B = 1024.0


@pytest.mark.skipif(shutil.which("cc") is None, reason="needs a C compiler")
def test_short_stress_run(fmu_dir):
    res = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "stress_fmi.py"),
                          "--processes", "3", "--cycles", "60", "--fmu-dir", str(fmu_dir)],
                         capture_output=True, text=True, timeout=600)
    print(res.stdout)
    assert res.returncode == 0, res.stdout + res.stderr
    rows = [ln.split() for ln in res.stdout.splitlines() if ln.startswith(("FlexArm", "Composite"))]
    assert len(rows) == 6                      # 2 FMUs x 2 hosts, then 2 cycle rows
    assert all(r[-1] == "0" for r in rows[:4])  # no non-zero exit
    # the cycle rows: name, cycles, RSS before KB, after KB, per cycle KB, heap B, sys.path
    heap = {r[0]: float(r[8]) for r in rows[4:]}
    print("Python heap per cycle [B]:", heap)
    assert all(r[9] == "B" and r[10] == "0" for r in rows[4:]), rows[4:]
    assert max(heap.values()) < HEAP_PER_CYCLE_B, heap


def test_stress_script_refuses_bad_numbers():
    res = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "stress_fmi.py"),
                          "--jobs", "0"], capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1
