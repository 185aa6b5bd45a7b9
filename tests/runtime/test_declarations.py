"""A parameter's rules live in its annotation (issue 31, item 1): the schema checks it and the resume hash leaves
it out when it is NEUTRAL, with no other file edited; the hashes of every shipped config stay what they were."""

from __future__ import annotations

import copy
from functools import lru_cache
from pathlib import Path
from typing import Annotated

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from tea.core.errors import ConfigError
from tea.core.params import NEUTRAL, NONNEG, UNIT
from tea.runtime.config import validate
from tea.runtime.naming import run_overrides
from tea.runtime.run_folder import config_hash, plain_config
from tea.runtime.settings import neutral_keys, neutral_paths
from tea.segment.zone import ZoneSegmenter

CONF = Path(__file__).resolve().parents[2] / "conf"


class MarginZone(ZoneSegmenter):
    """A test component: a new result-relevant parameter with a range."""

    def __init__(self, t_z: float = 0.32, b_z: float = 0.4, h_z: float = 0.1, margin: Annotated[float, UNIT] = 0.0):
        super().__init__(t_z, b_z, h_z)
        self.margin = margin


class ThreadedZone(ZoneSegmenter):
    """A test component: a new result-neutral parameter with a range."""

    def __init__(self, t_z: float = 0.32, b_z: float = 0.4, h_z: float = 0.1,
                 threads: Annotated[int, NONNEG, NEUTRAL] = 0):
        super().__init__(t_z, b_z, h_z)
        self.threads = threads


@lru_cache(maxsize=None)
def _plain(*overrides: str) -> dict:
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose(config_name="config", overrides=["name=t", "out_dir=/tmp/unused", *overrides])
    return plain_config(cfg)


@pytest.fixture(autouse=True)
def _env(monkeypatch):
    for var in ("A2A_ROOT", "TEA_CACHE", "TEA_CHECKPOINTS"):  # the composed paths: the shipped defaults
        monkeypatch.delenv(var, raising=False)


def _with(plain: dict, key: str, value) -> dict:
    out = copy.deepcopy(plain)
    *parents, last = key.split(".")
    node = out
    for p in parents:
        node = node[p]
    node[last] = value
    return out


def _component(cls: type, **values) -> dict:
    plain = _plain("segmenter=zone")
    seg = {**plain["segmenter"], "_target_": f"{__name__}.{cls.__name__}", **values}
    return {**plain, "segmenter": seg}


# ----------------------------------------------------------------------------- the must-show: a new field


def test_a_new_ranged_parameter_is_checked_with_no_other_file_edited():
    validate(OmegaConf.create(_component(MarginZone, margin=0.25)))
    with pytest.raises(ConfigError) as info:
        validate(OmegaConf.create(_component(MarginZone, margin=2.0)))
    assert str(info.value) == "config error: segmenter.margin=2.0 is not allowed: a number in [0, 1]"
    with pytest.raises(ConfigError) as info:
        validate(OmegaConf.create(_component(ThreadedZone, threads=-1)))
    assert str(info.value) == "config error: segmenter.threads=-1 is not allowed: an integer >= 0"
    with pytest.raises(ConfigError, match="segmenter.threads='many'"):
        validate(OmegaConf.create(_component(ThreadedZone, threads="many")))


def test_a_new_neutral_parameter_is_left_out_of_the_hash_and_a_relevant_one_is_not():
    assert config_hash(_component(ThreadedZone, threads=1)) == config_hash(_component(ThreadedZone, threads=8))
    assert "segmenter.threads" in neutral_paths(_component(ThreadedZone, threads=1))
    assert config_hash(_component(MarginZone, margin=0.1)) != config_hash(_component(MarginZone, margin=0.2))
    assert "segmenter.margin" not in neutral_paths(_component(MarginZone, margin=0.1))
    # nor part of the run folder's name, given the config it is neutral in
    neutral = neutral_paths(_component(ThreadedZone, threads=1))
    assert run_overrides(["segmenter.threads=8"], neutral=neutral) == ""
    assert run_overrides(["segmenter.margin=0.2"], neutral=neutral_paths(_component(MarginZone))) == \
        "segmenter.margin=0.2"


# ----------------------------------------------------------------------------- the refactor changes no hash

# config_hash of main just before the declarations moved onto the annotations (c38c647)
PINNED = {
    (): "f675a1ffa3c24c8f",
    ("experiment=tea_agrivln_released",): "81b057e37396445e",
    ("experiment=tea_no_seg",): "fc81e7181caf0085",
    ("experiment=tea_no_cls",): "9d63976e6c938ac1",
    ("experiment=agrivln",): "7cb6547290cb4b33",
    ("experiment=oracle",): "aaaa6d966fa747ac",
    ("experiment=tea_agrivln", "mode=closed_loop"): "82e4cbd97bb061ac",
    ("vlm=gpt41mini",): "b07651afc8176765",
    ("vlm=qwen",): "f2ff4d517c1d58b8",
    ("vlm=vllm",): "c5c64bd1e23b32e0",
    ("vlm=vllm", "vlm.timeout_s=3", "workers=4", "tea.pool_workers=2"): "c5c64bd1e23b32e0",
    ("segmenter=sam2",): "5c2c6242c7072981",
    ("dataset=a2a",): "4a72731b5cfa55bf",
    ("tea.speculative=false",): "f675a1ffa3c24c8f",
    ("tea.speculative_threads=8",): "f675a1ffa3c24c8f",
}


@pytest.mark.parametrize("overrides", sorted(PINNED))
def test_config_hash_is_what_it_was(overrides):
    assert config_hash(_plain(*overrides)) == PINNED[overrides]


# tea.runtime.run_folder's hand-kept list of result-neutral keys before they were declared on the parameters
_TRANSPORT = ("timeout_s", "max_retries", "backoff_s", "backoff_max_s", "backoff_jitter", "base_url", "api_key_env",
              "batch_concurrency", "device_map", "transport", "retry_after_max_s", "max_reply_bytes")
OLD_VOLATILE = {
    "workers", "progress", "resume", "out_dir", "shard", "tracker", "sweep_name", "name", "cache", "evidence",
    "metrics", "preflight", "objective", "callbacks", "stop_grace_s", "dataset.ids", "dataset.scenes",
    "dataset.limit", "dataset.max_frame_pixels", "dataset.root.workers", "dataset.root.cache_dir",
    "dataset.root.episodes_per_scene", "dataset.root.progress", "dataset.preset", "sim.figure",
    *(f"{role}.{k}" for role in ("vlm", "llm", "classifier") for k in _TRANSPORT),
    "segmenter.device", "segmenter.points_per_batch", "tea.speculative", "tea.pool_workers", "writer_threads",
    "tea.speculative_threads",  # agent.speculative_threads before, a parameter no shipped config set
    "vlm.max_concurrency", "llm.max_concurrency", "classifier.max_concurrency",
}


def _present(plain: dict, paths) -> set[str]:
    def has(path):
        node = plain
        for part in path.split("."):
            if not isinstance(node, dict) or part not in node:
                return False
            node = node[part]
        return True
    return {p for p in paths if has(p)}


@pytest.mark.parametrize("overrides", [(), ("vlm=vllm",), ("vlm=qwen", "segmenter=sam2"), ("dataset=a2a",)])
def test_the_derived_neutral_keys_are_the_old_list(overrides):
    plain = _plain(*overrides)
    assert _present(plain, neutral_paths(plain)) == _present(plain, OLD_VOLATILE)


def test_without_a_config_the_shipped_components_neutral_keys_are_known():
    assert OLD_VOLATILE <= neutral_keys()
    assert "segmenter.threads" not in neutral_keys()  # a test component: only where a config selects it
