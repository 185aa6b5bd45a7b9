"""Closed-loop files of a run folder: ``trajectory.json``, ``closed_loop.json``, ``topdown.png`` per episode,
the closed-loop ``evaluate.json`` (SR / NE from the simulator, so the summary, tables and trackers read it as
they read an open-loop run) and the summary's closed-loop block."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

from tea.core.jsonio import atomic_write_json, read_json
from tea.core.types import EpisodeResult, tick_time

from . import metrics

TRAJECTORY_FILE = "trajectory.json"
CLOSED_LOOP_FILE = "closed_loop.json"
TOPDOWN_FILE = "topdown.png"


def write_closed_loop(ep_dir: Path, episode, run, sim, n_subtasks: int | None):
    """Write the episode's trajectory.json and closed_loop.json (the top-down map is the ``topdown`` callback's);
    returns its EpisodeResult (closed-loop SR / NE)."""
    traj = sim.trajectory_json()
    atomic_write_json(Path(ep_dir) / TRAJECTORY_FILE, traj)
    m = metrics.episode_metrics(traj)
    atomic_write_json(Path(ep_dir) / CLOSED_LOOP_FILE, m)
    total = int(n_subtasks or 0)
    done = sum(1 for s in run.records[-1].states if s == "done") if run.records else 0
    isr = (total, total) if m["SR"] else (min(done, total), total)
    last = run.records[-1].tick if run.records else 0
    return EpisodeResult(
        episode_id=episode.episode_id, SR=int(m["SR"]), NE=float(m["NE"]), ISR=isr, stop_t=tick_time(last),
        type=str(m["end"] or "no_stop"), path_length=float(episode.length), label_stop_time=episode.label_stop_time,
    )


def read_closed_loop(run_dir: Path | str, episode_ids: Sequence[str] | None = None) -> list[dict[str, Any]]:
    """The ``closed_loop.json`` rows of a run folder (finished episodes only; all of them when ids is None)."""
    run_dir = Path(run_dir)
    paths = (sorted(run_dir.glob(f"*/{CLOSED_LOOP_FILE}")) if episode_ids is None
             else [run_dir / e / CLOSED_LOOP_FILE for e in episode_ids])
    return [read_json(p) for p in paths if p.is_file() and (p.parent / "evaluate.json").is_file()]


TOP_LEVEL = ("SPL", "oracle_SR", "collisions_per_episode", "collisions_per_m", "contact_s_per_episode",
             "early_stops", "early_stop_rate")


def closed_loop_summary(run_dir: Path | str, episode_ids: Sequence[str], cfg=None) -> dict[str, Any]:
    """The summary's closed-loop keys: the block ``closed_loop`` plus SPL, collisions, ... at the top level."""
    agg = metrics.aggregate(read_closed_loop(run_dir, episode_ids))
    out: dict[str, Any] = {"closed_loop": agg}
    out.update({k: agg[k] for k in TOP_LEVEL})
    if cfg is not None:
        out["sim"] = cfg.to_json()
    return out
