"""Fixtures and the test layers. Every test module is marked with one layer, and the suite runs them in this
order, so that a broken unit shows in the first minute:

- unit: pure functions and single objects, milliseconds to a second each (`pytest -m unit`, about a minute);
- integration: in-process training, resume and transfer on tiny budgets, seconds each;
- system: the command-line entry points, launchers, the study end to end and packaging, in processes.

Shared helpers (tiny configs, the CLI's tiny overrides, run-folder watchers) are in tests/helpers.py.
"""

import subprocess
import sys

import numpy as np
import pytest
import torch

import trifinger_mj  # noqa: F401  (registers the envs)
from trifinger_mj.paths import data_dir
from trifinger_mj.study.definition import load_study
from trifinger_mj.study.plan import build_plan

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


@pytest.fixture(scope="session")
def tiny_study(tmp_path_factory):
    """Study tiny (conf/study/tiny.yaml) run once end to end into runs/, results/ and docs/ of one folder, for
    the tests that read what a study leaves (and copy it before they change it). Returns the folder, the
    plan and the study's console output."""
    root = tmp_path_factory.mktemp("tiny")
    folders = [f"--{name}={root / name}" for name in ("runs", "results", "docs")]
    result = subprocess.run([sys.executable, "-m", "trifinger_mj.study", "tiny", *folders], capture_output=True,
                            text=True, timeout=900)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    plan = build_plan(load_study(data_dir("conf") / "study" / "tiny.yaml"), root / "runs", root / "results",
                      root / "docs")
    return root, plan, result.stdout
