"""Rebuild the world of a written synthetic episode: the generator is deterministic in (seed, scene, n), so the
world, trajectory and camera come back exactly, and are checked against the poses stored in ``gt/gt.json``."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tea.core.jsonio import read_json
from tea.core.types import Episode, tick_time
from tea.data.synth.camera import Camera
from tea.data.synth.generate import GENERATOR_VERSION, MANIFEST, episode_world


class SceneError(ValueError):
    """An episode the simulator cannot rebuild (not synthetic, other generator version, mismatching poses)."""


@dataclass
class SyntheticScene:
    episode_id: str
    world: Any  # tea.data.synth.world.World
    traj: Any  # tea.data.synth.trajectory.Trajectory
    camera: Any  # tea.data.synth.camera.Camera
    texture_seed: int
    jpeg_quality: int

    @property
    def start(self) -> tuple[float, float, float]:
        return tuple(float(v) for v in self.traj.pose_at(0.0))

    @property
    def goal(self) -> tuple[float, float]:
        """The labelled stop position (the robot's pose when the label says [STOP])."""
        p = self.traj.stop_pose
        return float(p[0]), float(p[1])

    @property
    def speed(self) -> float:
        return float(self.traj.speed)

    @property
    def omega(self) -> float:
        return float(self.traj.omega)

    @property
    def gt_path(self):
        """(n, 2) the labelled path on the ground."""
        return self.traj.polyline()


def has_synthetic_gt(episode: Episode) -> bool:
    return episode.path is not None and (Path(episode.path) / "gt" / "gt.json").is_file()


def load_scene(episode: Episode) -> SyntheticScene:
    """The scene of a synthetic episode (``{ep}/gt/gt.json`` from ``tea-synth``). Raises SceneError naming the file."""

    if episode.path is None:
        raise SceneError(f"{episode.episode_id}: episode has no folder; closed loop needs a tea-synth episode")
    gt_file = Path(episode.path) / "gt" / "gt.json"
    gt = read_json(gt_file, lambda p, why: SceneError(
        f"{p}: {why}" + (": closed loop runs only on synthetic episodes (tea-synth)" if why == "missing file" else "")))
    if not isinstance(gt, dict):
        raise SceneError(f"{gt_file}: a JSON {type(gt).__name__}, expected an object")
    if gt.get("generator_version") != GENERATOR_VERSION:
        raise SceneError(f"{gt_file}: generator version {gt.get('generator_version')} != {GENERATOR_VERSION}: "
                         "regenerate the split")
    scene, _, n = episode.episode_id.rpartition("_")
    if not n.isdigit():
        raise SceneError(f"{gt_file}: episode id {episode.episode_id!r} is not {{scene}}_{{n}}")
    seed = int(gt["seed"])
    # the episode's recorded ground and subtask count: a preset assigns them (for other splits they are the draws)
    assigned = (int(gt["subtask_count"]), str(gt["ground"])) if "subtask_count" in gt and "ground" in gt else None
    _, _, traj, world, _, _ = episode_world(seed, scene, int(n), assigned)
    cam = gt.get("camera", {})
    camera = Camera()
    if cam and (cam.get("width"), cam.get("height"), cam.get("hfov_deg"), cam.get("mount_height_m"),
                cam.get("pitch_down_deg")) != (camera.width, camera.height_px, camera.hfov_deg, camera.mount_height,
                                               camera.pitch_deg):
        raise SceneError(f"{gt_file}: camera {cam} differs from the default camera the simulator renders with")
    _check_poses(gt_file, gt.get("poses") or [], traj)
    manifest = Path(episode.path).parent / MANIFEST
    quality = int(read_json(manifest).get("jpeg_quality", 90)) if manifest.is_file() else 90
    return SyntheticScene(episode.episode_id, world, traj, camera, seed, quality)


def _check_poses(gt_file: Path, poses: list, traj) -> None:
    for k in (0, len(poses) // 2, len(poses) - 1) if poses else ():
        p = traj.pose_at(tick_time(k))
        q = poses[k]
        if math.hypot(p[0] - q[0], p[1] - q[1]) > 1e-3 or abs(p[2] - q[2]) > 1e-4:
            raise SceneError(f"{gt_file}: rebuilt trajectory differs from the stored poses at tick {k} "
                             f"({p} vs {q}): generator code changed since the split was written")
