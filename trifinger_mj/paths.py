"""Where the package's data lives: `assets/` (MJCF, intervention spaces) and `conf/` (Hydra configs).

Both sit at the repository's top level in a source or editable install and inside the package in a wheel.
"""

from __future__ import annotations

from pathlib import Path

_PACKAGE_DIR = Path(__file__).resolve().parent


def data_dir(name: str) -> Path:
    """The directory `name` ("assets" or "conf"), inside the package (wheel) or beside it (source tree)."""
    for candidate in (_PACKAGE_DIR / name, _PACKAGE_DIR.parent / name):
        if candidate.is_dir():
            return candidate
    raise FileNotFoundError(
        f"trifinger_mj data directory {name!r} not found in {_PACKAGE_DIR} or {_PACKAGE_DIR.parent}; "
        "reinstall the package (pip install -e .)"
    )


def asset(filename: str) -> Path:
    """Path of a file in assets/."""
    path = data_dir("assets") / filename
    if not path.is_file():
        raise FileNotFoundError(f"asset {filename!r} not found at {path}")
    return path
