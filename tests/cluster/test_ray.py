"""The shipped tea_ray launcher against a real Ray cluster (``scripts/ci_ray.sh``): it connects to the running
cluster (no object_store_memory of its own), each shard job reports its shard's figures, the merge reproduces the
unsharded run."""

from __future__ import annotations

import pytest

from tea.runtime.merge import main as merge_main
from tests.cluster.conftest import PROBE, read_json, run_args, run_py

pytestmark = [pytest.mark.cluster, pytest.mark.usefixtures("ray_cluster")]


def test_sharded_run_on_ray_merges_to_the_unsharded_summary(split, unsharded, tmp_path):
    sweep = tmp_path / "sweep"
    p = run_py("-m", "hydra/launcher=tea_ray", "hydra.launcher.ray.remote.num_gpus=0",
               "hydra.launcher.ray.remote.num_cpus=1", *run_args(split, tmp_path / "cache", PROBE),
               f"hydra.sweep.dir={sweep}", "shards=2")
    assert "Connecting to existing Ray cluster" in p.stdout + p.stderr
    (job,) = {d.parent for d in sweep.glob("*/shard-0-of-2")}
    shards = [job / "shard-0-of-2", job / "shard-1-of-2"]
    for i, d in enumerate(shards):
        s = read_json(d / "summary.json")
        assert s["count"] == 2
        # the job's own line (printed by its Ray worker) carries its shard's figures and folder
        line = f"SR {s['SR']:.3f}  NE {s['NE']:.3f}  ISR {s['ISR']:.3f}  objective SR {s['SR']:.4f}  (2 episodes"
        assert any(line in ln and f"-> {d}" in ln for ln in (p.stdout + p.stderr).splitlines()), (line, p.stdout)
        assert read_json(d / "job.json")["num"] == i
    assert read_json(job / "summary.json") == unsharded  # merged at the multirun's end
    assert merge_main([str(tmp_path / "merged"), *map(str, shards), "--quiet"]) == 0
    assert read_json(tmp_path / "merged" / "summary.json") == unsharded
