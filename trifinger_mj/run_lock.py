"""One training process per run folder: an exclusive lock on `run_dir/run.lock`.

The lock is the operating system's (``fcntl.flock``), held on an open file, so it goes with the process:
a run killed by kill -9 or a node failure leaves a file, never a lock, and the rerun takes it over. The
file says who holds it, for the message a second process gets. `holder` asks without taking the lock: a
run counts as running exactly while its process holds it.
"""

from __future__ import annotations

import fcntl
import os
import socket
import time
from pathlib import Path
from types import TracebackType

TAKE_TRIES = 20  # over about 0.1 s: a holder() probe holds the lock for microseconds


class RunFolderBusy(RuntimeError):
    """Another process is training in this run folder."""


def busy(run_dir: str | Path, holder_line: str) -> RunFolderBusy:
    return RunFolderBusy(f"{run_dir} is in use by {holder_line}; it is still running: wait for it to finish or "
                         "stop it (a killed process leaves no lock behind)")


def holder(run_dir: str | Path) -> str | None:
    """Who is training in `run_dir` ("pid N on HOST since TIME"), or None if no process holds its lock.
    Creates and changes nothing."""
    try:
        file = open(Path(run_dir) / "run.lock")
    except (FileNotFoundError, NotADirectoryError):
        return None
    with file:
        try:
            fcntl.flock(file, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            return file.read().strip() or "another process"
        fcntl.flock(file, fcntl.LOCK_UN)
    return None


def check_free(run_dir: str | Path) -> None:
    """Raise RunFolderBusy if another process is training in `run_dir`."""
    line = holder(run_dir)
    if line is not None:
        raise busy(run_dir, line)


class RunLock:
    def __init__(self, run_dir: str | Path) -> None:
        self.path = Path(run_dir) / "run.lock"
        self._file = None

    def __enter__(self) -> RunLock:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        file = open(self.path, "a+")
        for attempt in range(TAKE_TRIES):
            try:
                fcntl.flock(file, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:  # held by another process (other errors, e.g. no lock support, propagate)
                if attempt == TAKE_TRIES - 1:
                    file.seek(0)
                    line = file.read().strip() or "another process"
                    file.close()
                    raise busy(self.path.parent, line) from None
                time.sleep(0.005)
        file.seek(0)
        file.truncate()
        file.write(f"pid {os.getpid()} on {socket.gethostname()} since {time.strftime('%Y-%m-%d %H:%M:%S')}\n")
        file.flush()
        self._file = file
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if self._file is not None:
            fcntl.flock(self._file, fcntl.LOCK_UN)
            self._file.close()
            self._file = None
