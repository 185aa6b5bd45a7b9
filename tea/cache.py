"""Content-addressed disk caches: per-frame results (segments, classifications) and model replies.

In the open-loop A2A benchmark what the segmenter and classifier see does not depend on the agent, so their results
(and deterministic model replies) are reused across runs, ablations and sweeps.

Layout (``LogStore``): a cache folder holds append-only *logs* (``<host>-<pid>-<ns>.log``) of records

    b"TEA2" | name length (u8) | value length (u32) | crc32 of name + value (u32) | name | value

and each process keeps an in-memory index (name -> log, offset, length) built from every log on first use. Why logs,
not one file per entry: a full A2A run makes a few hundred thousand model calls, and a file each (a failed open per
miss, then open, write, close and rename per entry) cost about 1 ms of CPU per call plus millions of inodes on a
cluster file system; an append is one ``write``, a lookup a dict probe, a hit one ``pread``.

Concurrency: a process appends only to a log it holds an exclusive ``flock`` on (the lock dies with the process), so
logs never interleave and their number stays at the most writers ever alive at once (a new writer takes over an
unlocked log). Other processes' entries are picked up when a lookup misses, at most once per ``refresh_s``.
Crash safety: a record counts only if whole with a matching CRC; a process killed mid-append leaves a torn tail that
readers stop at and the log's next owner cuts off. Entries of the previous layout (``<name[:2]>/<name>`` files, one per
entry) are still read.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import socket
import struct
import sys
import threading
import time
import zlib
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)

MAGIC = b"TEA2"
_HEAD = struct.Struct("<4sBII")  # magic, name length, value length, crc32(name + value)
MAX_VALUE = (1 << 32) - 1
ROLL_BYTES = 1 << 34  # a log this long is left for a fresh one (16 GiB)
_CHUNK = 1 << 20  # index-building reads
_OFF_BITS = 40  # index value: log number << 80 | offset << 40 | length (offsets < 1 TiB)


def key_of(*parts: str | bytes) -> str:
    return key_hasher(*parts).hexdigest()


def key_hasher(*parts: str | bytes, base=None):
    """The sha256 object of ``key_of(*parts)``; with ``base`` (such an object, not changed) it continues from it:
    ``key_hasher(*b, base=key_hasher(*a)).hexdigest() == key_of(*a, *b)`` (keys sharing a prefix hash it once)."""
    h = hashlib.sha256() if base is None else base.copy()
    for p in parts:
        b = p.encode("utf-8") if isinstance(p, str) else p
        h.update(len(b).to_bytes(8, "little"))
        h.update(b)
    return h


def encode_record(name: str, value: bytes) -> bytes:
    n = name.encode("ascii")
    if not 0 < len(n) < 256 or len(value) > MAX_VALUE:
        raise ValueError(f"cache record: name of {len(n)} bytes (1-255) or value of {len(value)} bytes (< 4 GiB)")
    return b"".join((_HEAD.pack(MAGIC, len(n), len(value), zlib.crc32(value, zlib.crc32(n))), n, value))


def scan_records(buf: bytes | memoryview, base: int = 0, limit: int | None = None):
    """Yield (name, value offset, value length, record end) for each whole record at the start of ``buf``, a log's
    bytes from offset ``base``; ``limit``: the log's size (default: where ``buf`` ends; a value may run past ``buf``
    but not past ``limit``). Stops at the first incomplete or foreign record. CRCs are checked on read."""
    pos, end = 0, len(buf)
    limit = base + end if limit is None else limit
    head = _HEAD.size
    while pos + head <= end:
        magic, nlen, vlen, _ = _HEAD.unpack_from(buf, pos)
        if magic != MAGIC or nlen == 0:
            return
        vstart = pos + head + nlen
        if vstart > end or base + vstart + vlen > limit:
            return
        name = bytes(buf[pos + head:vstart]).decode("ascii", "replace")
        yield name, base + vstart, vlen, base + vstart + vlen
        pos = vstart + vlen


class _Log:
    __slots__ = ("no", "path", "fd", "parsed", "broken")

    def __init__(self, no: int, path: str):
        self.no, self.path, self.fd, self.parsed, self.broken = no, path, -1, 0, False


_FORK_GEN = 0  # bumped in a forked child: a store made before the fork must not append to its parent's log
_STORES: dict[str, "LogStore"] = {}
_STORES_LOCK = threading.Lock()


def _after_fork() -> None:
    global _FORK_GEN, _STORES_LOCK
    _FORK_GEN += 1
    _STORES_LOCK = threading.Lock()
    _STORES.clear()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_after_fork)


def store_for(folder: str | os.PathLike) -> "LogStore":
    """The process's one ``LogStore`` for ``folder`` (by real path: a symlinked cache shares its target's)."""
    real = os.path.realpath(os.fspath(folder))
    with _STORES_LOCK:
        s = _STORES.get(real)
        if s is None:
            s = _STORES[real] = LogStore(real)
        return s


class LogStore:
    """Name -> bytes, in append-only logs in ``folder`` (see the module doc). Thread-safe; use ``store_for``."""

    def __init__(self, folder: str | os.PathLike, refresh_s: float = 1.0):
        self.dir = os.fspath(folder)
        self.refresh_s = float(refresh_s)
        self.stats = {"corrupt": 0}
        self._lock = threading.RLock()
        self._index: dict[str, int] = {}
        self._logs: list[_Log] = []
        self._by_path: dict[str, _Log] = {}
        self._legacy: set[str] | None = None
        self._own: _Log | None = None
        self._own_gen = -1
        self._own_end = 0
        self._scanned = False
        self._scanned_at = 0.0

    # ------------------------------------------------------------------ reading
    def get(self, name: str) -> bytes | None:
        """The value stored under ``name``, or None (absent, or damaged: counted in ``stats['corrupt']``)."""
        return self.read(name)[0]

    def read(self, name: str) -> tuple[bytes | None, bool]:
        """(value or None, whether a stored record was damaged): ``get`` for callers that count damage apart."""
        if not self._scanned:
            self._first_look()
        where = self._index.get(name)
        if where is None:
            if time.monotonic() - self._scanned_at >= self.refresh_s:
                self._refresh()  # another process may have written it since
                where = self._index.get(name)
            if where is None:
                return self._get_legacy(name), False
        lg = self._logs[where >> (2 * _OFF_BITS)]
        off, n = (where >> _OFF_BITS) & ((1 << _OFF_BITS) - 1), where & ((1 << _OFF_BITS) - 1)
        nb = name.encode("ascii")
        head = off - len(nb) - _HEAD.size
        try:
            raw = os.pread(self._fd(lg), _HEAD.size + len(nb) + n, head)
            magic, nlen, vlen, crc = _HEAD.unpack_from(raw)
            value = raw[_HEAD.size + len(nb):]
            if magic != MAGIC or vlen != n or len(value) != n or raw[_HEAD.size:_HEAD.size + nlen] != nb \
                    or zlib.crc32(value, zlib.crc32(nb)) != crc:
                raise ValueError("record does not match its index entry or CRC")
        except (OSError, ValueError, struct.error) as exc:
            log.warning("cache %s: damaged entry %s in %s (%s); treating as a miss", self.dir, name,
                        os.path.basename(lg.path), exc)
            with self._lock:
                self.stats["corrupt"] += 1
                if self._index.get(name) == where:
                    del self._index[name]
            return None, True
        return value, False

    def __contains__(self, name: str) -> bool:
        if not self._scanned:
            self._first_look()
        return name in self._index or self._legacy_has(name)

    def names(self) -> list[str]:
        """Every name stored (logs and legacy files), after a fresh look at the folder."""
        self._refresh()
        legacy = self._legacy_names()
        return sorted(set(self._index) | legacy)

    def _fd(self, lg: _Log) -> int:
        if lg.fd < 0:
            with self._lock:
                if lg.fd < 0:
                    lg.fd = os.open(lg.path, os.O_RDONLY)
        return lg.fd

    def _first_look(self) -> None:
        with self._lock:  # threads arriving meanwhile wait for the whole index, not a part of it
            if not self._scanned:
                self._refresh()

    def _refresh(self) -> None:
        """Index records appended to any log since the last look (new logs included)."""
        with self._lock:
            try:
                self._scan_logs()
            finally:
                self._scanned_at = time.monotonic()
                self._scanned = True

    def _scan_logs(self) -> None:
        try:
            names = [e.name for e in os.scandir(self.dir) if e.name.endswith(".log")]
        except OSError:
            return
        for fname in sorted(names):
            path = os.path.join(self.dir, fname)
            lg = self._by_path.get(path)
            if lg is None:
                lg = _Log(len(self._logs), path)
                self._logs.append(lg)
                self._by_path[path] = lg
            if lg is not self._own:
                self._index_log(lg)

    def _index_log(self, lg: _Log) -> None:
        if lg.broken:
            return
        try:
            fd = self._fd(lg)
            size = os.fstat(fd).st_size
            while lg.parsed < size:
                buf = os.pread(fd, min(_CHUNK, size - lg.parsed), lg.parsed)
                before = lg.parsed
                for name, voff, vlen, rend in scan_records(buf, lg.parsed, size):
                    self._index[name] = (lg.no << (2 * _OFF_BITS)) | (voff << _OFF_BITS) | vlen
                    lg.parsed = rend
                if lg.parsed == before:  # no whole record here: a torn tail (or one being written), or junk
                    if len(buf) >= 5 and (buf[:4] != MAGIC or buf[4] == 0):
                        log.warning("cache %s: %s is damaged at byte %d; its later entries are ignored", self.dir,
                                    os.path.basename(lg.path), lg.parsed)
                        lg.broken = True
                    break
        except OSError as exc:
            log.warning("cache %s: cannot read %s (%s)", self.dir, os.path.basename(lg.path), exc)

    # ------------------------------------------------------------------ the previous layout (a file per entry)
    def _legacy_names(self) -> set[str]:
        if self._legacy is None:
            found: set[str] = set()
            try:
                for d in os.scandir(self.dir):
                    if len(d.name) == 2 and d.is_dir():
                        found.update(e.name for e in os.scandir(d.path) if not e.name.startswith("."))
            except OSError:
                pass
            self._legacy = found
        return self._legacy

    def _legacy_has(self, name: str) -> bool:
        return name in self._legacy_names()

    def _get_legacy(self, name: str) -> bytes | None:
        if not self._legacy_has(name):
            return None
        try:
            return Path(self.dir, name[:2], name).read_bytes()
        except OSError:
            return None

    # ------------------------------------------------------------------ writing
    def put(self, name: str, value: bytes) -> None:
        """Append ``value`` under ``name`` (a later put of the same name wins). Raises OSError (disk full, read-only
        folder); a failed append never damages what is stored."""
        rec = encode_record(name, value)
        with self._lock:
            if not self._scanned:
                self._refresh()  # (the lock is re-entrant)
            lg = self._own_log()
            start = self._own_end
            try:
                view = memoryview(rec)
                while view:
                    view = view[os.write(lg.fd, view):]
            except OSError:
                self._abandon_own()  # a partial record may be on disk: this log ends there, the next put opens another
                raise
            self._own_end = start + len(rec)
            lg.parsed = self._own_end
            voff = start + len(rec) - len(value)
            self._index[name] = (lg.no << (2 * _OFF_BITS)) | (voff << _OFF_BITS) | len(value)
            if self._own_end >= ROLL_BYTES:
                self._abandon_own()

    def _abandon_own(self) -> None:
        if self._own is not None:
            lg, self._own = self._own, None
            lg.broken = True  # never re-indexed or taken over by this process
            try:
                os.close(lg.fd)  # releases its lock
            except OSError:
                pass
            lg.fd = -1

    def _own_log(self) -> _Log:
        if self._own is not None and self._own_gen == _FORK_GEN:
            return self._own
        if self._own is not None:  # made before a fork: the parent owns that log (and its lock); leave its fd alone
            self._own.fd = -1
            self._own = None
        import fcntl

        os.makedirs(self.dir, exist_ok=True)
        for lg in list(self._logs):  # take over a log no live process holds (its writer ended)
            if lg.broken:
                continue
            try:
                fd = os.open(lg.path, os.O_RDWR | os.O_APPEND)
            except OSError:
                continue
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                os.close(fd)
                continue
            self._index_log(lg)  # everything its last writer finished
            if lg.broken or os.fstat(fd).st_size >= ROLL_BYTES:
                os.close(fd)
                continue
            if os.fstat(fd).st_size > lg.parsed:
                os.ftruncate(fd, lg.parsed)  # the torn tail of a writer that died mid-append
            return self._claim(lg, fd)
        path = os.path.join(self.dir, f"{socket.gethostname()}-{os.getpid()}-{time.time_ns()}.log")
        fd = os.open(path, os.O_RDWR | os.O_APPEND | os.O_CREAT | os.O_EXCL, 0o644)
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        lg = _Log(len(self._logs), path)
        self._logs.append(lg)
        self._by_path[path] = lg
        return self._claim(lg, fd)

    def _claim(self, lg: _Log, fd: int) -> _Log:
        if lg.fd >= 0:
            os.close(lg.fd)
        lg.fd = fd  # reads of this log use the same descriptor (pread ignores O_APPEND)
        self._own, self._own_gen = lg, _FORK_GEN
        self._own_end = lg.parsed = os.fstat(fd).st_size
        return lg

    def close(self) -> None:
        """Close every descriptor (releases this process's log). The store still works afterwards (reopens)."""
        with self._lock:
            self._own = None
            for lg in self._logs:
                if lg.fd >= 0:
                    try:
                        os.close(lg.fd)
                    except OSError:
                        pass
                    lg.fd = -1


class DiskCache:
    """Named bytes/JSON entries in ``<root>/<namespace>`` (a ``LogStore``); ``enabled=False`` or no root: a no-op."""

    def __init__(self, root: str | Path | None, namespace: str, enabled: bool = True):
        self.enabled = bool(enabled and root)
        self.dir = Path(root) / namespace if root else None
        self.hits = 0
        self.misses = 0
        self._store: LogStore | None = None

    @property
    def store(self) -> LogStore:
        if self._store is None:
            assert self.dir is not None
            self._store = store_for(self.dir)
        return self._store

    def get_bytes(self, key: str, suffix: str = ".bin") -> bytes | None:
        if not self.enabled:
            return None
        data = self.store.get(key + suffix)
        if data is None:
            self.misses += 1
            return None
        self.hits += 1
        return data

    def put_bytes(self, key: str, data: bytes, suffix: str = ".bin") -> None:
        if not self.enabled:
            return
        try:
            self.store.put(key + suffix, data)
        except OSError as e:  # a full disk or a read-only cache costs speed, never the episode
            log.warning("cache %s: could not write %s: %s", self.dir, key + suffix, e)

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


def compact(folder: str | os.PathLike) -> tuple[int, int]:
    """Rewrite a cache folder as one log: every entry (logs and previous-layout files; one value per name), then
    remove the old logs and files. Refuses (RuntimeError) while a process holds one of its logs. -> (entries, files
    removed)."""
    import fcntl
    import shutil

    folder = os.path.realpath(os.fspath(folder))
    held = []
    try:
        for p in sorted(Path(folder).glob("*.log")):  # lock every log, so no writer can start meanwhile
            fd = os.open(p, os.O_RDWR)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                os.close(fd)
                raise RuntimeError(f"{p}: in use by a running process; compact the cache when no run uses it")
            held.append((p, fd))
        src = LogStore(folder)
        names = src.names()
        tmp = Path(folder) / f".compact-{os.getpid()}"
        shutil.rmtree(tmp, ignore_errors=True)
        out = LogStore(tmp)
        kept = 0
        for n in names:
            v = src.get(n)
            if v is not None:
                out.put(n, v)
                kept += 1
        out.close()
        src.close()
        new_logs = list(tmp.glob("*.log"))
        removed = 0
        for p, _ in held:
            p.unlink()
            removed += 1
        for d in Path(folder).iterdir():
            if len(d.name) == 2 and d.is_dir():
                removed += sum(1 for _ in d.iterdir())
                shutil.rmtree(d)
        for p in new_logs:
            os.replace(p, Path(folder) / p.name)
        tmp.rmdir()
        with _STORES_LOCK:
            _STORES.pop(folder, None)
        return kept, removed
    finally:
        for _, fd in held:
            os.close(fd)


def main(argv: list[str] | None = None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="python -m tea.cache", description="Maintain a tea cache folder.")
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("compact", help="rewrite each folder as one log (when no run uses it)")
    c.add_argument("folders", nargs="+", help="cache folders, e.g. .cache/tea/segments .cache/tea/replies")
    a = ap.parse_args(argv)
    for f in a.folders:
        if not os.path.isdir(f):
            print(f"{f}: not a folder", file=sys.stderr)
            return 2
        try:
            kept, removed = compact(f)
        except (RuntimeError, OSError) as exc:
            print(f"{f}: {exc}", file=sys.stderr)
            return 1
        print(f"{f}: {kept} entries in one log ({removed} old files removed)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
