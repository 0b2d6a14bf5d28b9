"""One training process per run folder: an exclusive lock on `run_dir/run.lock`.

The lock is the operating system's (``fcntl.flock``), held on an open file, so it goes with the process:
a run killed by kill -9 or a node failure leaves a file, never a lock, and the rerun takes it over. The
file says who holds it, for the message a second process gets.
"""

from __future__ import annotations

import fcntl
import os
import socket
import time
from pathlib import Path
from types import TracebackType


class RunFolderBusy(RuntimeError):
    """Another process is training in this run folder."""


class RunLock:
    def __init__(self, run_dir: str | Path) -> None:
        self.path = Path(run_dir) / "run.lock"
        self._file = None

    def __enter__(self) -> RunLock:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        file = open(self.path, "a+")
        try:
            fcntl.flock(file, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:  # held by another process (other errors, e.g. no lock support, propagate)
            file.seek(0)
            holder = file.read().strip() or "another process"
            file.close()
            raise RunFolderBusy(f"{self.path.parent} is in use by {holder}; wait for it to finish or stop it "
                                "(a killed process leaves no lock behind)") from None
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
