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
