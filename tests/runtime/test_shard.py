"""shard=i/n: a deterministic split that covers every selected episode exactly once; shards=N; shards sharing one
cache folder."""

import json
import os
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tea.core.cache import DB_NAME, NETWORK_FS_ENV
from tea.runtime.shard import expand_shards, parse_shard, select_shard, shard_ids


def test_parse_shard():
    assert parse_shard(None) is None and parse_shard("") is None and parse_shard("null") is None
    assert parse_shard("0/4") == (0, 4) and parse_shard(" 3 / 4 ") == (3, 4) and parse_shard("0/1") == (0, 1)
    for bad in ("4/4", "1/0", "-1/4", "a/b", "3", "1/2/3"):
        with pytest.raises(ValueError, match="shard="):
            parse_shard(bad)


@settings(max_examples=60, deadline=None)
@given(ids=st.lists(st.text("abcdefgh_0123456789", min_size=1, max_size=8), max_size=60), n=st.integers(1, 9))
def test_shards_cover_every_episode_exactly_once(ids, n):
    parts = [shard_ids(ids, i, n) for i in range(n)]
    flat = [x for p in parts for x in p]
    assert sorted(flat) == sorted(set(ids))  # every id once, none twice
    sizes = [len(p) for p in parts]
    assert max(sizes) - min(sizes) <= 1  # balanced
    assert parts == [shard_ids(list(reversed(ids)), i, n) for i in range(n)]  # independent of listing order


def test_dataset_shards_include_broken_episodes_once(tmp_path):
    from tea.data.a2a import load_dataset
    from tests.conftest import make_episode

    for i in range(1, 6):
        make_episode(tmp_path, f"farm_{i}", extra_ticks=0)
    (tmp_path / "farm_3" / "info.json").write_text("{not json")
    ds = load_dataset(tmp_path)
    assert len(ds.episodes) == 4 and len(ds.errors) == 1
    shards = [select_shard(ds, f"{i}/2") for i in range(2)]
    assert sorted(e.episode_id for s in shards for e in s.episodes) == sorted(ds.ids)
    assert sum(len(s.errors) for s in shards) == 1  # the broken episode is reported by one shard
    assert [e.episode_id for e in shards[0].episodes] == ["farm_1", "farm_5"]  # farm_3 (broken) is also shard 0's
    assert select_shard(ds, None) is ds


def test_build_applies_the_shard_and_stops_on_a_bad_one(tmp_path):
    from omegaconf import OmegaConf

    from tea.runtime.build import load_dataset
    from tests.conftest import make_episode

    for i in range(1, 4):
        make_episode(tmp_path, f"village_{i}", extra_ticks=0)
    base = {"dataset": {"root": str(tmp_path), "scenes": None, "ids": None, "limit": None, "ground_file": None}}
    got = [load_dataset(OmegaConf.create({**base, "shard": f"{i}/3"})).ids for i in range(3)]
    assert got == [["village_1"], ["village_2"], ["village_3"]]
    assert load_dataset(OmegaConf.create({**base, "shard": None})).ids == ["village_1", "village_2", "village_3"]
    with pytest.raises(SystemExit, match="config error: shard='3/3'"):
        load_dataset(OmegaConf.create({**base, "shard": "3/3"}))


def test_shards_n_expands_to_every_shard_of_a_multirun():
    argv = ["-m", "hydra/launcher=tea_slurm", "shards=3", "vlm=qwen"]
    assert expand_shards(argv) == ["-m", "hydra/launcher=tea_slurm", "shard=0/3,1/3,2/3", "vlm=qwen"]
    assert expand_shards(["--multirun", "+shards=1"]) == ["--multirun", "shard=0/1"]
    assert expand_shards(["vlm=qwen", "shard=1/4"]) == ["vlm=qwen", "shard=1/4"]  # nothing to expand
    for argv, why in ((["-m", "shards=0"], "whole number of shards >= 1"), (["-m", "shards=x"], "whole number"),
                      (["shards=2"], "run it as a multirun"), (["-m", "shards=2", "shard=0/2"], "both given"),
                      (["-m", "shards=2", "+shards=3"], "given 2 times")):
        with pytest.raises(ValueError, match=why):
            expand_shards(argv)


def _entries(folder):
    out = {}
    for db in sorted(folder.glob(f"*/{DB_NAME}")):
        conn = sqlite3.connect(db)
        assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        out[db.parent.name] = (conn.execute("PRAGMA journal_mode").fetchone()[0],
                               dict(conn.execute("SELECT name, value FROM entries")))
        conn.close()
    return out


@pytest.mark.slow
def test_two_shard_processes_share_one_cache_folder_in_network_file_system_mode(synth_split, tmp_path):
    """Shards on several nodes write one cache folder (cache.dir on shared storage). With the network-file-system
    mode forced (TEA_CACHE_NETWORK_FS=1: the rollback journal and fcntl locks), two shard processes write one folder
    at once; together they leave exactly the entries, byte for byte, that one unsharded process leaves in a folder
    of its own: none lost, none damaged, none extra."""
    root = Path(__file__).resolve().parents[2]
    split = synth_split  # the session's two-episode split (one per shard); the processes only read it
    # tea.speculative=off: a speculative classification is made or not depending on thread timing, so with it on
    # the set of entries is not the same from run to run (the results are)
    common = [sys.executable, str(root / "run.py"), "dataset=a2a", f"dataset.root={split}", "segmenter=zone",
              "progress=false", "tea.speculative=off"]
    env = {**os.environ, NETWORK_FS_ENV: "1"}
    shards = [subprocess.Popen([*common, f"cache.dir={tmp_path / 'shared'}", f"hydra.run.dir={tmp_path / 'runs'}",
                                f"shard={i}/2"], cwd=tmp_path, env=env, stdout=subprocess.DEVNULL,
                               stderr=subprocess.PIPE, text=True) for i in range(2)]
    errs = [p.communicate(timeout=300)[1] for p in shards]
    assert [p.returncode for p in shards] == [0, 0], errs
    one = subprocess.run([*common, f"cache.dir={tmp_path / 'alone'}", f"hydra.run.dir={tmp_path / 'full'}"],
                         cwd=tmp_path, env={**os.environ, NETWORK_FS_ENV: "0"}, capture_output=True, text=True,
                         timeout=300)
    assert one.returncode == 0, one.stderr[-2000:]
    shared, alone = _entries(tmp_path / "shared"), _entries(tmp_path / "alone")
    assert set(shared) == set(alone) == {"classifications", "replies", "segments"}
    for ns in alone:
        assert shared[ns][0] == "delete" and alone[ns][0] == "wal"
        assert len(shared[ns][1]) == len(alone[ns][1]) > 0
        assert set(shared[ns][1]) == set(alone[ns][1]), ns  # every name
        for name, value in alone[ns][1].items():  # every value: a reply records when it was made and how long it took
            a, b = json.loads(shared[ns][1][name]), json.loads(value)
            if ns == "replies":
                for d in (a, b):
                    d.pop("created"), d.pop("latency_s")
            assert a == b, (ns, name)
