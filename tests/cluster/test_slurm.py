"""The tea_slurm launcher against a real SLURM cluster (``scripts/ci_slurm.sh``): sharded jobs through sbatch
(submitit), their merge, ``shards=N``, and a job pre-empted mid-run that requeues and resumes."""

from __future__ import annotations

import os
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

from tea.runtime.merge import main as merge_main
from tests.cluster.conftest import PROBE, REPO, read_json, run_args, run_py
from tests.support.probe import read_events

pytestmark = [pytest.mark.cluster, pytest.mark.usefixtures("slurm_cluster")]

# no GPU and one CPU per job (the CI node has two); the job name finds the job in squeue
LAUNCHER = ["hydra/launcher=tea_slurm", "hydra.launcher.gpus_per_node=0", "hydra.launcher.mem_gb=null",
            "hydra.launcher.cpus_per_task=1", "hydra.launcher.timeout_min=30"]


def _job_folder(sweep: Path) -> Path:
    (folder,) = {p.parent for p in sweep.glob("*/shard-0-of-*")}
    return folder


def test_sharded_run_through_sbatch_merges_to_the_unsharded_summary(split, unsharded, tmp_path):
    sweep = tmp_path / "sweep"
    name = f"tea-shards-{uuid.uuid4().hex[:8]}"
    p = run_py("-m", *LAUNCHER, f"hydra.launcher.name={name}", *run_args(split, tmp_path / "cache", PROBE),
               f"hydra.sweep.dir={sweep}", "shard=0/2,1/2")
    job = _job_folder(sweep)
    shards = [job / "shard-0-of-2", job / "shard-1-of-2"]
    # SLURM ran them: submitit's folder holds one log per SLURM job, written on the node
    logs = sorted((sweep / ".submitit").glob("*/*_log.out"))
    assert len(logs) == 2 and all("submitit INFO" in f.read_text() for f in logs)
    for d in shards:
        s, j = read_json(d / "summary.json"), read_json(d / "job.json")
        assert s["count"] == 2 and j["status"] == "completed" and j["objective"] == s["SR"]
    # each job's line shows its own shard's figures (the shard's folder, not the jobs' shared one)
    lines = "\n".join(f.read_text() for f in logs)
    for d in shards:
        s = read_json(d / "summary.json")
        assert f"SR {s['SR']:.3f}  NE {s['NE']:.3f}  ISR {s['ISR']:.3f}" in lines and f"-> {d}" in lines
    # the launcher's completion merged them, exactly as tea-merge does
    assert "merged 2 shards" in p.stdout
    assert read_json(job / "summary.json") == unsharded
    out = tmp_path / "merged"
    assert merge_main([str(out), *map(str, shards), "--quiet"]) == 0
    assert read_json(out / "summary.json") == unsharded


def test_shards_n_launches_every_shard_and_writes_the_merged_folder(split, unsharded, tmp_path):
    sweep = tmp_path / "sweep"
    p = run_py("-m", *LAUNCHER, f"hydra.launcher.name=tea-n-{uuid.uuid4().hex[:8]}",
               *run_args(split, tmp_path / "cache", PROBE), f"hydra.sweep.dir={sweep}", "shards=3")
    job = _job_folder(sweep)
    assert sorted(d.name for d in job.glob("shard-*")) == ["shard-0-of-3", "shard-1-of-3", "shard-2-of-3"]
    assert len(list((sweep / ".submitit").glob("*/*_log.out"))) == 3  # three SLURM jobs
    assert read_json(job / "summary.json") == unsharded
    assert read_json(job / "run.json")["merged_shards"] == ["0/3", "1/3", "2/3"]
    assert "merged 3 shards" in p.stdout


def _squeue(name: str) -> list[str]:
    out = subprocess.run(["squeue", "-h", "-n", name, "-o", "%i %T"], capture_output=True, text=True, timeout=30)
    return out.stdout.split()


def _wait(what: str, cond, timeout_s: float = 240):
    """Poll ``cond`` until it gives something truthy; a bounded wait for an event, never a sleep to order events."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        got = cond()
        if got:
            return got
        time.sleep(0.2)
    pytest.fail(f"timed out after {timeout_s:.0f} s waiting for {what}")


def test_preempted_job_requeues_and_resumes_without_running_an_episode_twice(split, unsharded, tmp_path):
    """USR2, the signal SLURM sends before pre-emption (tea_slurm's `signal_delay_s`), is what submitit listens
    for: it checkpoints the job, `scontrol requeue`s it and exits; the requeued job resumes the run folder."""
    sweep, events = tmp_path / "sweep", tmp_path / "probe.jsonl"
    name = f"tea-requeue-{uuid.uuid4().hex[:8]}"
    hold = 2  # the probe holds the 3rd episode of the first attempt: two are finished when the signal comes
    cmd = ["-m", *LAUNCHER, f"hydra.launcher.name={name}", *run_args(split, tmp_path / "cache", PROBE),
           f"hydra.sweep.dir={sweep}"]
    env = {"TEA_PROBE_LOG": str(events), "TEA_PROBE_HOLD_AT": str(hold)}
    launcher = subprocess.Popen([sys.executable, "run.py", *cmd], cwd=REPO, env={**os.environ, **env},
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        _wait("the probe to hold an episode", lambda: any(e["event"] == "held" for e in read_events(events)))
        (run_dir,) = {p.parent for p in sweep.glob("*/run.json")}
        done_before = {e["episode"] for e in read_events(events) if e["event"] == "end"}
        assert len(done_before) == hold
        stamps = {eid: (run_dir / eid / "evaluate.json").stat().st_mtime_ns for eid in done_before}
        job_id = _squeue(name)[0]
        subprocess.run(["scancel", "--signal=USR2", job_id], check=True, timeout=30)
        # a requeued job may start again once its credential expired (ci_slurm.sh: cred_expire=10 s; SLURM's
        # default is 120 s)
        out, _ = launcher.communicate(timeout=300)
    finally:
        if launcher.poll() is None:
            launcher.kill()
            subprocess.run(["scancel", "-n", name], timeout=30)
    assert launcher.returncode == 0, out[-3000:]
    ev = read_events(events)
    assert {e["attempt"] for e in ev} == {0, 1}  # the same SLURM job ran again (SLURM_RESTART_COUNT=1)
    ends = [e["episode"] for e in ev if e["event"] == "end"]
    assert sorted(ends) == sorted(set(ends)) and len(ends) == unsharded["count"]  # each episode finished once
    assert not done_before & {e["episode"] for e in ev if e["attempt"] == 1}  # finished ones were not rerun
    assert all((run_dir / eid / "evaluate.json").stat().st_mtime_ns == t for eid, t in stamps.items())
    log = "\n".join(f.read_text() for f in (sweep / ".submitit").glob("*/*_log.err"))
    assert "Caught signal SIGUSR2" in log and "preempted" in log
    assert read_json(run_dir / "summary.json") == unsharded
    assert not read_json(run_dir / "summary.json").get("interrupted")
