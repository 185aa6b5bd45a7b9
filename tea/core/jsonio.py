"""JSON files: atomic writes, and reads whose every failure names the file (and line and column).

Reads are bounded: only a regular file is opened (a FIFO or a device named ``info.json`` is an error, never a hang),
its size may be capped (``max_bytes``), and nesting deeper than ``max_depth`` is an error, never a RecursionError.
"""

from __future__ import annotations

import json
import os
import stat
from pathlib import Path
from typing import Any, Callable

from tea.core.atomic import write_text_atomic
from tea.core.secrets import scrub


def atomic_write_text(path: Path, text: str) -> None:
    """Write via a temp file + rename so a crash never leaves half a file. Every text that goes to disk this way
    passes the one redaction path (``tea.core.secrets.scrub``)."""
    write_text_atomic(path, scrub(text))


def atomic_write_json(path: Path, obj: Any, indent: int | None = 2) -> None:
    atomic_write_text(path, json.dumps(obj, indent=indent, ensure_ascii=False) + "\n")


def records_json(records: list[Any]) -> str:
    """A JSON array with one compact record per line: as readable as ``indent=2`` for per-tick files, and written by
    the C encoder (``indent`` switches ``json`` to its pure-Python one: ~40 ms per episode's log and predictions)."""
    if not records:
        return "[]\n"
    return "[\n" + ",\n".join("  " + json.dumps(r, ensure_ascii=False) for r in records) + "\n]\n"


def atomic_write_records(path: Path, records: list[Any]) -> None:
    atomic_write_text(path, records_json(records))


DEFAULT_MAX_DEPTH = 64  # far above any file tea reads (label.json: 3), far below the interpreter's recursion limit


def read_regular_bytes(path: Path, max_bytes: int | None = None) -> bytes:
    """A regular file's bytes. Raises OSError for a missing file, IsADirectoryError for a folder, and ValueError
    (with the reason) for anything else that is not a regular file or is larger than ``max_bytes``."""
    # O_NONBLOCK: opening a FIFO without a writer returns at once instead of waiting for one
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise IsADirectoryError(path)
        if not stat.S_ISREG(st.st_mode):
            raise ValueError("not a regular file (a FIFO, socket or device): not read")
        if max_bytes is not None and st.st_size > max_bytes:
            raise ValueError(f"file of {st.st_size:,} bytes is larger than the limit of {max_bytes:,} bytes: not read")
        with os.fdopen(os.dup(fd), "rb") as f:
            data = f.read() if max_bytes is None else f.read(max_bytes + 1)
        if max_bytes is not None and len(data) > max_bytes:
            raise ValueError(f"file is larger than the limit of {max_bytes:,} bytes: not read")
        return data
    finally:
        os.close(fd)


def json_depth_exceeds(obj: Any, max_depth: int) -> bool:
    """Is ``obj`` nested deeper than ``max_depth`` lists/objects? Iterative: safe on any depth."""
    stack = [(obj, 1)]
    while stack:
        o, d = stack.pop()
        if isinstance(o, (list, dict)):
            if d > max_depth:
                return True
            stack.extend((v, d + 1) for v in (o.values() if isinstance(o, dict) else o))
    return False


def read_text(path: Path | str, error: Callable[[Path, str], Exception] = lambda p, r: ValueError(f"{p}: {r}"),
              max_bytes: int | None = None, encoding: str = "utf-8", kind: str = "a file") -> str:
    """A regular file's text; a failure raises ``error(path, reason)``: missing, a folder (``kind`` says what was
    expected), unreadable, over ``max_bytes``, not text in ``encoding``."""
    path = Path(path)
    try:
        return read_regular_bytes(path, max_bytes).decode(encoding)
    except FileNotFoundError:
        raise error(path, "missing file") from None
    except IsADirectoryError:
        raise error(path, f"is a folder, expected {kind}") from None
    except UnicodeDecodeError as e:
        raise error(path, f"not UTF-8 text (byte {e.start})") from None
    except ValueError as e:
        raise error(path, str(e)) from None
    except OSError as e:
        raise error(path, f"unreadable: {e.strerror or e}") from None


def read_json(
    path: Path | str,
    error: Callable[[Path, str], Exception] = lambda p, r: ValueError(f"{p}: {r}"),
    max_bytes: int | None = None,
    max_depth: int = DEFAULT_MAX_DEPTH,
) -> Any:
    """Parse a JSON file; a failure raises ``error(path, reason)``: a missing, unreadable or non-regular file, one
    over ``max_bytes``, text that is not UTF-8 or not JSON, nesting deeper than ``max_depth``."""
    path = Path(path)
    text = read_text(path, error, max_bytes, kind="a JSON file")
    try:
        obj = json.loads(text)
    except json.JSONDecodeError as e:
        raise error(path, f"invalid JSON at line {e.lineno} column {e.colno}: {e.msg}") from None
    except RecursionError:
        raise error(path, f"JSON nested deeper than {max_depth} levels: not read") from None
    if json_depth_exceeds(obj, max_depth):
        raise error(path, f"JSON nested deeper than {max_depth} levels: not read")
    return obj
