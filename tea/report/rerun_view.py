"""A run's episodes as Rerun recordings (``.rrd``), to watch an episode unfold in the Rerun viewer.

    tea-report rerun RUN_DIR [--episode ID ...] [--out DIR] [--data ROOT]     -> RUN_DIR/rerun/<episode>.rrd
    rerun RUN_DIR/rerun/farm_1.rrd                                           (the viewer; rerun-sdk, ".[viewer]")

One recording per episode on the timelines ``tick`` (0.2 s apart) and ``time``: ``camera/frame`` (what the agent
saw: the dataset's frame, closed loop the rendered one of the steps with saved evidence) under ``camera/zone`` (the
trapezoid Z = (t_z, b_z, h_z) of the run's config); ``action/predicted``, ``action/decided`` (before a rethink) and
``action/label`` as text, ``action/code/*`` as numbers to plot (0 FORWARD, 1 LEFT, 2 RIGHT, 3 STOP);
``subtasks/state``; ``tea/overlay`` (the TEA map of the steps with saved evidence, the zone over it), ``tea/s_plus``,
``tea/s_minus``, ``tea/alarm`` (0 | 1) and ``tea/rethink``; closed loop, ``world/...`` (the top-down pose, path so
far, labelled path and goal). A default ``blueprint`` lays them out. The Rerun SDK is imported here only (the
``[viewer]`` extra).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any, Sequence

from tea.core.errors import require_extra
from tea.core.geometry import B_Z, H_Z, T_Z, zone_polygon
from tea.core.types import AGENT_ACTIONS
from tea.score.protocol import label_action_at
from tea.report.episodes import _json, dataset_episode, dataset_root, episode_dirs, iter_evidence, read_steps
from tea.report.episodes import run_config

TICK_S = 0.2
OUT_DIR = "rerun"
ZONE_DEFAULT = {"t_z": T_Z, "b_z": B_Z, "h_z": H_Z}


def _code(action: str | None) -> float | None:
    return float(AGENT_ACTIONS.index(action)) if action in AGENT_ACTIONS else None


def _states_text(states: Any) -> str:
    return ", ".join(f"{i} {s}" for i, s in enumerate(states or (), 1)) or "-"


def _zone(run_dir: Path) -> dict[str, float]:
    tea = (run_config(run_dir) or {}).get("tea") or {}
    return {k: float(tea.get(k, v)) for k, v in ZONE_DEFAULT.items()}


def blueprint(closed_loop: bool):
    """The layout the viewer opens with: the camera with the zone and the TEA map side by side, S+ / S- / alarm
    and the action codes as plots, the actions, subtask states and rethinks as a log (and the top-down view)."""
    import rerun.blueprint as rrb

    images = [rrb.Spatial2DView(origin="camera", name="camera + alarming zone"),
              rrb.Spatial2DView(origin="tea/overlay", name="TEA traversability map")]
    if closed_loop:
        images.append(rrb.Spatial2DView(origin="world", name="top-down: pose, path, goal"))
    plots = rrb.Vertical(
        rrb.TimeSeriesView(origin="tea", contents=["$origin/s_plus", "$origin/s_minus", "$origin/alarm"],
                           name="S+ / S- in the zone, alarm"),
        rrb.TimeSeriesView(origin="action/code", name="action: predicted vs label (0 FWD 1 LEFT 2 RIGHT 3 STOP)"))
    logs = rrb.Vertical(
        rrb.TextDocumentView(origin="instruction", name="instruction"),
        rrb.TextLogView(origin="/", contents=["action/predicted", "action/decided", "action/label",
                                              "subtasks/state", "tea/rethink"], name="actions, subtasks, rethinks"),
        row_shares=[1, 4])
    return rrb.Blueprint(rrb.Vertical(rrb.Horizontal(*images), rrb.Horizontal(plots, logs), row_shares=[3, 2]),
                         rrb.TimePanel(timeline="tick"), collapse_panels=True)


def write_episode(run_dir: Path, ep_dir: Path, out: Path, data_root: Path | None) -> dict[str, int]:
    """One episode's recording at ``out``; returns what was logged per entity (for the console line)."""
    require_extra("tea-report rerun", "viewer", "rerun")
    import rerun as rr

    episode = dataset_episode(data_root, ep_dir.name)  # None: every logged step, without frames
    zone = _zone(run_dir)
    evidence = {d.get("time"): folder for folder, d in iter_evidence(ep_dir)}
    traj = _json(ep_dir / "trajectory.json", None)
    closed_loop = traj is not None  # only closed-loop runs write trajectory.json
    out.parent.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream("tea-agrivln", recording_id=f"{run_dir.name}/{ep_dir.name}")
    rec.save(str(out), default_blueprint=blueprint(bool((traj or {}).get("poses"))))
    counts: dict[str, int] = {}

    def log(entity: str, value: Any, static: bool = False) -> None:
        rec.log(entity, value, static=static)
        counts[entity] = counts.get(entity, 0) + 1

    info = _json(ep_dir / "episode.json", {}) or {}
    instruction = getattr(episode, "instruction", None) or info.get("instruction")
    if instruction:
        log("instruction", rr.TextDocument(str(instruction)), static=True)
    if traj:
        if traj.get("gt_path"):
            log("world/gt_path", rr.LineStrips2D([traj["gt_path"]], colors=[[120, 120, 120]]), static=True)
        if traj.get("goal"):
            log("world/goal", rr.Points2D([traj["goal"][:2]], colors=[[0, 160, 0]], radii=0.3), static=True)
    poses = (traj or {}).get("poses") or []
    size, poly = None, []
    for step in read_steps(ep_dir):
        tick = step.get("tick")
        if not isinstance(tick, int):
            continue
        rec.set_time("tick", sequence=tick)
        rec.set_time("time", duration=tick * TICK_S)
        folder = evidence.get(step.get("time"))
        frame = None
        if closed_loop:  # the simulator rendered what the agent saw: the dataset's frames are not it
            if folder is not None and (folder / "image.jpg").is_file():
                frame = folder / "image.jpg"
        elif episode is not None:
            try:
                frame = episode.frame_path(tick)
            except KeyError:
                frame = None
        if frame is not None and frame.is_file():
            log("camera/frame", rr.EncodedImage(path=frame))
            if size is None:
                import cv2

                img = cv2.imread(str(frame))
                size = img.shape[:2] if img is not None else None
                if size is not None:
                    poly = zone_polygon(size[0], size[1], **zone).tolist()
            if size is not None:
                log("camera/zone", rr.LineStrips2D([poly + poly[:1]], colors=[[255, 200, 0]], radii=1.5))
        action, decided = step.get("action"), (step.get("decision") or {}).get("action")
        log("action/predicted", rr.TextLog(str(action)))
        if decided and decided != action:
            log("action/decided", rr.TextLog(str(decided)))
        label = label_action_at(episode.labels, tick) if episode is not None and not closed_loop else None
        if label:
            log("action/label", rr.TextLog(label))
        for name, value in (("action/code/predicted", _code(action)), ("action/code/label", _code(label))):
            if value is not None:
                log(name, rr.Scalars(value))
        log("subtasks/state", rr.TextLog(_states_text(step.get("states"))))
        if step.get("s_minus") is not None:  # TEA ran at this step
            log("tea/s_plus", rr.Scalars(float(step.get("s_plus") or 0.0)))
            log("tea/s_minus", rr.Scalars(float(step["s_minus"])))
            log("tea/alarm", rr.Scalars(1.0 if step.get("alarm") else 0.0))
        if folder is not None and (folder / "map.png").is_file():
            log("tea/overlay", rr.EncodedImage(path=folder / "map.png"))
            if size is not None:  # the map is drawn without the zone (tea.draw_zone_in_map): the viewer adds it
                log("tea/overlay/zone", rr.LineStrips2D([poly + poly[:1]], colors=[[255, 200, 0]], radii=1.5))
        if step.get("rethink"):
            re = step["rethink"] or {}
            log("tea/rethink", rr.TextLog(f"{decided} -> {re.get('action')}: {re.get('thought') or ''}",
                                          level="WARN"))
        if poses:  # poses[0] is the start, poses[k + 1] the pose after step k
            upto = poses[: min(tick + 2, len(poses))]
            log("world/path", rr.LineStrips2D([[p[:2] for p in upto]], colors=[[31, 119, 180]]))
            log("world/pose", rr.Points2D([upto[-1][:2]], colors=[[31, 119, 180]], radii=0.15))
    rec.flush()
    rec.disconnect()
    return counts


def export_run(run_dir: Path | str, episodes: Sequence[str] | None = None, out: Path | str | None = None,
               data_root: Path | None = None) -> dict[str, Path]:
    """episode id -> the .rrd written (every finished episode, or ``episodes``)."""
    run_dir = Path(run_dir)
    out = Path(out) if out else run_dir / OUT_DIR
    root = data_root if data_root is not None else dataset_root(run_dir)
    dirs = {d.name: d for d in episode_dirs(run_dir)}
    if episodes:
        missing = [e for e in episodes if e not in dirs]
        if missing:
            raise KeyError(f"{run_dir}: no finished episode {', '.join(missing)} (it has {', '.join(sorted(dirs))})")
        dirs = {e: dirs[e] for e in episodes}
    written = {}
    for eid, d in dirs.items():
        write_episode(run_dir, d, out / f"{eid}.rrd", root)
        written[eid] = out / f"{eid}.rrd"
    return written


def main(argv: Sequence[str] | None = None, prog: str = "python -m tea.report.rerun_view") -> int:
    ap = argparse.ArgumentParser(prog=prog, description="Write a Rerun recording (.rrd) per episode of a run: "
                                 "frames, actions, subtask states, TEA's zone, S+ / S-, alarms, rethinks.")
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("--episode", action="append", help="only this episode (repeatable); default: every one")
    ap.add_argument("--out", type=Path, help="folder for the .rrd files (default: RUN_DIR/rerun/)")
    ap.add_argument("--data", type=Path, help="the dataset root, when the run's config.yaml no longer finds it")
    a = ap.parse_args(argv)
    if not (a.run_dir / "run.json").is_file() and not (a.run_dir / "summary.json").is_file():
        print(f"{a.run_dir}: not a run folder (no run.json / summary.json)", file=sys.stderr)
        return 2
    try:
        written = export_run(a.run_dir, a.episode, a.out, a.data)
    except KeyError as e:
        print(str(e).strip("'\""), file=sys.stderr)
        return 2
    except ImportError as e:  # MissingExtra: one line naming the extra
        print(f"tea-report rerun: {e}", file=sys.stderr)
        return 2
    if not written:
        print(f"{a.run_dir}: no finished episodes", file=sys.stderr)
        return 1
    root = dataset_root(a.run_dir) if a.data is None else a.data
    if root is None:
        print("  (the run's dataset was not found: recordings without frames; --data ROOT adds them)")
    for eid, p in written.items():
        print(f"{eid}: {p}")
    print(f"view one: rerun {next(iter(written.values()))}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
