"""One run folder, one writer: ``fcntl.flock`` on ``<folder>/.run.lock``, released by the kernel when the holder dies
(a ``kill -9`` never leaves a stale lock). The holder writes its PID into the file, and a second process is refused
with that PID in the message. The lock file stays after release: deleting it would let two processes lock two
different files of the same name. (Stale temps of dead processes: ``tea.core.temps``.)
"""

from __future__ import annotations

import errno
import logging
import os
from pathlib import Path

from tea.core.errors import RunFolderBusy

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX
    fcntl = None

log = logging.getLogger(__name__)

LOCK_NAME = ".run.lock"


class RunLock:
    """Exclusive lock on a run folder. ``acquire`` raises ``RunFolderBusy`` naming the holder's PID when another
    process has it."""

    def __init__(self, folder: Path | str):
        self.folder = Path(folder)
        self.path = self.folder / LOCK_NAME
        self._fd: int | None = None

    def holder(self) -> int | None:
        try:
            text = self.path.read_text().strip()
            return int(text) if text else None
        except (OSError, ValueError):
            return None

    def acquire(self) -> "RunLock":
        if self._fd is not None:
            return self
        if fcntl is None:  # pragma: no cover - not POSIX: no OS lock; say so rather than pretend
            log.warning("no fcntl on this platform: %s is not locked against a second process", self.folder)
            return self
        self.folder.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as e:
            os.close(fd)
            if e.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                pid = self.holder()
                who = f"process {pid}" if pid else "another process"
                raise RunFolderBusy(
                    f"{self.folder} is in use by {who} (lock {self.path}); wait for it to finish, stop it, or give "
                    "this run another name (name=...)"
                ) from None
            raise
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        os.fsync(fd)
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is None:
            return

        try:
            os.ftruncate(self._fd, 0)
            fcntl.flock(self._fd, fcntl.LOCK_UN)
        finally:
            os.close(self._fd)
            self._fd = None
