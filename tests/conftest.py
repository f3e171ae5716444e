import numpy as np
import pytest

from coolingtower_env import load_weather


@pytest.fixture(scope="session")
def weather():
    """The default Greensboro TMY3 minute weather of 2017 (cached by load_weather)."""
    return load_weather()


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
