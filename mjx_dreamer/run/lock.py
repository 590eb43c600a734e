"""An advisory lock on a run (or study) directory, held for the life of a training run,
an evaluation or a study on it (no jax).

The lock is ``flock`` on ``<dir>/.lock``, whose text is the holder's pid: the kernel
drops it when the holder ends, however it ends (a killed process leaves no stale lock),
and a second writer is refused at once with one line naming the holder.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import shutil

from mjx_dreamer.run.files import CheckpointError

LOCK = ".lock"


class Busy(CheckpointError):
    """Another process holds the directory's lock (one-line message)."""


@contextlib.contextmanager
def locked(folder: str, what: str = "run", enabled: bool = True):
    """Hold folder's lock for the block (creating folder if needed; a folder this call
    created and that holds nothing but the lock afterwards is removed on an error).
    enabled=False (the other processes of a multi-process job): no lock."""
    if not enabled:
        yield
        return
    created = not os.path.isdir(folder)
    os.makedirs(folder, exist_ok=True)
    fd = _acquire(folder, what)
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
    ok = False
    try:
        yield
        ok = True
    finally:
        os.close(fd)  # releases the lock
        if created and not ok and os.listdir(folder) == [LOCK]:
            shutil.rmtree(folder, ignore_errors=True)


def check_free(folder: str, what: str = "run") -> None:
    """Busy (one line naming the holder) if another process holds folder's lock; a
    check before anything else is read, not a hold (``locked`` takes the lock)."""
    if os.path.exists(os.path.join(folder, LOCK)):
        os.close(_acquire(folder, what))


def _acquire(folder: str, what: str) -> int:
    """An fd holding folder's lock, or Busy naming the process that holds it."""
    fd = os.open(os.path.join(folder, LOCK), os.O_RDWR | os.O_CREAT, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = os.pread(fd, 32, 0).decode("ascii", "replace").strip() or "?"
        os.close(fd)
        raise Busy(
            f"{folder} is in use by process {holder} (a training run, evaluation or "
            f"study on it), and a {what} needs it alone: wait until that process "
            "ends, or stop it"
        ) from None
    return fd
