import numpy as np
import pytest

from spikeosc.robots import RobotModel


@pytest.fixture(scope="session")
def neurobot() -> RobotModel:
    return RobotModel.builtin("neurobot")


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)
