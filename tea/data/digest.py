"""Content digests of a split: what a run read, as SHA-256 of file bytes, per episode and for the whole selection
(docs/research.md, manifest.json's ``data``).

An episode's digest covers every file under its folder (relative path and bytes, in sorted order); the split's
covers the episode digests (in id order) and the root's own files. File hashes are cached by relative path, size
and mtime (``cache``); a file changed in place with both kept is missed, so ``tea-report verify`` hashes anew.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any, Iterable

from tea.core.jsonio import atomic_write_json

CHUNK = 1 << 20


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(CHUNK), b""):
            h.update(block)
    return h.hexdigest()


def _files(folder: Path) -> list[Path]:
    out = []
    for dirpath, dirnames, filenames in os.walk(folder):
        dirnames[:] = sorted(d for d in dirnames if not d.startswith("."))
        out += [Path(dirpath) / f for f in filenames if not f.startswith(".")]
    return sorted(out)


class _HashCache:
    def __init__(self, path: Path | None):
        self.path = path
        self.entries: dict[str, list[Any]] = {}
        self.dirty = False
        if path is not None and path.is_file():
            try:
                data = json.loads(path.read_text(encoding="utf-8"))
                self.entries = data if isinstance(data, dict) else {}
            except (OSError, ValueError):
                self.entries = {}

    def sha(self, root: Path, p: Path) -> str:
        st = p.stat()
        key = str(p.relative_to(root))
        hit = self.entries.get(key)
        if isinstance(hit, list) and len(hit) == 3 and hit[0] == st.st_size and hit[1] == st.st_mtime_ns:
            return str(hit[2])
        digest = file_sha256(p)
        self.entries[key] = [st.st_size, st.st_mtime_ns, digest]
        self.dirty = True
        return digest

    def save(self) -> None:
        if self.path is not None and self.dirty:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            atomic_write_json(self.path, self.entries)


def cache_file(cache_dir: Path | str, root: Path | str) -> Path:
    """Where the file hashes of the split at ``root`` are cached (one file per split folder)."""
    key = hashlib.sha256(str(Path(root).resolve()).encode()).hexdigest()[:16]
    return Path(cache_dir) / "digests" / f"{key}.json"


def split_digest(root: Path | str, ids: Iterable[str], cache: Path | None = None) -> dict[str, Any]:
    """The content digest of the episodes ``ids`` of the split at ``root`` (see the module's docstring)."""
    root = Path(root)
    hc = _HashCache(cache)
    episodes: dict[str, str] = {}
    n = 0
    for eid in sorted(set(ids)):
        h = hashlib.sha256()
        folder = root / eid
        for p in _files(folder) if folder.is_dir() else []:
            h.update(str(p.relative_to(folder)).encode() + b"\0" + hc.sha(root, p).encode() + b"\n")
            n += 1
        episodes[eid] = h.hexdigest()
    root_files = {p.name: hc.sha(root, p) for p in sorted(root.iterdir()) if p.is_file() and not p.name.startswith(".")}
    hc.save()
    total = hashlib.sha256()
    for eid, d in episodes.items():
        total.update(f"{eid}\0{d}\n".encode())
    for name, d in root_files.items():
        total.update(f"/{name}\0{d}\n".encode())
    return {"digest": total.hexdigest(), "episodes": episodes, "root_files": root_files, "files": n + len(root_files)}


__all__ = ["cache_file", "file_sha256", "split_digest"]
