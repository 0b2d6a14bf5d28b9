"""Fixtures and the test layers. Every test module is marked with one layer, and the suite runs them in this
order, so that a broken unit shows in the first minute:

- unit: pure functions and single objects, milliseconds to a second each (`pytest -m unit`, about a minute);
- integration: in-process training, resume and transfer on tiny budgets, seconds each;
- system: the command-line entry points, launchers, the study end to end and packaging, in processes.

Shared helpers (tiny configs, the CLI's tiny overrides, run-folder watchers) are in tests/helpers.py.
"""

import numpy as np
import pytest
import torch

import trifinger_mj  # noqa: F401  (registers the envs)

torch.set_num_threads(1)

LAYERS = ("unit", "integration", "system")


def layer_of(item: pytest.Item) -> str:
    """The test's layer: its own mark where it has one (a learning run in a unit module), else its module's."""
    for mark in item.iter_markers():
        if mark.name in LAYERS:
            return mark.name
    raise pytest.UsageError(f"{item.nodeid} has no layer: mark its module with pytestmark = pytest.mark.<one of "
                            f"{', '.join(LAYERS)}>")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    items.sort(key=lambda item: LAYERS.index(layer_of(item)))  # stable: file order within a layer


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(0)
