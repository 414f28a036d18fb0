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


def test_stress_script_refuses_bad_numbers():
    res = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "stress_fmi.py"),
                          "--jobs", "0"], capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1
