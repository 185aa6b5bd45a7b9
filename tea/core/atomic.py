"""Atomic text writes (temp file + rename), with no dependency on the rest of the package.

The bottom layer of ``tea.core.jsonio`` (which scrubs secrets before writing) and of ``tea.core.secrets.scrub_file`` (which
writes text it has just scrubbed): both need the same write, and neither may import the other.
"""

from __future__ import annotations

import os
import threading
from pathlib import Path


def temp_name(path: Path) -> Path:
    """``.NAME.PID.TID.tmp`` beside ``path``: unique per writer thread, and the owner's PID is in the name, so a
    start-up cleanup can tell a dead writer's leftover from a live one's file (``tea.core.temps.owner_pid``)."""
    return path.with_name(f".{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")


def write_text_atomic(path: Path | str, text: str) -> None:
    """Write ``text`` as it is via a temp file + rename, so a crash never leaves half a file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_name(path)
    try:
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
