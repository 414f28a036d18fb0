"""``run --animate`` with parameters off the defaults: the CLI in its own process (as a
user runs it) on the session's FMUs, the GIF drawn from the values the run was given."""
import os
import subprocess
import sys

import pytest
from PIL import Image

pytestmark = pytest.mark.integration


@pytest.mark.parametrize("override", [
    "arm.m_p=0.3",
    "plant.k_e=100",
    "plant.modes_per_link=3",
])
def test_animate_off_the_defaults(override, fmu_dir, tmp_path):
    """0.3 s of case 1 (preset fast gains, so no design runs): exit status 0 and an
    arm.gif with one frame per 0.05 s (0, 0.05, ..., 0.3 s)."""
    out = tmp_path / "out"
    env = dict(os.environ, FLEXARM_FMU_DIR=str(fmu_dir))
    res = subprocess.run([sys.executable, "-m", "orchestrator", "run", "case1", "--set", override,
                          "--set", "controller.fast_gains=1", "--t-end", "0.3", "--animate",
                          "--out", str(out)], capture_output=True, text=True, timeout=600,
                         env=env, cwd=tmp_path)
    assert res.returncode == 0, res.stdout + res.stderr
    with Image.open(out / "arm.gif") as im:
        assert im.format == "GIF" and im.n_frames == 7
