"""One run folder, one writer: an OS-level lock on the folder, and a stale-temp cleanup that only touches the
leftovers of dead processes.

The lock is ``fcntl.flock`` on ``<folder>/.run.lock`` (released by the kernel when the holder dies, so a
``kill -9`` never leaves a stale lock). The holder writes its PID into the file, and a second process is refused
with that PID in the message. The lock file is left in place after release: deleting it would let two processes
lock two different files of the same name.

Temp names carry their owner's PID, so a cleanup can tell whose they are:
  ``.{episode}.tmp-{PID}-{TID}``  an episode folder being written (``tea.run``)
  ``.{name}.{PID}.{TID}.tmp``     an atomic text/JSON write (``tea.jsonio``)
  ``.{split}.tmp-{PID}``          a synthetic split being generated (``tea.data.synth``)
"""

from __future__ import annotations

import errno
import logging
import os
import re
import shutil
from pathlib import Path

from tea.errors import RunFolderBusy

log = logging.getLogger(__name__)

LOCK_NAME = ".run.lock"
_OWNER = (
    re.compile(r"^\..+\.tmp-(\d+)(?:-\d+)?$"),  # episode folders, generator folders
    re.compile(r"^\..+\.(\d+)\.\d+\.tmp$"),  # atomic writes
)


def owner_pid(name: str) -> int | None:
    """The PID embedded in a temp name, or None when the name is not one of ours."""
    for pat in _OWNER:
        m = pat.match(name)
        if m:
            return int(m.group(1))
    return None


def pid_alive(pid: int) -> bool:
    if pid <= 0:
        return False
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by someone else
        return True
    except OSError:
        return False
    return True


def stale_temps(folder: Path | str, depth: int = 1) -> list[Path]:
    """Temp files and folders under ``folder`` (its entries, and ``depth`` levels below) whose owner is dead."""
    out: list[Path] = []
    folder = Path(folder)
    try:
        entries = list(folder.iterdir())
    except OSError:
        return out
    for p in entries:
        pid = owner_pid(p.name)
        if pid is not None:
            if not pid_alive(pid):
                out.append(p)
            continue
        if depth > 0 and p.is_dir() and not p.name.startswith("."):
            out += stale_temps(p, depth - 1)
    return out


def remove_stale_temps(folder: Path | str, depth: int = 1) -> list[Path]:
    """Delete what ``stale_temps`` finds; returns what was removed. A live process's temps are never touched."""
    gone = []
    for p in stale_temps(folder, depth):
        try:
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p)
            else:
                p.unlink()
            gone.append(p)
        except FileNotFoundError:
            pass
        except OSError as e:
            log.warning("could not remove stale temp %s: %s", p, e)
    if gone:
        log.info("removed %d temp(s) of dead processes in %s", len(gone), folder)
    return gone


class RunLock:
    """Exclusive lock on a run folder (a context manager). ``acquire`` raises ``RunFolderBusy`` naming the
    holder's PID when another process has it."""

    def __init__(self, folder: Path | str):
        self.folder = Path(folder)
        self.path = self.folder / LOCK_NAME
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def holder(self) -> int | None:
        try:
            text = self.path.read_text().strip()
            return int(text) if text else None
        except (OSError, ValueError):
            return None

    def acquire(self) -> "RunLock":
        if self._fd is not None:
            return self
        try:
            import fcntl
        except ImportError:  # pragma: no cover - not POSIX: no OS lock; say so rather than pretend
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
        import fcntl

        try:
            os.ftruncate(self._fd, 0)
            fcntl.flock(self._fd, fcntl.LOCK_UN)
        finally:
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> "RunLock":
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()
