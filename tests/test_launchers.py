"""conf/hydra/launcher: the SLURM and Ray launcher configs compose on top of their Hydra plugins."""

from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

CONF = Path(__file__).resolve().parent.parent / "conf"


def _compose(*overrides):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(config_name="config", overrides=list(overrides), return_hydra_config=True)


def test_launcher_files_extend_the_plugins():
    slurm = OmegaConf.load(CONF / "hydra" / "launcher" / "tea_slurm.yaml")
    ray = OmegaConf.load(CONF / "hydra" / "launcher" / "tea_ray.yaml")
    assert list(slurm.defaults) == ["submitit_slurm"] and slurm.gpus_per_node == 1
    assert list(ray.defaults) == ["ray"] and ray.ray.remote.num_gpus == 1


def test_slurm_launcher_composes():
    pytest.importorskip("hydra_plugins.hydra_submitit_launcher")
    cfg = _compose("hydra/launcher=tea_slurm", "hydra.launcher.partition=gpu", "shard=1/4")
    la = cfg.hydra.launcher
    assert la._target_.endswith("SlurmLauncher")
    assert la.partition == "gpu" and la.gpus_per_node == 1 and la.tasks_per_node == 1 and la.timeout_min == 720
    assert cfg.shard == "1/4"
    # shards of one multirun share their job folder (shard is not part of it) and split it into shard-i-of-n/
    assert "shard" in cfg.hydra.job.config.override_dirname.exclude_keys


def test_ray_launcher_composes():
    pytest.importorskip("hydra_plugins.hydra_ray_launcher")
    cfg = _compose("hydra/launcher=tea_ray")
    assert cfg.hydra.launcher.ray.init.address == "auto" and cfg.hydra.launcher.ray.remote.num_gpus == 1
    # present and null: hydra-ray-launcher's setdefault(object_store_memory) then leaves it to the running cluster
    # (Ray refuses the setting when connecting to one; tests/cluster/test_ray.py connects)
    init = cfg.hydra.launcher.ray.init
    assert "object_store_memory" in init and init.object_store_memory is None
