"""shard=i/n: a deterministic split that covers every selected episode exactly once."""

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tea.runtime.shard import parse_shard, select_shard, shard_ids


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
    from tea.runtime.shard import expand_shards

    argv = ["-m", "hydra/launcher=tea_slurm", "shards=3", "vlm=qwen"]
    assert expand_shards(argv) == ["-m", "hydra/launcher=tea_slurm", "shard=0/3,1/3,2/3", "vlm=qwen"]
    assert expand_shards(["--multirun", "+shards=1"]) == ["--multirun", "shard=0/1"]
    assert expand_shards(["vlm=qwen", "shard=1/4"]) == ["vlm=qwen", "shard=1/4"]  # nothing to expand
    for argv, why in ((["-m", "shards=0"], "whole number of shards >= 1"), (["-m", "shards=x"], "whole number"),
                      (["shards=2"], "run it as a multirun"), (["-m", "shards=2", "shard=0/2"], "both given"),
                      (["-m", "shards=2", "+shards=3"], "given 2 times")):
        with pytest.raises(ValueError, match=why):
            expand_shards(argv)
