import numpy as np
import pytest

from planner import DEFAULT_ARM


@pytest.fixture
def rng():
    return np.random.default_rng(20261214)


@pytest.fixture
def arm():
    return DEFAULT_ARM
