import numpy as np
import pytest

from spikeosc.robots import RobotModel


@pytest.fixture(scope="session")
def neurobot() -> RobotModel:
    return RobotModel.builtin("neurobot")


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


# Seconds a console-script test waits for a command that runs closed-loop episodes: on a cold
# Numba cache the first run of each new combination of episode components compiles the engine's
# loop for it (1-5 min on the 2-core machine under load, then cached on disk), which a fresh CI
# clone meets in whichever test runs the combination first.
COLD_COMPILE_S = 1200
