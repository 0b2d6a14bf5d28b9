"""Where the package's data lives: `assets/` (MJCF, intervention spaces) and `conf/` (Hydra configs); and the
check that an output folder can be made before a command writes anything.

Both sit at the repository's top level in a source or editable install and inside the package in a wheel.
"""

from __future__ import annotations

import tempfile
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


class FolderError(OSError):
    """A folder the launch would write into cannot be created or written."""


def check_creatable(folder: Path, name: str) -> None:
    """Raise FolderError if `folder` (named `name` in the message, e.g. out_dir) cannot be made or written
    in; creates nothing (a probe folder made in the nearest existing ancestor is removed at once)."""
    folder = Path(folder).absolute()
    existing = next(p for p in (folder, *folder.parents) if p.exists() or p == p.parent)
    if not existing.is_dir():
        raise FolderError(f"{name} {folder} cannot be created ({existing} is a file, not a folder)")
    try:
        Path(tempfile.mkdtemp(prefix=".write-check-", dir=existing)).rmdir()
    except OSError as err:
        what = "written in" if existing == folder else "created"
        raise FolderError(f"{name} {folder} cannot be {what} ({err.strerror or err})") from None
