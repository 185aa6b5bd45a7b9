"""Generate a synthetic split in the exact A2A format, plus ground truth (see ``gt.py``).

Every episode draws from its own ``SeedSequence([seed, scene index, n])``: an episode's files depend only on
(seed, scene, n, parameters), never on generation order or worker count, and the same seed gives
byte-identical JSON and identical frames.
"""

from __future__ import annotations

import argparse
import ctypes
import hashlib
import json
import multiprocessing as mp
import os
import shutil
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from tea.core.jsonio import atomic_write_json
from tea.core.temps import remove_stale_temps
from tea.core.types import GROUND_CATEGORIES, SCENES, frame_name, tick_time, ticks_until
from tea.data.writer import write_episode

from .camera import Camera
from .gt import DEFAULT_ROBOTS, ROBOTS, traversability_lut
from .instructions import make_instruction
from .render import Renderer
from .trajectory import plan_trajectory
from .vocab import SCENE_GROUND_MIX
from .world import STUFF_IDS, build_world

GENERATOR_VERSION = 2  # bump whenever the output changes: cached splits are keyed by it
SUBTASK_COUNT_PROBS = {2: 0.45, 3: 0.25, 4: 0.2, 5: 0.1}  # both complexity groups about equally large
MANIFEST = "synth_manifest.json"
GROUND_FILE = "ground_categories.json"


@dataclass(frozen=True)
class SynthParams:
    episodes_per_scene: int
    seed: int = 0
    scenes: tuple[str, ...] = SCENES
    robots: tuple[str, ...] = DEFAULT_ROBOTS
    jpeg_quality: int = 90
    write_gt: bool = True

    def to_dict(self) -> dict:
        return {
            "generator_version": GENERATOR_VERSION,
            "episodes_per_scene": self.episodes_per_scene,
            "seed": self.seed,
            "scenes": list(self.scenes),
            "robots": list(self.robots),
            "jpeg_quality": self.jpeg_quality,
            "write_gt": self.write_gt,
        }


def _r(v: float, nd: int = 4) -> float:
    return round(float(v), nd)


def episode_rng(seed: int, scene: str, n: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(seed), SCENES.index(scene), int(n)]))


def episode_world(seed: int, scene: str, n: int):
    """The episode's random draws, in generation order: (subtask count, ground, trajectory, world, instruction,
    subtasks). Also used by the closed-loop simulator (``tea.sim``) to rebuild the world of a written episode."""
    rng = episode_rng(seed, scene, n)
    counts = list(SUBTASK_COUNT_PROBS)
    n_sub = int(rng.choice(counts, p=list(SUBTASK_COUNT_PROBS.values())))
    ground = str(rng.choice(GROUND_CATEGORIES, p=SCENE_GROUND_MIX[scene]))
    traj = plan_trajectory(rng, n_sub)
    world = build_world(rng, scene, ground, traj)
    instruction, subtasks = make_instruction(rng, world.landmarks, traj.turns, ground)
    return n_sub, ground, traj, world, instruction, subtasks


def generate_episode(root: Path, scene: str, n: int, params: SynthParams, camera: Camera | None = None) -> dict:
    """Write ``{root}/{scene}_{n}``; returns a small summary (id, ground, subtask count, frames)."""
    import cv2


    camera = camera or Camera()
    n_sub, ground, traj, world, instruction, subtasks = episode_world(params.seed, scene, n)
    eid = f"{scene}_{n}"
    length = round(traj.length, 3)
    ep = write_episode(root, eid, instruction, length, traj.labels, frames=None, jpeg_quality=params.jpeg_quality)

    stop = traj.stop_time
    last_tick = max(ticks_until(stop) + 3, ticks_until(stop + 0.4))
    renderer = Renderer(camera, world, texture_seed=params.seed)
    instances = {i: {"class": c, "height": 0.0} for c, i in STUFF_IDS.items()}
    instances.update({i: inst.to_dict() for i, inst in world.instances.items()})
    luts = {r: traversability_lut(r, instances) for r in params.robots}
    gt = ep / "gt"
    if params.write_gt:
        (gt / "instances").mkdir(parents=True, exist_ok=True)
        for r in params.robots:
            (gt / f"traversability_{r}").mkdir(parents=True, exist_ok=True)
    poses = []
    jpeg = [cv2.IMWRITE_JPEG_QUALITY, params.jpeg_quality]
    # masks are flat: RLE without filtering is fast and small; ids fit 8 bits in most episodes (the reader widens)
    png = [cv2.IMWRITE_PNG_COMPRESSION, 1, cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_RLE, cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_NONE]
    id_dtype = np.uint8 if max(instances) < 256 else np.uint16
    for k in range(last_tick + 1):
        pose = traj.pose_at(tick_time(k))
        poses.append([_r(pose[0]), _r(pose[1]), _r(pose[2], 5)])
        img, ids = renderer.render(pose)
        name = frame_name(k)
        if not cv2.imwrite(str(ep / "frames" / name), img, jpeg):
            raise OSError(f"could not write {ep / 'frames' / name}")
        if params.write_gt:
            pname = name[:-4] + ".png"
            cv2.imwrite(str(gt / "instances" / pname), ids.astype(id_dtype, copy=False), png)
            for r, lut in luts.items():
                cv2.imwrite(str(gt / f"traversability_{r}" / pname), lut[ids], png)
    if params.write_gt:
        atomic_write_json(gt / "instances.json", {str(i): instances[i] for i in sorted(instances)})
        atomic_write_json(
            gt / "gt.json",
            {
                "episode_id": eid,
                "scene": scene,
                "ground": ground,
                "subtask_count": n_sub,
                "complexity": "low" if n_sub == 2 else "high",
                "instruction": instruction,
                "subtasks": subtasks,
                "landmarks": [lm.to_dict() for lm in world.landmarks],
                "length": length,
                "label_stop_time": stop,
                "last_tick": last_tick,
                "speed_mps": _r(traj.speed),
                "rotation_dps": _r(np.degrees(traj.omega)),
                "corridor_width_m": _r(2 * world.corridor_half_width, 3),
                "robots": list(params.robots),
                "camera": camera.to_dict(),
                "generator_version": GENERATOR_VERSION,
                "seed": params.seed,
                "poses": poses,  # per tick: x, y (m), heading (rad) in the episode's world frame
            },
            indent=1,
        )
    return {"episode_id": eid, "ground": ground, "subtask_count": n_sub, "frames": last_tick + 1}


def _die_with_parent(parent: int) -> None:
    """Pool worker initializer: a worker must not outlive (and write into the temp folder of) a killed parent.
    Linux: the kernel sends SIGKILL when the parent dies (PR_SET_PDEATHSIG); the parent check covers the race
    where the parent died before this line ran."""

    if sys.platform.startswith("linux"):
        try:
            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # 1 = PR_SET_PDEATHSIG
        except (OSError, AttributeError):  # pragma: no cover - no libc prctl: the per-job check below remains
            pass
    if os.getppid() != parent:
        os._exit(1)


def _gen_one(args) -> dict:
    root, scene, n, params, parent = args if len(args) == 5 else (*args, None)
    if parent is not None and os.getppid() != parent:  # the parent died: write nothing more into its temp folder
        os._exit(1)
    return generate_episode(Path(root), scene, n, params)


def generate_split(out: Path | str, params: SynthParams, workers: int = 1, progress: bool = False) -> list[dict]:
    """Write every episode of the split into ``out`` (created), plus ``ground_categories.json`` and a manifest."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for r in params.robots:
        if r not in ROBOTS:
            raise ValueError(f"unknown robot identity {r!r}; known: {ROBOTS}")
    for s in params.scenes:
        if s not in SCENES:
            raise ValueError(f"unknown scene {s!r}; known: {SCENES}")
    pooled = workers > 1
    parent = os.getpid() if pooled else None  # pool workers check that their parent is still this process
    jobs = [(str(out), s, n, params, parent) for s in params.scenes for n in range(1, params.episodes_per_scene + 1)]
    summaries: list[dict] = []
    bar = None
    if progress:  # first use takes minutes: show it
        from tqdm import tqdm

        bar = tqdm(total=len(jobs), desc="synthetic split (first use)", unit="ep", file=sys.stderr, dynamic_ncols=True)
    try:
        if pooled and len(jobs) > 1:
            with mp.get_context("fork").Pool(workers, initializer=_die_with_parent, initargs=(parent,)) as pool:
                for s in pool.imap(_gen_one, jobs):
                    summaries.append(s)
                    if bar is not None:
                        bar.set_postfix_str(s["episode_id"], refresh=False)
                        bar.update(1)
        else:
            for job in jobs:
                summaries.append(_gen_one(job))
                if bar is not None:
                    bar.set_postfix_str(summaries[-1]["episode_id"], refresh=False)
                    bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    atomic_write_json(out / GROUND_FILE, {s["episode_id"]: s["ground"] for s in summaries})
    atomic_write_json(out / MANIFEST, {**params.to_dict(), "episodes": summaries})
    return summaries


def split_name(params: SynthParams) -> str:
    """Folder name from the generator version and every parameter (a changed parameter never reuses a split)."""
    blob = json.dumps(params.to_dict(), sort_keys=True).encode()
    h = hashlib.sha1(blob).hexdigest()[:10]
    return f"synth_v{GENERATOR_VERSION}_e{params.episodes_per_scene}_s{params.seed}_{h}"


def ensure_synthetic(cache_dir: Path | str, episodes_per_scene: int, seed: int, **kw) -> Path:
    """The split for these parameters under ``cache_dir``; generated on first use.

    Keyword options: ``scenes``, ``robots``, ``jpeg_quality``, ``write_gt``, ``workers``, ``progress`` (a bar on
    stderr, default on). The split is built in a hidden temp folder (``.NAME.tmp-PID``) and renamed into place when
    complete, so an interrupted run never leaves a folder that looks finished; temp folders of dead generators are
    removed on the next call.
    """
    workers = int(kw.pop("workers", 1))
    progress = bool(kw.pop("progress", True))
    for key in ("scenes", "robots"):
        if key in kw and kw[key] is not None:
            kw[key] = tuple(kw[key])
    kw = {k: v for k, v in kw.items() if v is not None}
    unknown = set(kw) - {"scenes", "robots", "jpeg_quality", "write_gt"}
    if unknown:
        raise TypeError(f"ensure_synthetic: unknown option(s) {sorted(unknown)}")
    params = SynthParams(episodes_per_scene=int(episodes_per_scene), seed=int(seed), **kw)

    cache_dir = Path(cache_dir)
    final = cache_dir / split_name(params)
    remove_stale_temps(cache_dir, depth=0)  # splits of killed generators (12-30 MB each); a live one's is kept
    if (final / MANIFEST).exists():
        return final
    cache_dir.mkdir(parents=True, exist_ok=True)
    tmp = cache_dir / f".{final.name}.tmp-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    try:
        print(f"generating the synthetic split into {final} (first use only) ...", file=sys.stderr)
        generate_split(tmp, params, workers=workers, progress=progress)
        try:
            os.rename(tmp, final)
        except OSError:
            if not (final / MANIFEST).exists():  # not a concurrent winner: a real error
                raise
            shutil.rmtree(tmp, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return final


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="tea-synth", description="Generate a synthetic A2A-format split with traversability ground truth.")
    ap.add_argument("--out", required=True, type=Path, help="output folder (the split root)")
    ap.add_argument("--episodes-per-scene", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--scenes", nargs="+", default=list(SCENES), choices=list(SCENES))
    ap.add_argument("--robots", nargs="+", default=list(DEFAULT_ROBOTS), choices=list(ROBOTS), help="traversability masks to write")
    ap.add_argument("--jpeg-quality", type=int, default=90)
    ap.add_argument("--no-gt", action="store_true", help="write only the A2A files")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--quiet", action="store_true")
    a = ap.parse_args(argv)
    params = SynthParams(a.episodes_per_scene, a.seed, tuple(a.scenes), tuple(a.robots), a.jpeg_quality, not a.no_gt)
    t0 = time.time()
    summ = generate_split(a.out, params, workers=a.workers, progress=not a.quiet)
    dt = time.time() - t0
    frames = sum(s["frames"] for s in summ)
    print(f"wrote {len(summ)} episodes, {frames} frames to {a.out} in {dt:.1f}s ({len(summ) / dt:.2f} episodes/s, {frames / dt:.1f} frames/s)")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
