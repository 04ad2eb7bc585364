import numpy as np
import pytest
import torch as th

# The classifier is tiny: one thread is many times faster than several contending for two cores.
th.set_num_threads(1)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)
