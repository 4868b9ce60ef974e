import numpy as np
import pytest

from planner import DEFAULT_ARM


@pytest.fixture
def rng():
    return np.random.default_rng(20261214)


@pytest.fixture
def arm():
    return DEFAULT_ARM


def random_q(rng, n, arm=DEFAULT_ARM):
    """Uniform joint vectors inside the limits, ``(n, 6)``."""
    return rng.uniform(arm.q_min, arm.q_max, size=(n, 6))


def wrap(x):
    return np.pi - np.mod(np.pi - x, 2 * np.pi)
