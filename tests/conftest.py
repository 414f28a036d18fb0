import numpy as np
import pytest

from flexarm import ArmParams, FlexibleArm, Plant


@pytest.fixture(scope="session")
def arm():
    """The paper's arm (section 6) with the default hub-2 inertia split."""
    return FlexibleArm(ArmParams())


@pytest.fixture(scope="session")
def plant(arm):
    return Plant(arm)


def random_states(arm, count, seed=0, defl=0.1):
    """Random (q, dq) pairs over the workspace, deflections up to +-defl m."""
    rng = np.random.default_rng(seed)
    for _ in range(count):
        q = np.r_[rng.uniform(-np.pi, np.pi, 2), rng.uniform(-defl, defl, arm.n_delta)]
        dq = np.r_[rng.uniform(-3, 3, 2), rng.uniform(-1, 1, arm.n_delta)]
        yield q, dq


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory):
    """Both FMUs, built once per session in a subprocess (as a user would)."""
    import subprocess
    import sys
    from pathlib import Path

    out = tmp_path_factory.mktemp("fmus")
    root = Path(__file__).resolve().parents[1]
    res = subprocess.run([sys.executable, str(root / "build_fmus.py"), "--out", str(out)],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    return out


@pytest.fixture(scope="session")
def plant_fmu(fmu_dir):
    return str(fmu_dir / "FlexArmPlant.fmu")


@pytest.fixture(scope="session")
def controller_fmu(fmu_dir):
    return str(fmu_dir / "CompositeController.fmu")


def pytest_sessionfinish(session, exitstatus):
    session.config._flexarm_exitstatus = int(exitstatus)


def pytest_unconfigure(config):
    """Leave without C-level exit handlers: this process loads pythonfmu 0.7 FMUs, whose
    library destructor touches freed memory at exit and now and then aborts a process
    whose tests all passed (see orchestrator/__main__.py).  Pytest has finished and
    reported by now."""
    import os
    import sys

    status = getattr(config, "_flexarm_exitstatus", None)
    if status is not None:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(status)
