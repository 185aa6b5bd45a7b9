"""Temp files and folders named after their owner's PID, and a cleanup that only touches the leftovers of dead
processes (a ``kill -9`` leaves them; a live process's temps are never touched).

Temp names carry their owner's PID, so a cleanup can tell whose they are:
  ``.{episode}.tmp-{PID}-{TID}``  an episode folder being written (``tea.runtime.run_folder``)
  ``.{name}.{PID}.{TID}.tmp``     an atomic text/JSON write (``tea.core.jsonio``)
  ``.{split}.tmp-{PID}``          a synthetic split being generated (``tea.data.synth``)
"""

from __future__ import annotations

import logging
import os
import re
import shutil
from pathlib import Path

log = logging.getLogger(__name__)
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
