"""Content-addressed disk caches: per-frame results (segments, classifications) and model replies.

In the open-loop A2A benchmark what the segmenter and classifier see does not depend on the agent, so their results
(and deterministic model replies) are reused across runs, ablations and sweeps.

Layout: one SQLite database per cache folder, ``<folder>/cache.sqlite3`` (``-wal`` / ``-shm`` files beside it while
in use), table ``entries(name, value, crc)``; e.g. ``.cache/tea/segments/cache.sqlite3``. WAL mode: readers never
wait for writers, several runs, shards and processes write at once (SQLite's own locking, ``busy_timeout``), and
each put is its own transaction, so a process killed mid-write leaves the entry either whole or absent. The CRC
column catches what SQLite does not check: a value's bytes damaged on disk (a miss, then rewritten).

A cache never stops a run: a file that is not a tea cache (foreign, damaged, truncated, a newer schema) makes every
lookup a miss, with one warning; a write that fails (disk full, read-only folder) turns writing off for that folder
for the rest of the process, with one warning, and its entries are still served. Older cache formats (append-only
``*.log`` files, a file per entry) are not read: a schema change misses once. ``python -m tea.core.cache`` has ``stats``,
``vacuum`` and ``clear``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import logging
import os
import sqlite3
import sys
import threading
import time
import weakref
import zlib
from contextlib import closing, suppress
from pathlib import Path
from typing import Any

from tea.core.digest import key_hasher, key_of  # noqa: F401 - the keys of these caches

log = logging.getLogger(__name__)

DB_NAME = "cache.sqlite3"
SCHEMA_VERSION = 1  # PRAGMA user_version: bump when the table changes (older databases are then emptied, once)
APP_ID = 0x74656163  # PRAGMA application_id "teac": tells our databases from other SQLite files
BUSY_S = 10.0  # how long a write waits for another process's transaction before being skipped


_STORES: dict[str, "Store"] = {}
_STORES_LOCK = threading.Lock()
_ALL: "weakref.WeakSet[Store]" = weakref.WeakSet()
_INHERITED: list[sqlite3.Connection] = []  # a forked child's copies of its parent's connections: never used or closed


def _after_fork() -> None:
    # SQLite forbids using a connection across fork, and closing the child's copy could disturb the parent's locks
    # and WAL: the child keeps it, unused, and opens its own. A lock held by another thread at the fork is replaced.
    global _STORES_LOCK
    _STORES_LOCK = threading.Lock()
    _STORES.clear()
    for s in list(_ALL):
        s._rlock, s._wlock = threading.Lock(), threading.Lock()
        _INHERITED.extend(c for c in (s._rconn, s._wconn) if c is not None)
        s._rconn = s._wconn = None


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_after_fork)


def store_for(folder: str | os.PathLike) -> "Store":
    """The process's one ``Store`` for ``folder`` (by real path: a symlinked cache shares its target's)."""
    real = os.path.realpath(os.fspath(folder))
    with _STORES_LOCK:
        s = _STORES.get(real)
        if s is None:
            s = _STORES[real] = Store(real)
        return s


_NETWORK_FS = ("nfs", "nfs4", "lustre", "cifs", "smb3", "smbfs", "gpfs", "beegfs", "ceph", "glusterfs", "fuse.sshfs")


NETWORK_FS_ENV = "TEA_CACHE_NETWORK_FS"  # 1: treat every cache folder as on a network file system, 0: as local


def _on_network_fs(path: str) -> bool:
    """Whether ``path`` lies on a network file system (from /proc/self/mountinfo; False where there is none), or
    what ``TEA_CACHE_NETWORK_FS`` (1 / 0) says: for a shared file system the mount table does not name (a FUSE
    mount, a container's bind mount of one), and for tests."""
    forced = os.environ.get(NETWORK_FS_ENV, "").strip().lower()
    if forced in ("1", "true", "yes", "on"):
        return True
    if forced in ("0", "false", "no", "off"):
        return False
    best, fstype = "", ""
    try:
        with open("/proc/self/mountinfo") as f:
            for line in f:
                left, _, right = line.partition(" - ")
                mnt = left.split()[4].replace("\\040", " ")
                if (path == mnt or path.startswith(mnt.rstrip("/") + "/")) and len(mnt) > len(best):
                    best, fstype = mnt, right.split()[0]
    except (OSError, IndexError):
        return False
    return fstype in _NETWORK_FS


def _code(exc: BaseException) -> str:
    return getattr(exc, "sqlite_errorname", "") or ""


_BUSY = ("SQLITE_BUSY", "SQLITE_LOCKED")
_DAMAGED = ("SQLITE_CORRUPT", "SQLITE_NOTADB")


def _ids(conn: sqlite3.Connection) -> tuple[int, int]:
    return conn.execute("PRAGMA application_id").fetchone()[0], conn.execute("PRAGMA user_version").fetchone()[0]


class Store:
    """Name -> bytes in ``<folder>/cache.sqlite3`` (see the module doc); use ``store_for``. Thread-safe: a process
    has two connections per folder, one for lookups and one for writes, each behind a lock (a lookup takes
    microseconds, and never waits for a write's commit). Never raises for I/O or database errors."""

    def __init__(self, folder: str | os.PathLike):
        self.dir = os.fspath(folder)
        self.path = os.path.join(self.dir, DB_NAME)
        self.stats = {"corrupt": 0, "skipped": 0}
        self.readable = True  # False: the file is not a usable tea cache; every lookup a miss
        self.writable = True  # False after a failed write (disk full, read-only): puts are dropped
        self._rlock, self._wlock = threading.Lock(), threading.Lock()
        self._rconn: sqlite3.Connection | None = None
        self._wconn: sqlite3.Connection | None = None
        _ALL.add(self)

    def __reduce__(self):  # a spawned worker opens its own connections
        return store_for, (self.dir,)

    # ------------------------------------------------------------------ connections
    def _open(self, write: bool) -> sqlite3.Connection | None:
        """A new checked connection; None when there is no database (yet) or it is not usable. ``write``: make the
        folder and the database if missing."""
        if not write:
            if not os.path.exists(self.path):
                return None  # nothing written yet: a lookup makes no folder or file
            if not os.access(self.dir, os.W_OK):
                return self._open_immutable()
        else:
            os.makedirs(self.dir, exist_ok=True)
        conn = sqlite3.connect(self.path, timeout=BUSY_S, isolation_level=None, check_same_thread=False)
        try:
            if not self._schema_ok(conn, write):  # first: a file that is not ours is left exactly as it is
                conn.close()
                return None
            conn.execute("PRAGMA synchronous=NORMAL")  # WAL + NORMAL: atomic commits; only power loss can undo the last
            if write and _on_network_fs(os.path.realpath(self.dir)) and \
                    conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal":  # made on one host (or copied)
                try:
                    self._set_journal(conn)
                except sqlite3.OperationalError as exc:  # another process has it open: it stays in WAL mode
                    log.warning("cache %s: on a network file system but in WAL mode, which needs one host; switching "
                                "to the rollback journal failed (%s); a run that opens it while no other process uses "
                                "it switches it", self.dir, exc)
        except BaseException:
            conn.close()
            raise
        return conn

    def _open_immutable(self) -> sqlite3.Connection:
        # A folder nobody can write (a read-only mount): WAL's -shm file cannot be made there, so the database is
        # opened as immutable, which is what it is (a foreign file raises: the caller makes the store unusable).
        self.writable = False
        return _open_checked(f"{Path(self.path).resolve().as_uri()}?immutable=1", uri=True, check_same_thread=False)

    def _schema_ok(self, conn: sqlite3.Connection, write: bool) -> bool:
        conn.execute("BEGIN")  # one snapshot: another process may be setting the database up right now
        try:
            app, ver = _ids(conn)
            tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        finally:
            conn.execute("COMMIT")
        if app == APP_ID and ver == SCHEMA_VERSION:
            return True
        ours_older = app == APP_ID and ver < SCHEMA_VERSION
        if not (ours_older or (app == 0 and not tables)):
            self._unusable(f"not a tea cache of schema {SCHEMA_VERSION} (application_id {app:#x}, version {ver}, "
                           f"tables {sorted(tables)})")
            return False
        if not write:
            return False  # an empty database another process is setting up, or an old one: a miss for now
        conn.execute("BEGIN IMMEDIATE")  # one process sets it up; the others then see its schema
        try:
            made = _ids(conn) != (APP_ID, SCHEMA_VERSION)
            if made:
                conn.execute("DROP TABLE IF EXISTS entries")  # an older schema: a cache, so it misses once
                conn.execute("CREATE TABLE entries (name TEXT PRIMARY KEY, value BLOB NOT NULL, crc INTEGER NOT NULL)")
                conn.execute(f"PRAGMA application_id = {APP_ID}")
                conn.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
            conn.execute("COMMIT")
        except BaseException:
            conn.execute("ROLLBACK")
            raise
        if made:
            self._set_journal(conn)
        return True

    def _set_journal(self, conn: sqlite3.Connection) -> None:
        """The journal mode, set once by the process that made the database (it is kept in the file). WAL needs
        memory shared by every process using the file, so one host: on a network file system the rollback journal
        (fcntl locks) is SQLite's way for several hosts. Changing it needs the file to itself, and SQLite answers
        busy at once rather than waiting, so this waits here while others read the new, empty database."""
        mode = "DELETE" if _on_network_fs(os.path.realpath(self.dir)) else "WAL"
        deadline = time.monotonic() + BUSY_S
        while True:
            try:
                conn.execute(f"PRAGMA journal_mode={mode}")
                return
            except sqlite3.OperationalError as exc:
                if _code(exc) not in _BUSY or time.monotonic() > deadline:
                    raise
                time.sleep(0.005)

    def _unusable(self, why: object) -> None:
        # (connections are closed by close(), not here: another thread may be using one)
        if self.readable:
            log.warning("cache %s: %s cannot be used (%s); its entries are misses and nothing is written to it in this "
                        "process (`python -m tea.core.cache clear %s` starts it afresh)", self.dir, DB_NAME, why, self.dir)
        self.readable = self.writable = False

    # ------------------------------------------------------------------ reading and writing
    def get(self, name: str) -> bytes | None:
        """The value stored under ``name``, or None (absent, or damaged: counted in ``stats['corrupt']``)."""
        return self.read(name)[0]

    def read(self, name: str) -> tuple[bytes | None, bool]:
        """(value or None, whether a stored entry was damaged): ``get`` for callers that count damage apart."""
        if not self.readable:
            return None, False
        with self._rlock:
            try:
                if self._rconn is None:
                    self._rconn = self._open(write=False)
                    if self._rconn is None:
                        return None, False
                rows = self._rconn.execute("SELECT value, crc FROM entries WHERE name = ?", (name,)).fetchall()
            except (sqlite3.Error, OSError) as exc:
                if _code(exc) not in _BUSY:
                    self._unusable(exc)
                return None, False
            if not rows:
                return None, False
            value, crc = rows[0]
            if isinstance(value, bytes) and zlib.crc32(value) == crc:
                return value, False
            self.stats["corrupt"] += 1
        log.warning("cache %s: damaged entry %s (CRC mismatch); treating as a miss", self.dir, name)
        return None, True

    def put(self, name: str, value: bytes) -> bool:
        """Store ``value`` under ``name`` (a later put of the same name wins); False when not written (writing is
        off, or another process held the database past ``BUSY_S``). A failed write never damages what is stored."""
        if not self.writable:
            return False
        value = bytes(value)
        with self._wlock:
            try:
                if self._wconn is None:
                    self._wconn = self._open(write=True)
                    if self._wconn is None:
                        return False
                self._wconn.execute("INSERT OR REPLACE INTO entries (name, value, crc) VALUES (?, ?, ?)",
                                    (name, value, zlib.crc32(value)))
                return True
            except (sqlite3.Error, OSError) as exc:
                code = _code(exc)
                if code in _BUSY:
                    self.stats["skipped"] += 1
                    if self.stats["skipped"] == 1:
                        log.warning("cache %s: database busy for over %.0f s; a write was skipped", self.dir, BUSY_S)
                elif code in _DAMAGED:
                    self._unusable(exc)
                elif self.writable:  # disk full, read-only folder, I/O error: reads go on, writes stop
                    self.writable = False
                    log.warning("cache %s: cannot write (%s); writing to this cache is off for the rest of this "
                                "process, its entries are still read", self.dir, exc)
                return False

    def close(self) -> None:
        """Close the connections; the store still works afterwards (reopens)."""
        with self._rlock, self._wlock:
            for c in (self._rconn, self._wconn):
                if c is not None:
                    with suppress(sqlite3.Error):
                        c.close()
            self._rconn = self._wconn = None


class DiskCache:
    """Named bytes/JSON entries in ``<root>/<namespace>`` (a ``Store``); ``enabled=False`` or no root: a no-op."""

    def __init__(self, root: str | Path | None, namespace: str, enabled: bool = True):
        self.enabled = bool(enabled and root)
        self.dir = Path(root) / namespace if root else None
        self.hits = 0
        self.misses = 0
        self._store: Store | None = None

    @property
    def store(self) -> Store:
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
        if self.enabled:
            self.store.put(key + suffix, data)  # a full disk or a read-only cache costs speed, never the episode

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


# ---------------------------------------------------------------------- maintenance: python -m tea.core.cache


def _cache_folders(arg: str) -> list[Path]:
    """``arg`` itself when it is a cache folder, else its sub-folders holding a database or older cache files (a
    cache root such as ``.cache/tea``)."""
    p = Path(arg)
    if (p / DB_NAME).exists():
        return [p]
    subs = sorted(d for d in p.iterdir() if d.is_dir() and ((d / DB_NAME).exists() or _old_format_files(d)))
    return subs or [p]


def _old_format_files(folder: Path) -> list[Path]:
    """Files of the cache formats before SQLite (append-only logs; a file per entry under ``<key[:2]>/``)."""
    old = [f for f in folder.glob("*.log") if f.is_file()]
    for d in folder.iterdir():
        if d.is_dir() and len(d.name) == 2 and all(c in "0123456789abcdef" for c in d.name):
            old.extend(f for f in d.iterdir() if f.is_file())
    return old


def _db_bytes(folder: Path) -> int:
    return sum(f.stat().st_size for f in folder.glob(DB_NAME + "*") if f.is_file())


def _open_checked(database: str | Path, **kw: Any) -> sqlite3.Connection:
    """A connection to a cache database, refusing (sqlite3.DatabaseError) a file that is not a tea cache."""
    conn = sqlite3.connect(database, timeout=BUSY_S, isolation_level=None, **kw)
    try:
        app, ver = _ids(conn)
        if (app, ver) != (APP_ID, SCHEMA_VERSION):
            raise sqlite3.DatabaseError(f"not a tea cache of schema {SCHEMA_VERSION} (application_id {app:#x}, "
                                        f"version {ver})")
    except BaseException:
        conn.close()
        raise
    return conn


def _stats(folder: Path) -> str:
    old = _old_format_files(folder)
    tail = f"; {len(old)} old-format files, not read (`clear` removes them)" if old else ""
    if not (folder / DB_NAME).exists():
        return f"{folder}: no cache database{tail}"
    with closing(_open_checked(folder / DB_NAME)) as conn:
        n, size = conn.execute("SELECT count(*), coalesce(sum(length(value)), 0) FROM entries").fetchone()
    return f"{folder}: {n} entries, {size / 1e6:.1f} MB of values, {_db_bytes(folder) / 1e6:.1f} MB on disk{tail}"


def _vacuum(folder: Path) -> str:
    if not (folder / DB_NAME).exists():
        return f"{folder}: no cache database, nothing to vacuum"
    before = _db_bytes(folder)
    with closing(_open_checked(folder / DB_NAME)) as conn:
        conn.execute("VACUUM")
        conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    return f"{folder}: {before / 1e6:.1f} MB -> {_db_bytes(folder) / 1e6:.1f} MB"


def _clear(folder: Path) -> str:
    parts = []
    if (folder / DB_NAME).exists():
        try:
            conn = _open_checked(folder / DB_NAME)
        except sqlite3.DatabaseError as exc:  # damaged or foreign: the file goes (no run can be using it as a cache)
            for f in folder.glob(DB_NAME + "*"):
                f.unlink()
            parts.append(f"unusable database removed ({exc})")
        else:
            with closing(conn):  # emptied, not deleted: a run using the folder meanwhile keeps a valid database
                n = conn.execute("DELETE FROM entries").rowcount
                conn.execute("VACUUM")
                conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")
            parts.append(f"{n} entries removed")
    old = _old_format_files(folder)
    for f in old:
        f.unlink()
    for d in {f.parent for f in old if f.parent != folder}:
        if not any(d.iterdir()):
            d.rmdir()
    if old:
        parts.append(f"{len(old)} old-format files removed")
    return f"{folder}: " + (", ".join(parts) or "nothing to clear")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tea.core.cache", description="Maintain tea cache folders (one SQLite "
                                 f"database, {DB_NAME}, per folder). A cache root such as .cache/tea stands for each "
                                 "cache folder in it.")
    sub = ap.add_subparsers(dest="cmd", required=True)
    for name, what in (("stats", "entries and bytes per cache folder"),
                       ("vacuum", "rewrite each database compactly (best when no run uses it)"),
                       ("clear", "remove every entry (and files of older cache formats)")):
        sub.add_parser(name, help=what).add_argument("folders", nargs="+", help="e.g. .cache/tea or .cache/tea/segments")
    a = ap.parse_args(argv)
    for f in a.folders:
        if not os.path.isdir(f):
            print(f"{f}: not a folder", file=sys.stderr)
            return 2
    do = {"stats": _stats, "vacuum": _vacuum, "clear": _clear}[a.cmd]
    rc = 0
    for f in a.folders:
        for folder in _cache_folders(f):
            try:
                print(do(folder))
            except (sqlite3.Error, OSError) as exc:
                print(f"{folder}: {exc}", file=sys.stderr)
                rc = 1
    return rc


if __name__ == "__main__":
    raise SystemExit(main())
