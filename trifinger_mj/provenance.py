"""What a run records about where it came from, beside its settings: the study registration it was launched
under, when it started, and the library versions its numbers depend on.

A study launches its runs with STUDY_ENV set to "<study name>@<registration>" (study.definition's hash of the
study file's registered content), so that every run's summary.json says under which registration it was
trained, and a report can tell runs made under its registration from runs made under an earlier one.
"""

from __future__ import annotations

import os
import platform
import time

import mujoco
import numpy as np
import torch

STUDY_ENV = "TRIFINGER_MJ_STUDY"


def launched_under() -> dict[str, str] | None:
    """The study and registration this process was launched under ({"study", "registration"}), or None."""
    value = os.environ.get(STUDY_ENV, "")
    study, sep, registration = value.rpartition("@")
    return {"study": study, "registration": registration} if sep and study and registration else None


def study_env(study: str, registration: str) -> dict[str, str]:
    """The environment entry a study sets for the runs it launches."""
    return {STUDY_ENV: f"{study}@{registration}"}


def utc_now() -> str:
    """This moment as an ISO 8601 UTC timestamp, to the second."""
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


def library_versions() -> dict[str, str]:
    """What a run's numbers depend on beyond its settings: the same seed on another MuJoCo or PyTorch
    build trains a run that agrees only to a few digits at first and then drifts apart."""
    return {"python": platform.python_version(), "mujoco": mujoco.__version__, "torch": torch.__version__,
            "numpy": np.__version__}
