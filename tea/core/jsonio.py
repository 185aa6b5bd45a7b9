"""JSON files: atomic writes, and reads whose every failure names the file (and line and column)."""

from __future__ import annotations

import json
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


def read_json(path: Path | str, error: Callable[[Path, str], Exception] = lambda p, r: ValueError(f"{p}: {r}")) -> Any:
    """Parse a JSON file; a failure raises ``error(path, reason)``."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise error(path, "missing file") from None
    except IsADirectoryError:
        raise error(path, "is a folder, expected a JSON file") from None
    except UnicodeDecodeError as e:
        raise error(path, f"not UTF-8 text (byte {e.start})") from None
    except OSError as e:
        raise error(path, f"unreadable: {e.strerror or e}") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise error(path, f"invalid JSON at line {e.lineno} column {e.colno}: {e.msg}") from None
