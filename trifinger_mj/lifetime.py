"""No process outlives the command that launched it.

A command that starts others (the study, a sweep's `python -m trifinger_mj.train -m`) names itself in the
environment of the processes it starts (`mark_launcher`, `child_env`). A process started by it that calls
`stop_with_launcher` (a training job in joblib's worker, an evaluation, the sweep under a study) watches it,
and when the launcher dies, kill -9 included, stops as SIGTERM stops it: a training run checkpoints at the end
of its episode and exits. A worker of a process pool, which would then wait for its dead parent's next job,
exits too.

The watch polls the parent's pid. Linux's parent-death signal (prctl) would need no thread, but it fires when
the *thread* that forked the child ends, and joblib's pool replaces a stopped worker from a thread of its own.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import threading
import time
from collections.abc import Iterator

ENV = "TRIFINGER_MJ_LAUNCHER"  # host:pid of the process whose children stop when it dies
POLL_S = 0.5
EXIT_CODE = 143  # 128 + SIGTERM, as a run stopped by SIGTERM exits

_idle = threading.Event()  # no job is running in this process
_idle.set()
_watching = False


def mark_launcher() -> None:
    """The processes this one starts from now on stop when it dies (those that call stop_with_launcher)."""
    os.environ[ENV] = _this_process()


def child_env() -> dict[str, str]:
    """The environment for a process that is to stop when this one dies (if it calls stop_with_launcher)."""
    return {**os.environ, ENV: _this_process()}


def _this_process() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def stop_with_launcher() -> None:
    """If this process was started by a marked launcher, stop when the launcher dies (watched by a thread,
    started once per process). A process the launcher did not start itself (submitit's jobs, started by its
    own controller; a SLURM job on another node, which inherits the environment) is left alone."""
    global _watching
    host, _, pid = os.environ.get(ENV, "").rpartition(":")
    if _watching or host != socket.gethostname() or not pid.isdigit() or int(pid) == os.getpid():
        return
    launcher = int(pid)
    if os.getppid() != launcher and alive(launcher):
        return
    _watching = True
    threading.Thread(target=_watch, args=(launcher,), name="stop-with-launcher", daemon=True).start()


@contextlib.contextmanager
def job() -> Iterator[None]:
    """A job running in this process: when the launcher dies, the process exits once the job has stopped."""
    _idle.clear()
    try:
        yield
    finally:
        _idle.set()


def _watch(launcher: int) -> None:
    while os.getppid() == launcher:  # a dead parent's children are handed to init (or a subreaper)
        time.sleep(POLL_S)
    os.kill(os.getpid(), signal.SIGTERM)  # a training run checkpoints and stops; anything else ends here
    _idle.wait()
    os._exit(EXIT_CODE)  # a pool worker would otherwise wait for its dead parent's next job


def alive(pid: object) -> bool:
    """Whether a process with this pid exists (one of another user's counts); False for a non-pid."""
    if not isinstance(pid, int) or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
