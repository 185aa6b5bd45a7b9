"""tea.cache.LogStore: append-only logs shared by processes, torn tails, take-over, the previous layout."""

import os
import subprocess
import sys
import textwrap

import pytest

from tea import cache as C
from tea.cache import DiskCache, LogStore, encode_record, scan_records, store_for


def _logs(folder):
    return sorted(p.name for p in folder.glob("*.log"))


def _written(folder, **entries):
    """The one log a finished writer left with ``entries``."""
    s = LogStore(folder)
    for k, v in entries.items():
        s.put(k, v)
    s.close()
    (p,) = folder.glob("*.log")
    return p


def test_roundtrip_names_and_last_write_wins(tmp_path):
    s = LogStore(tmp_path)
    assert s.get("a.json") is None and "a.json" not in s
    s.put("a.json", b"1")
    s.put("b.bin", b"\x00" * 10)
    s.put("a.json", b"2")
    assert s.get("a.json") == b"2" and s.get("b.bin") == b"\x00" * 10 and s.names() == ["a.json", "b.bin"]
    assert LogStore(tmp_path).get("a.json") == b"2"  # a fresh reader replays the log in order
    assert len(_logs(tmp_path)) == 1


def test_scan_stops_at_an_incomplete_record():
    recs = encode_record("x", b"abc") + encode_record("yy", b"")
    found = list(scan_records(recs + encode_record("z", b"12345")[:-2], base=7))
    assert [(n, vlen) for n, _, vlen, _ in found] == [("x", 3), ("yy", 0)]
    assert found[0][1] == 7 + C._HEAD.size + 1 and found[-1][3] == 7 + len(recs)
    with pytest.raises(ValueError):
        encode_record("", b"")


def test_two_writers_get_two_logs_and_see_each_other(tmp_path):
    a, b = LogStore(tmp_path, refresh_s=0), LogStore(tmp_path, refresh_s=0)  # two processes' stores
    a.put("k1", b"from a")
    b.put("k2", b"from b")
    assert len(_logs(tmp_path)) == 2  # b could not lock a's log
    assert a.get("k2") == b"from b" and b.get("k1") == b"from a"
    slow = LogStore(tmp_path, refresh_s=3600)
    assert slow.get("k1") == b"from a"  # the first lookup always reads the folder
    a.put("k3", b"late")
    assert slow.get("k3") is None  # ... later ones at most once per refresh_s


def test_a_finished_writers_log_is_taken_over(tmp_path):
    a = LogStore(tmp_path)
    a.put("k1", b"1")
    a.close()  # the process ended: its lock is gone
    b = LogStore(tmp_path)
    b.put("k2", b"2")
    assert len(_logs(tmp_path)) == 1  # no log per run: writers reuse unlocked logs
    assert LogStore(tmp_path).names() == ["k1", "k2"]


def test_a_torn_tail_is_ignored_then_cut_off_by_the_next_owner(tmp_path):
    p = _written(tmp_path, k1=b"one", k2=b"two")
    with open(p, "ab") as f:  # a writer killed mid-append
        f.write(encode_record("k3", b"three")[:-2])
    r = LogStore(tmp_path)
    assert r.names() == ["k1", "k2"] and r.get("k3") is None
    w = LogStore(tmp_path)
    w.put("k4", b"four")
    assert len(_logs(tmp_path)) == 1
    assert {n: LogStore(tmp_path).get(n) for n in ("k1", "k2", "k3", "k4")} == {
        "k1": b"one", "k2": b"two", "k3": None, "k4": b"four"}


def test_a_damaged_record_is_a_miss_and_is_rewritten(tmp_path):
    p = _written(tmp_path, k1=b"hello world", k2=b"second")
    raw = bytearray(p.read_bytes())
    raw[C._HEAD.size + 2 + 3] ^= 0x01  # a bit of k1's value
    p.write_bytes(bytes(raw))
    r = LogStore(tmp_path)
    assert r.get("k1") is None and r.stats["corrupt"] == 1 and r.get("k2") == b"second"
    r.put("k1", b"hello world")
    assert r.get("k1") == b"hello world" and LogStore(tmp_path).get("k1") == b"hello world"


def test_junk_in_a_log_hides_only_what_follows(tmp_path, caplog):
    p = _written(tmp_path, k1=b"1")
    with open(p, "ab") as f:
        f.write(b"not a record at all" + encode_record("k2", b"2"))
    r = LogStore(tmp_path)
    assert r.get("k1") == b"1" and r.get("k2") is None
    assert "damaged at byte" in caplog.text
    r.put("k3", b"3")  # a damaged log is never appended to
    assert len(_logs(tmp_path)) == 2 and LogStore(tmp_path).get("k3") == b"3"


def test_values_longer_than_a_read_chunk(tmp_path, monkeypatch):
    monkeypatch.setattr(C, "_CHUNK", 64)
    a = LogStore(tmp_path)
    vals = {f"k{i}": bytes([i]) * n for i, n in enumerate((10, 500, 3, 64, 1000, 0))}
    for k, v in vals.items():
        a.put(k, v)
    r = LogStore(tmp_path)
    assert {k: r.get(k) for k in vals} == vals


def test_a_failed_append_leaves_the_store_whole(tmp_path, monkeypatch):
    s = LogStore(tmp_path)
    s.put("k1", b"1")
    real = os.write
    monkeypatch.setattr(C.os, "write", lambda fd, b: real(fd, bytes(b)[:3]) and (_ for _ in ()).throw(OSError(28, "full")))
    with pytest.raises(OSError):
        s.put("k2", b"2")
    monkeypatch.setattr(C.os, "write", real)
    s.put("k3", b"3")  # the half-written log is abandoned; a new one takes the write
    assert len(_logs(tmp_path)) == 2
    r = LogStore(tmp_path)
    assert (r.get("k1"), r.get("k2"), r.get("k3")) == (b"1", None, b"3")


def test_processes_writing_at_once(tmp_path):
    code = textwrap.dedent(f"""
        from tea.cache import LogStore
        s = LogStore({str(tmp_path)!r})
        for i in range(300):
            s.put(f"child-{{i}}", str(i).encode() * 50)
    """)
    child = subprocess.Popen([sys.executable, "-c", code])
    s = LogStore(tmp_path)
    for i in range(300):
        s.put(f"parent-{i}", str(i).encode() * 50)
    assert child.wait(60) == 0
    r = LogStore(tmp_path)
    names = r.names()
    assert len(names) == 600 and len(_logs(tmp_path)) == 2
    assert all(r.get(n) == n.split("-")[1].encode() * 50 for n in names)


def test_previous_layout_files_are_read(tmp_path):
    (tmp_path / "ab").mkdir()
    (tmp_path / "ab" / "abcd.npz").write_bytes(b"old entry")
    (tmp_path / "ab" / ".abce.npz.1.2.tmp").write_bytes(b"a dead writer's temp file")
    s = LogStore(tmp_path)
    assert s.get("abcd.npz") == b"old entry" and "abcd.npz" in s and s.names() == ["abcd.npz"]
    s.put("abcd.npz", b"new")
    assert s.get("abcd.npz") == b"new"  # the logs are read first


def test_store_for_shares_one_store_per_real_folder(tmp_path):
    (tmp_path / "real").mkdir()
    os.symlink(tmp_path / "real", tmp_path / "link")
    assert store_for(tmp_path / "real") is store_for(tmp_path / "link")
    a, b = DiskCache(tmp_path, "real"), DiskCache(tmp_path, "link")
    a.put_bytes("k", b"v", ".npz")
    assert b.get_bytes("k", ".npz") == b"v" and b.stats() == {"hits": 1, "misses": 0}


@pytest.mark.skipif(not hasattr(os, "fork"), reason="fork")
def test_a_forked_child_writes_its_own_log(tmp_path):
    s = store_for(tmp_path)
    s.put("parent", b"p")
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child
        try:
            s.put("child", b"c")
            os._exit(0 if s._own is not None else 3)
        except BaseException:
            os._exit(4)
    _, status = os.waitpid(pid, 0)
    assert os.waitstatus_to_exitcode(status) == 0
    s.put("parent2", b"p2")
    assert len(_logs(tmp_path)) == 2
    r = LogStore(tmp_path)
    assert (r.get("parent"), r.get("child"), r.get("parent2")) == (b"p", b"c", b"p2")


def test_compact_rewrites_a_folder_as_one_log(tmp_path, capsys):
    (tmp_path / "ab").mkdir()
    (tmp_path / "ab" / "abcd.npz").write_bytes(b"old")
    a, b = LogStore(tmp_path), LogStore(tmp_path)
    a.put("k1", b"1")
    b.put("k2", b"2")
    b.put("k1", b"1b")
    assert C.main(["compact", str(tmp_path)]) == 1  # a and b hold their logs: refused
    assert "in use by a running process" in capsys.readouterr().err
    a.close(), b.close()
    assert C.main(["compact", str(tmp_path)]) == 0
    assert "3 entries in one log" in capsys.readouterr().out
    assert len(_logs(tmp_path)) == 1 and not (tmp_path / "ab").exists()
    r = LogStore(tmp_path)
    assert {n: r.get(n) for n in r.names()} in ({"abcd.npz": b"old", "k1": b"1b", "k2": b"2"},
                                                {"abcd.npz": b"old", "k1": b"1", "k2": b"2"})
    assert C.main(["compact", str(tmp_path / "nope")]) == 2


def test_threads_never_see_a_half_built_index(tmp_path, monkeypatch):
    import threading
    import time as _time

    w = LogStore(tmp_path)
    for i in range(50):
        w.put(f"k{i}", b"v")
    w.close()
    r = LogStore(tmp_path, refresh_s=3600)
    real = r._index_log

    def slow(lg):  # the first look takes a while: others must wait for it, not miss
        _time.sleep(0.2)
        real(lg)

    monkeypatch.setattr(r, "_index_log", slow)
    got = []
    threads = [threading.Thread(target=lambda i=i: got.append(r.get(f"k{i}"))) for i in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert got == [b"v"] * 8


def test_key_hasher_continues_a_shared_prefix_to_the_same_key():
    from tea.cache import key_hasher, key_of

    head = key_hasher("overlay", "2", b"\x00digest", "masks")
    for tail in (("1", "[1, 2]"), ("12",), ()):
        assert key_hasher(*tail, base=head).hexdigest() == key_of("overlay", "2", b"\x00digest", "masks", *tail)
    assert head.hexdigest() == key_of("overlay", "2", b"\x00digest", "masks")  # the base is not changed
    assert key_of("ab", "c") != key_of("a", "bc")  # parts are length-prefixed
