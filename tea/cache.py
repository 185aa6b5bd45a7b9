"""A small content-addressed disk cache for per-frame results (segments, classifications).

In the open-loop A2A benchmark what the segmenter and classifier see does not depend on the agent, so their
results are reused across runs, ablations and sweeps. Entries are files named by a sha256 key, sharded by prefix,
written atomically (temp file + rename) so concurrent processes and a Ctrl-C never leave a torn entry; an entry
that fails to decode is treated as a miss.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)


def key_of(*parts: str | bytes) -> str:
    h = hashlib.sha256()
    for p in parts:
        b = p.encode("utf-8") if isinstance(p, str) else p
        h.update(len(b).to_bytes(8, "little"))
        h.update(b)
    return h.hexdigest()


def put_file(path: Path, data: bytes, known_dirs: set[Path]) -> None:
    """Write ``data`` to ``path`` atomically (a temp file beside it, ``tea.jsonio.temp_name``, then a
    rename), so a reader sees nothing or the whole entry. ``known_dirs`` holds folders known to exist (their
    mkdir is skipped); a folder removed under us (a cache cleared mid-run) is made again once. Raises OSError; the
    temp file is gone. Plain ``os`` calls (no file objects): one entry per model call, so it is on the hot path."""
    from tea.jsonio import temp_name

    parent = path.parent
    tmp = temp_name(path)
    try:
        if parent not in known_dirs:
            os.makedirs(parent, exist_ok=True)
            known_dirs.add(parent)
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        except FileNotFoundError:
            known_dirs.discard(parent)
            os.makedirs(parent, exist_ok=True)
            known_dirs.add(parent)
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        try:
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view):]
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


class DiskCache:
    def __init__(self, root: str | Path | None, namespace: str, enabled: bool = True):
        self.enabled = bool(enabled and root)
        self.dir = Path(root) / namespace if root else None
        self.hits = 0
        self.misses = 0
        self._dirs: set[Path] = set()  # shard folders known to exist (a put skips their mkdir)

    def _path(self, key: str, suffix: str) -> Path:
        assert self.dir is not None
        return self.dir / key[:2] / f"{key}{suffix}"

    def get_bytes(self, key: str, suffix: str = ".bin") -> bytes | None:
        if not self.enabled:
            return None
        try:
            data = self._path(key, suffix).read_bytes()
        except OSError:
            self.misses += 1
            return None
        self.hits += 1
        return data

    def put_bytes(self, key: str, data: bytes, suffix: str = ".bin") -> None:
        if not self.enabled:
            return
        p = self._path(key, suffix)
        try:
            put_file(p, data, self._dirs)
        except OSError as e:  # a full disk or a read-only cache costs speed, never the episode
            log.warning("cache %s: could not write %s: %s", self.dir, p.name, e)

    def get_json(self, key: str) -> Any | None:
        raw = self.get_bytes(key, ".json")
        if raw is None:
            return None
        try:
            return json.loads(raw.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError):
            self.hits -= 1
            self.misses += 1
            return None

    def put_json(self, key: str, obj: Any) -> None:
        self.put_bytes(key, json.dumps(obj, ensure_ascii=False).encode("utf-8"), ".json")

    def stats(self) -> dict[str, int]:
        return {"hits": self.hits, "misses": self.misses}
