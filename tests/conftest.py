import numpy as np
import pytest
import torch

import trifinger_mj  # noqa: F401  (registers the envs)

torch.set_num_threads(1)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(0)
