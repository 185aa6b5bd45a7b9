"""The tests marked ``cluster`` drive real SLURM and Ray daemons (``scripts/ci_slurm.sh``, ``scripts/ci_ray.sh``;
``.ci/run`` starts both). Without a cluster they skip, saying how to start one, so a plain ``pytest`` passes on a
developer's machine; with ``TEA_CLUSTER_TESTS=require`` (set by ``.ci/run``) a missing cluster fails them instead."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
REQUIRED = os.environ.get("TEA_CLUSTER_TESTS", "").lower() == "require"


def unavailable(why: str):
    """Skip (a developer's run) or fail (CI, ``TEA_CLUSTER_TESTS=require``) with ``why``."""
    if REQUIRED:
        pytest.fail(f"TEA_CLUSTER_TESTS=require but {why}")
    pytest.skip(why)


@pytest.fixture(scope="session")
def slurm_cluster():
    """A SLURM cluster whose node is up (``sinfo`` answers idle/mixed/allocated)."""
    hint = 'start one with eval "$(scripts/ci_slurm.sh start)"'
    if not shutil.which("sbatch") or not shutil.which("sinfo"):
        unavailable(f"no SLURM client (sbatch, sinfo) on PATH; {hint}")
    try:
        states = subprocess.run(["sinfo", "-h", "-N", "-o", "%t"], capture_output=True, text=True, timeout=30)
    except subprocess.TimeoutExpired:
        unavailable(f"sinfo did not answer in 30 s; {hint}")
    up = {s.strip().rstrip("*") for s in states.stdout.split()} & {"idle", "mix", "alloc"}
    if states.returncode != 0 or not up:
        unavailable(f"no SLURM node up (sinfo: {(states.stdout + states.stderr).strip() or 'no answer'}); {hint}")
    pytest.importorskip("hydra_plugins.hydra_submitit_launcher")


@pytest.fixture(scope="session")
def ray_cluster():
    """A running Ray cluster named by ``RAY_ADDRESS`` (``scripts/ci_ray.sh start`` prints the exports)."""
    hint = 'start one with eval "$(scripts/ci_ray.sh start)"'
    try:
        import hydra_plugins.hydra_ray_launcher  # noqa: F401
        import ray  # noqa: F401
    except ImportError as e:
        unavailable(f"the [ray] extra is not installed ({e}); pip install -e '.[ray]'")
    if not os.environ.get("RAY_ADDRESS"):
        unavailable(f"RAY_ADDRESS is not set (no Ray cluster to connect to); {hint}")


@pytest.fixture(scope="module")
def split(tmp_path_factory):
    """Four synthetic A2A episodes of two scenes: tiny, so a job takes seconds."""
    from tea.data.synth import ensure_synthetic

    return ensure_synthetic(tmp_path_factory.mktemp("cluster-split"), episodes_per_scene=2, seed=5,
                            scenes=["farm", "village"], workers=1, progress=False)


def run_args(split: Path, cache: Path, *extra: str) -> list[str]:
    """The cheap job every cluster test runs (TEA with the heuristic stand-in and the zone segmenter)."""
    return ["dataset=a2a", f"dataset.root={split}", "segmenter=zone", "progress=false", f"cache.dir={cache}", *extra]


def run_py(*args: str, env: dict | None = None, timeout: float = 300) -> subprocess.CompletedProcess:
    """``python run.py ARGS`` from the repository root (SLURM jobs start in the submitter's folder)."""
    p = subprocess.run([sys.executable, "run.py", *args], cwd=REPO, capture_output=True, text=True, timeout=timeout,
                       env={**os.environ, **(env or {})})
    assert p.returncode == 0, f"run.py {' '.join(args)} exited {p.returncode}:\n{p.stdout[-3000:]}\n{p.stderr[-3000:]}"
    return p


def read_json(path: Path):
    return json.loads(Path(path).read_text(encoding="utf-8"))


@pytest.fixture(scope="module")
def unsharded(split, tmp_path_factory):
    """The summary of the same job run in one process, no launcher: what every cluster run must reproduce."""
    base = tmp_path_factory.mktemp("unsharded")
    run_py(*run_args(split, base / "cache", f"hydra.run.dir={base / 'run'}", PROBE))
    return read_json(base / "run" / "summary.json")


# every cluster job carries the probe (tests.support.probe); it does nothing unless TEA_PROBE_LOG is set, and it
# keeps the config (hash) of all runs here identical
PROBE = "+callbacks.probe._target_=tests.support.probe.Probe"
