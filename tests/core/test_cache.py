"""tea.core.cache: one SQLite database per cache folder, shared by processes; kill -9 mid-write, damaged and foreign files,
failed writes (a full disk, a read-only folder) and the maintenance command."""

import logging
import os
import pickle
import random
import shutil
import signal
import sqlite3
import subprocess
import sys
import textwrap
import threading
import time
import zlib
from contextlib import closing

import pytest

from tea.core import cache as C
from tea.core.cache import DB_NAME, DiskCache, Store, store_for

ENV = {**os.environ, "PYTHONPATH": os.path.dirname(os.path.dirname(os.path.abspath(__file__)))}


def _names(store: Store) -> list[str]:
    """Every name stored in ``store``'s database, sorted (read with a connection of the test's own)."""
    if not os.path.exists(store.path):
        return []
    with closing(sqlite3.connect(store.path, timeout=10)) as conn:
        if not conn.execute("SELECT 1 FROM sqlite_master WHERE name = 'entries'").fetchone():
            return []  # the file exists, its schema is not committed yet: a writer is setting it up
        return [r[0] for r in conn.execute("SELECT name FROM entries ORDER BY name")]


def _warnings(caplog):
    return [r for r in caplog.records if r.name == "tea.core.cache" and r.levelno == logging.WARNING]


def _value(name: str) -> bytes:
    """What the writers below store under ``name``: checkable from the name alone."""
    return (name.encode() * 400)[: 100 + zlib.crc32(name.encode()) % 3000]


def _put(store: Store, name: str) -> None:
    """How the writers below (their processes, and the test beside them) store ``_value(name)``: a put the database
    was too busy for is tried again. False after waiting BUSY_S for another process's transaction is the cache's
    documented answer (a skipped write, never a damaged one); on a loaded machine a writer can be kept out that long,
    and these tests are about what is written, not how fast."""
    for _ in range(30):
        if store.put(name, _value(name)):
            return
    raise AssertionError(f"{name}: not written in 30 tries")


def test_roundtrip_last_write_wins_and_layout(tmp_path):
    s = Store(tmp_path / "ns")
    assert s.get("a.json") is None and not (tmp_path / "ns").exists()  # a lookup makes no folder or file
    assert s.put("a.json", b"1") and s.put("b.bin", b"\x00" * 10) and s.put("a.json", b"2") and s.put("e", b"")
    assert (s.get("a.json"), s.get("b.bin"), s.get("e")) == (b"2", b"\x00" * 10, b"")
    assert _names(s) == ["a.json", "b.bin", "e"]
    other = Store(tmp_path / "ns")  # what another process opens
    assert other.get("a.json") == b"2"
    other.close(), s.close()
    assert sorted(p.name for p in (tmp_path / "ns").iterdir()) == [DB_NAME]  # -wal/-shm go with the last connection
    conn = sqlite3.connect(tmp_path / "ns" / DB_NAME)
    assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"


def test_disk_cache_api(tmp_path):
    c = DiskCache(tmp_path, "ns")
    c.put_json("k", {"a": [1, "é"]})
    c.put_bytes("k", b"raw", ".npz")
    assert c.get_json("k") == {"a": [1, "é"]} and c.get_bytes("k", ".npz") == b"raw" and c.get_bytes("k") is None
    c.put_bytes("bad", b"{torn", ".json")
    assert c.get_json("bad") is None and c.stats() == {"hits": 2, "misses": 2}
    off = DiskCache(tmp_path, "off", enabled=False)
    off.put_bytes("k", b"v")
    assert off.get_bytes("k") is None and not (tmp_path / "off").exists() and DiskCache(None, "x").get_json("k") is None


def test_store_for_shares_one_store_per_real_folder_and_pickles_to_it(tmp_path):
    (tmp_path / "real").mkdir()
    os.symlink(tmp_path / "real", tmp_path / "link")
    assert store_for(tmp_path / "real") is store_for(tmp_path / "link")
    assert pickle.loads(pickle.dumps(store_for(tmp_path / "real"))) is store_for(tmp_path / "real")
    a, b = DiskCache(tmp_path, "real"), DiskCache(tmp_path, "link")
    a.put_bytes("k", b"v", ".npz")
    assert b.get_bytes("k", ".npz") == b"v" and b.stats() == {"hits": 1, "misses": 0}


def test_threads_read_and_write_at_once(tmp_path):
    s = Store(tmp_path)
    errors = []

    def work(t):
        try:
            for i in range(200):
                name = f"t{t}-{i % 50}"
                s.put(name, _value(name))
                v = s.get(f"t{(t + 1) % 8}-{i % 50}")
                assert v is None or v == _value(f"t{(t + 1) % 8}-{i % 50}")
        except Exception as exc:  # pragma: no cover - reported below
            errors.append(exc)

    threads = [threading.Thread(target=work, args=(t,)) for t in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    r = Store(tmp_path)
    assert len(_names(r)) == 400 and all(r.get(n) == _value(n) for n in _names(r))


_WRITER = textwrap.dedent("""
    import os, sys
    from tests.core.test_cache import _put
    from tea.core.cache import Store
    s = Store(sys.argv[1])
    parent, forever = os.getppid(), sys.argv[3] == "forever"
    n, i = (0 if forever else int(sys.argv[3])), 0
    # "forever": until killed, or until its test's process is gone; over the same 20,000 names (~30 MB) again and
    # again, so a writer that its starved parent is slow to kill never fills the disk
    while (forever and os.getppid() == parent) or i < n:
        _put(s, f"{sys.argv[2]}-{i % 20000}")
        i += 1
""")


def test_two_processes_write_one_folder_at_once(tmp_path):
    kids = [subprocess.Popen([sys.executable, "-c", _WRITER, str(tmp_path), w, "400"], env=ENV) for w in "ab"]
    s = Store(tmp_path)
    for i in range(400):
        _put(s, f"parent-{i}")
        if i % 50 == 0:
            for n in _names(s):  # the others' entries, as they come
                assert s.get(n) == _value(n)
    assert [k.wait(400) for k in kids] == [0, 0]
    names = _names(Store(tmp_path))
    assert len(names) == 1200 and all(s.get(n) == _value(n) for n in names)
    assert sorted(p.name for p in tmp_path.iterdir() if not p.name.startswith(DB_NAME)) == []


def test_a_writer_killed_mid_write_leaves_only_whole_entries(tmp_path):
    for round_ in range(3):
        kid = subprocess.Popen([sys.executable, "-c", _WRITER, str(tmp_path), f"w{round_}", "forever"], env=ENV)
        try:
            s = Store(tmp_path)
            deadline = time.time() + 60
            while len(_names(s)) < 300 * (round_ + 1) and time.time() < deadline:
                time.sleep(0.02)
            time.sleep(random.random() * 0.05)
        finally:  # a failed wait must not leave the writer running
            kid.send_signal(signal.SIGKILL)  # mid-put: inside a transaction, a WAL append or a checkpoint
            kid.wait()
        r = Store(tmp_path)
        names = _names(r)
        assert len(names) >= 300 * (round_ + 1)
        assert all(r.get(n) == _value(n) for n in names) and r.stats["corrupt"] == 0
        r.close()
    assert Store(tmp_path).put("after", b"x")  # the next writer carries on
    conn = sqlite3.connect(tmp_path / DB_NAME)
    assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"


def test_a_damaged_value_is_a_miss_and_is_rewritten(tmp_path, caplog):
    s = Store(tmp_path)
    s.put("k1", b"hello world, the value of k1")
    s.put("k2", b"second")
    s.close()
    raw = bytearray((tmp_path / DB_NAME).read_bytes())
    at = raw.index(b"value of k1")
    raw[at] ^= 0x01  # bit rot inside a stored value: SQLite does not see it, the CRC does
    (tmp_path / DB_NAME).write_bytes(bytes(raw))
    r = Store(tmp_path)
    assert r.read("k1") == (None, True) and r.stats["corrupt"] == 1 and r.get("k2") == b"second"
    assert "damaged entry k1" in caplog.text
    assert r.put("k1", b"hello world, the value of k1") and Store(tmp_path).get("k1") == b"hello world, the value of k1"


def _filled(folder, n=300):
    s = Store(folder)
    for i in range(n):
        s.put(f"k{i}", _value(f"k{i}"))
    s.close()
    return folder / DB_NAME


@pytest.mark.parametrize("damage", ["random", "truncated", "foreign", "newer"])
def test_an_unusable_file_is_a_miss_with_one_warning(tmp_path, caplog, damage):
    db = tmp_path / DB_NAME
    if damage == "random":
        db.write_bytes(random.Random(0).randbytes(50_000))
    elif damage == "truncated":
        _filled(tmp_path)
        db.write_bytes(db.read_bytes()[: db.stat().st_size // 3 + 100])
    else:
        conn = sqlite3.connect(db)
        conn.execute("CREATE TABLE entries (name TEXT PRIMARY KEY, value BLOB, crc INTEGER)" if damage == "newer"
                     else "CREATE TABLE photos (id INTEGER, path TEXT)")
        conn.execute(f"PRAGMA application_id = {C.APP_ID if damage == 'newer' else 0}")
        conn.execute(f"PRAGMA user_version = {C.SCHEMA_VERSION + 1 if damage == 'newer' else 7}")
        conn.commit()
        conn.close()
    before = db.read_bytes()
    c = DiskCache(tmp_path.parent, tmp_path.name)
    for i in range(300):
        v = c.get_bytes(f"k{i}", "")
        assert v is None or v == _value(f"k{i}")  # a truncated file may still hold some whole entries
        c.put_bytes(f"new{i}", b"v", "")
        c.get_json(f"k{i}")
    assert c.misses > 0 and len(_warnings(caplog)) == 1, caplog.text
    if damage != "truncated":
        assert c.hits == 0 and db.read_bytes() == before  # a file we do not understand is never written to


def test_an_older_schema_misses_once(tmp_path):
    conn = sqlite3.connect(tmp_path / DB_NAME)
    conn.execute("CREATE TABLE entries (name TEXT PRIMARY KEY, value BLOB)")
    conn.execute("INSERT INTO entries VALUES ('k', x'00')")
    conn.execute(f"PRAGMA application_id = {C.APP_ID}")
    conn.execute("PRAGMA user_version = 0")
    conn.commit()
    conn.close()
    s = Store(tmp_path)
    assert s.get("k") is None and s.put("k", b"new") and Store(tmp_path).get("k") == b"new"


def test_old_cache_formats_are_not_read(tmp_path):
    (tmp_path / "ab").mkdir()
    (tmp_path / "ab" / "abcd.npz").write_bytes(b"an entry of the file-per-entry layout")
    (tmp_path / "host-1-2.log").write_bytes(b"TEA2" + b"\x00" * 40)
    assert Store(tmp_path).get("abcd.npz") is None


@pytest.mark.skipif(not hasattr(os, "fork"), reason="fork")
def test_a_forked_child_opens_its_own_connection(tmp_path):
    s = store_for(tmp_path)
    s.put("parent", b"p")
    held = threading.Event()
    release = threading.Event()

    def hold():  # another thread holds the store's lock at the fork
        with s._wlock:
            held.set()
            release.wait(5)

    t = threading.Thread(target=hold)
    t.start()
    held.wait(5)
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child
        try:
            ok = s.put("child", b"c") and s.get("parent") == b"p" and None not in (s._rconn, s._wconn)
            os._exit(0 if ok else 3)
        except BaseException:
            os._exit(4)
    release.set()
    t.join()
    _, status = os.waitpid(pid, 0)
    assert os.waitstatus_to_exitcode(status) == 0
    assert s.put("parent2", b"p2")
    r = Store(tmp_path)
    assert (r.get("parent"), r.get("child"), r.get("parent2")) == (b"p", b"c", b"p2")


# --------------------------------------------------------------------------- failed writes (issue 22, case 5)


def _fds() -> int:
    return len(os.listdir("/proc/self/fd"))


@pytest.fixture
def tiny_tmpfs(tmp_path):
    d = tmp_path / "mnt"
    d.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(d)], capture_output=True).returncode:
        pytest.skip("cannot mount a tmpfs here (needs root)")
    try:
        yield d
    finally:
        store_for(d / "ns").close()
        subprocess.run(["umount", "-l", str(d)], check=False)


def test_a_full_disk_turns_writing_off_once_and_reads_go_on(tiny_tmpfs, caplog):
    c = DiskCache(tiny_tmpfs, "ns")
    c.put_bytes("first", b"kept", "")
    stored, fds = [], None
    for i in range(2000):  # the tmpfs is full after a few dozen 2 kB values
        name = f"k{i}"
        if c.store.put(name, _value(name)[:2000].ljust(2000, b".")):
            stored.append(name)
        if i == 100:
            fds = _fds()
    assert stored and len(stored) < 100 and not c.store.writable
    assert fds == _fds()  # no descriptor per failed write
    assert len(_warnings(caplog)) == 1 and "cannot write" in caplog.text
    assert c.get_bytes("first", "") == b"kept" and all(c.get_bytes(n, "") is not None for n in stored)
    assert len(os.listdir(tiny_tmpfs / "ns")) <= 3  # the database, its -wal and -shm: no file per failure


def test_a_read_only_folder_is_read_not_written(tiny_tmpfs, caplog):
    c = DiskCache(tiny_tmpfs, "ns")
    c.put_bytes("k", b"v", "")
    c.store.close()
    assert subprocess.run(["mount", "-o", "remount,ro", str(tiny_tmpfs)]).returncode == 0
    ro = DiskCache(tiny_tmpfs, "ns")
    ro._store = Store(tiny_tmpfs / "ns")  # what the next run opens
    ro.put_bytes("n", b"x", "")
    assert ro.get_bytes("k", "") == b"v"
    fds = _fds()
    for i in range(500):
        ro.put_bytes(f"n{i}", b"x", "")
    assert ro.get_bytes("k", "") == b"v" and ro.get_bytes("n1", "") is None
    assert _fds() == fds and len(_warnings(caplog)) == 1
    ro.store.close()
    missing = Store(tiny_tmpfs / "never-made")
    assert not missing.put("k", b"v") and missing.get("k") is None


def test_an_unwritable_folder_does_not_raise(tmp_path, caplog):
    (tmp_path / "file").write_text("x")
    c = DiskCache(tmp_path / "file", "ns")  # below a regular file: the folder cannot be made
    for i in range(100):
        c.put_bytes(f"k{i}", b"v")
    assert c.get_bytes("k1") is None and len(_warnings(caplog)) == 1


# --------------------------------------------------------------------------- python -m tea.core.cache


def test_maintenance_command(tmp_path, capsys):
    root = tmp_path / "cache"
    for ns, n in (("segments", 30), ("replies", 5)):
        _filled(root / ns, n)
    (root / "replies" / "ab").mkdir()
    (root / "replies" / "ab" / "abcd.json").write_text("{}")
    (root / "replies" / "host-1-2.log").write_bytes(b"TEA2")
    assert C.main(["stats", str(root)]) == 0
    out = capsys.readouterr().out
    assert "segments: 30 entries" in out and "replies: 5 entries" in out and "2 old-format files" in out
    assert C.main(["vacuum", str(root / "segments")]) == 0 and "MB ->" in capsys.readouterr().out
    assert C.main(["clear", str(root / "replies")]) == 0
    assert "5 entries removed, 2 old-format files removed" in capsys.readouterr().out
    assert sorted(os.listdir(root / "replies")) == [DB_NAME] and _names(Store(root / "replies")) == []
    assert Store(root / "segments").get("k3") == _value("k3")
    (root / "segments" / DB_NAME).write_bytes(b"junk" * 1000)
    assert C.main(["stats", str(root / "segments")]) == 1 and "not a database" in capsys.readouterr().err
    assert C.main(["clear", str(root / "segments")]) == 0 and "unusable database removed" in capsys.readouterr().out
    assert C.main(["stats", str(tmp_path / "nope")]) == 2 and "not a folder" in capsys.readouterr().err
    (root / "old" / "0f").mkdir(parents=True)  # a folder of an older format only: the root's clear finds it too
    (root / "old" / "0f" / "0fab.npz").write_bytes(b"x")
    r = subprocess.run([sys.executable, "-m", "tea.core.cache", "stats", str(root)], env=ENV, capture_output=True, text=True)
    assert r.returncode == 0 and "replies: 0 entries" in r.stdout and "old: no cache database; 1 old-format" in r.stdout
    assert C.main(["clear", str(root)]) == 0 and not (root / "old" / "0f").exists()
    shutil.rmtree(root)


def test_key_hasher_continues_a_shared_prefix_to_the_same_key():
    from tea.core.cache import key_hasher, key_of

    head = key_hasher("overlay", "2", b"\x00digest", "masks")
    for tail in (("1", "[1, 2]"), ("12",), ()):
        assert key_hasher(*tail, base=head).hexdigest() == key_of("overlay", "2", b"\x00digest", "masks", *tail)
    assert head.hexdigest() == key_of("overlay", "2", b"\x00digest", "masks")  # the base is not changed
    assert key_of("ab", "c") != key_of("a", "bc")  # parts are length-prefixed


def test_a_network_file_system_gets_the_rollback_journal(tmp_path, monkeypatch):
    monkeypatch.setattr(C, "_on_network_fs", lambda path: True)  # WAL's shared memory does not span hosts
    s = Store(tmp_path)
    assert s.put("k", b"v") and s.get("k") == b"v"
    s.close()
    assert sqlite3.connect(tmp_path / DB_NAME).execute("PRAGMA journal_mode").fetchone()[0] == "delete"


_SHARED_WRITER = textwrap.dedent("""
    import sys
    from tests.core.test_cache import _names, _put, _value
    from tea.core.cache import Store
    s = Store(sys.argv[1])
    own, shared = sys.argv[2], int(sys.argv[3])
    for i in range(shared):  # both writers put these, the same value under the same name, in opposite orders
        _put(s, f"{own}-{i}")
        _put(s, f"both-{i if own == 'a' else shared - 1 - i}")
        if i % 40 == 0:
            for n in _names(s):  # reading the other's entries while it writes
                assert s.get(n) == _value(n), n
""")


def test_processes_on_a_network_file_system_share_one_folder_without_losing_an_entry(tmp_path):
    """The mode for cache folders on shared storage (several hosts): the rollback journal and SQLite's fcntl
    locks (WAL needs memory shared by every process). Forced on here with TEA_CACHE_NETWORK_FS=1; three processes
    write at once, and every entry each wrote is there, whole, once."""
    env = {**ENV, C.NETWORK_FS_ENV: "1"}
    kids = [subprocess.Popen([sys.executable, "-c", _SHARED_WRITER, str(tmp_path), w, "300"], env=env) for w in "ab"]
    assert [k.wait(400) for k in kids] == [0, 0]
    conn = sqlite3.connect(tmp_path / DB_NAME)
    assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "delete"
    assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    rows = conn.execute("SELECT name, value, crc FROM entries").fetchall()
    conn.close()
    expected = {f"{w}-{i}" for w in "ab" for i in range(300)} | {f"both-{i}" for i in range(300)}
    assert len(rows) == len(expected) == 900 and {r[0] for r in rows} == expected
    assert all(v == _value(n) and zlib.crc32(v) == c for n, v, c in rows)
    assert not list(tmp_path.glob(DB_NAME + "-*"))  # no journal, WAL or shm file left behind


def _journal_mode(folder) -> str:
    """The database's journal mode, read with a connection closed at once (one left open, e.g. held by an
    assertion's intermediate values, would keep a writer from leaving WAL)."""
    conn = sqlite3.connect(folder / DB_NAME)
    try:
        return conn.execute("PRAGMA journal_mode").fetchone()[0]
    finally:
        conn.close()


def test_a_wal_database_on_a_network_file_system_switches_to_the_rollback_journal(tmp_path, monkeypatch):
    s = Store(tmp_path)
    assert s.put("k", b"v")
    s.close()
    assert _journal_mode(tmp_path) == "wal"
    monkeypatch.setenv(C.NETWORK_FS_ENV, "1")  # e.g. made on one host, then the folder moved to shared storage
    s = Store(tmp_path)
    assert s.put("k2", b"v2") and s.get("k") == b"v"
    s.close()
    assert _journal_mode(tmp_path) == "delete"
    monkeypatch.setenv(C.NETWORK_FS_ENV, "0")
    assert not C._on_network_fs(str(tmp_path))


def test_stores_opening_a_database_being_set_up_never_call_it_foreign(tmp_path, caplog):
    """Readers and writers racing the first writer's set-up (each with its own connections): the schema ids are
    read in one snapshot, so a half-seen set-up is never taken for a foreign file (a flaky failure before)."""
    import logging
    import threading

    from tea.core.cache import Store

    for round_ in range(12):
        folder = tmp_path / f"r{round_}"
        stores = [Store(folder) for _ in range(8)]
        go = threading.Event()

        def work(i):
            go.wait()
            for _ in range(3):
                stores[i].get("k0")
            stores[i].put(f"k{i}", b"v")

        threads = [threading.Thread(target=work, args=(i,)) for i in range(8)]
        with caplog.at_level(logging.WARNING, logger="tea.core.cache"):
            for t in threads:
                t.start()
            go.set()
            for t in threads:
                t.join()
        for s in stores:
            s.close()
        fresh = Store(folder)
        assert _names(fresh) == [f"k{i}" for i in range(8)]
        fresh.close()
    assert "cannot be used" not in caplog.text
