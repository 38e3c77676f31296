"""Advisory file locks that name their holder: one process at a time trains a run.

A lock is `flock` on a small file holding the holder's host and pid (for messages only): the
kernel drops it when the process dies, however it dies, so there are no stale locks to judge
and a reused pid cannot keep one alive. The file stays; only the lock comes and goes. On
storage shared between machines it is as good as that filesystem's `flock`.
"""

from __future__ import annotations

import fcntl
import json
import os
import socket
from pathlib import Path


class FileLock:
    """An exclusive, non-blocking lock on `path` (created if missing)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self._fd: int | None = None

    def acquire(self) -> bool:
        """Take the lock; False (at once) when another open of the file holds it."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_CREAT | os.O_RDWR, 0o666)  # less the umask
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            return False
        os.ftruncate(fd, 0)
        os.write(fd, json.dumps({"host": socket.gethostname(), "pid": os.getpid()}).encode())
        self._fd = fd
        return True

    def release(self) -> None:
        if self._fd is not None:
            os.ftruncate(self._fd, 0)
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None


def holder(path: str | Path) -> str | None:
    """ "process N on HOST" while some process holds the lock on `path`, else None."""
    path = Path(path)
    try:
        fd = os.open(path, os.O_RDONLY)
    except FileNotFoundError:
        return None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            try:
                who = json.loads(os.pread(fd, 4096, 0) or b"{}")
                return f"process {int(who['pid'])} on {who['host']}"
            except (ValueError, KeyError, TypeError):
                return "another process"  # it has the lock but has not written its name yet
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    finally:
        os.close(fd)
