"""Generate a synthetic split in the exact A2A format, plus ground truth (see ``gt.py``).

Every episode draws from its own ``SeedSequence([seed, scene index, n])``: its bytes depend only on (seed, scene,
n, parameters), never on generation order or worker count. A preset (``presets.py``) fixes the split's size and
each episode's ground category and subtask count. Resumable and interruptible: each episode appears by one rename
(docs/performance.md, "A2A-scale synthetic split").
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
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Annotated, Literal, Sequence

import numpy as np

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX
    fcntl = None

from tea.core.jsonio import atomic_write_json
from tea.core.params import NEUTRAL, NONNEG, ONE_UP, PERCENT
from tea.core.temps import remove_stale_temps, stale_temps
from tea.core.types import GROUND_CATEGORIES, SCENES, frame_name, horizon_tick, tick_time, ticks_until
from tea.data.writer import write_episode

from .camera import Camera
from .gt import DEFAULT_ROBOTS, ROBOTS, traversability_lut
from .instructions import make_instruction
from .presets import PRESETS, get_preset, scene_assignment
from .render import Renderer
from .trajectory import plan_trajectory
from .vocab import SCENE_GROUND_MIX
from .world import STUFF_IDS, build_world

GENERATOR_VERSION = 3  # 3: frames to the released loop's horizon. Bump whenever the output changes: cached splits are keyed by it
SUBTASK_COUNT_PROBS = {2: 0.45, 3: 0.25, 4: 0.2, 5: 0.1}  # both complexity groups about equally large
MANIFEST = "synth_manifest.json"
GROUND_FILE = "ground_categories.json"


@dataclass(frozen=True)
class SynthParams:
    episodes_per_scene: int
    seed: int = 0
    scenes: tuple[Literal[SCENES], ...] = SCENES
    robots: tuple[Literal[ROBOTS], ...] = DEFAULT_ROBOTS
    jpeg_quality: Annotated[int, PERCENT] = 90
    write_gt: bool = True
    preset: str | None = None  # a name in presets.PRESETS: per-scene quotas of ground category and subtask count

    def __post_init__(self) -> None:  # the Python API's check, before any episode (run.py's schema checks the config)
        for what, got, known in (("scene", self.scenes, SCENES), ("robot identity", self.robots, ROBOTS)):
            for x in got:
                if x not in known:
                    raise ValueError(f"unknown {what} {x!r}; known: {known}")

    def to_dict(self) -> dict:
        d = {"generator_version": GENERATOR_VERSION, **asdict(self), "scenes": list(self.scenes),
             "robots": list(self.robots)}
        if self.preset is None:  # absent without one, so a preset-less split keeps its name and manifest
            del d["preset"]
        return d

    def assignment(self, scene: str, n: int) -> tuple[int, str] | None:
        """(subtask count, ground) the preset gives episode ``n`` of ``scene``; None without a preset."""
        if self.preset is None:
            return None
        return scene_assignment(self.preset, self.seed, scene, self.episodes_per_scene)[n - 1]


def _r(v: float, nd: int = 4) -> float:
    return round(float(v), nd)


def episode_rng(seed: int, scene: str, n: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(seed), SCENES.index(scene), int(n)]))


def _first_draws(rng: np.random.Generator, scene: str) -> tuple[int, str]:
    n_sub = int(rng.choice(list(SUBTASK_COUNT_PROBS), p=list(SUBTASK_COUNT_PROBS.values())))
    return n_sub, str(rng.choice(GROUND_CATEGORIES, p=SCENE_GROUND_MIX[scene]))


def episode_world(seed: int, scene: str, n: int, assigned: tuple[int, str] | None = None):
    """The episode's random draws, in generation order: (subtask count, ground, trajectory, world, instruction,
    subtasks). ``assigned`` (a preset's (subtask count, ground)) replaces the first two draws, which are still made so
    the rest of the stream is where it always is. Also used by the closed-loop simulator (``tea.sim``) to rebuild
    the world of a written episode."""
    rng = episode_rng(seed, scene, n)
    n_sub, ground = _first_draws(rng, scene)
    if assigned is not None:
        n_sub, ground = int(assigned[0]), str(assigned[1])
    traj = plan_trajectory(rng, n_sub)
    world = build_world(rng, scene, ground, traj)
    instruction, subtasks = make_instruction(rng, world.landmarks, traj.turns, ground)
    return n_sub, ground, traj, world, instruction, subtasks


def generate_episode(root: Path, scene: str, n: int, params: SynthParams, camera: Camera | None = None) -> dict:
    """Write ``{root}/{scene}_{n}``; returns a small summary (id, ground, subtask count, frames)."""
    import cv2

    camera = camera or Camera()
    n_sub, ground, traj, world, instruction, subtasks = episode_world(params.seed, scene, n, params.assignment(scene, n))
    eid = f"{scene}_{n}"
    length = round(traj.length, 3)
    ep = write_episode(root, eid, instruction, length, traj.labels, frames=None, jpeg_quality=params.jpeg_quality)

    stop = traj.stop_time
    last_tick = _last_tick(stop)
    renderer = Renderer(camera, world, texture_seed=params.seed)
    instances = {i: {"class": c, "height": 0.0} for c, i in STUFF_IDS.items()}
    instances.update({i: inst.to_dict() for i, inst in world.instances.items()})
    luts = {r: traversability_lut(r, instances) for r in params.robots}
    if max(instances) < 256:  # 8-bit ids: a 256-entry table for cv2.LUT (ids above the largest never occur)
        luts = {r: np.pad(lut, (0, 256 - len(lut))) for r, lut in luts.items()}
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
            stored = ids.astype(id_dtype, copy=False)
            cv2.imwrite(str(gt / "instances" / pname), stored, png)
            for r, lut in luts.items():
                cv2.imwrite(str(gt / f"traversability_{r}" / pname), cv2.LUT(stored, lut) if lut.size == 256 else lut[ids], png)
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


class GenerationInterrupted(KeyboardInterrupt):
    """Ctrl-C (or SIGINT) during generation. Every finished episode stays on disk; the message says how many and
    that the same command continues from them."""


_PARENT: int | None = None  # a pool worker's parent (the pool's server process), checked before each episode


def _init_worker() -> None:
    """Pool worker initializer: Ctrl-C is the parent's (it stops the pool and prints one line), and a worker must
    not outlive its parent. Linux: the kernel sends SIGKILL when the parent dies (PR_SET_PDEATHSIG); the parent
    check before each episode covers the platforms without it."""
    global _PARENT
    import cv2

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    cv2.setNumThreads(1)  # one process per core: OpenCV's own threads would only contend (bytes are the same)
    if sys.platform.startswith("linux"):
        try:
            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # 1 = PR_SET_PDEATHSIG
        except (OSError, AttributeError):  # pragma: no cover - no libc prctl: the per-job check remains
            pass
    _PARENT = os.getppid()


def _gen_one(job) -> dict:
    root, scene, n, params = job
    if _PARENT is not None and os.getppid() != _PARENT:  # the parent died: write nothing more
        os._exit(1)
    return write_episode_atomic(Path(root), scene, n, params)


def write_episode_atomic(root: Path, scene: str, n: int, params: SynthParams) -> dict:
    """``generate_episode`` into ``{root}/.{id}.tmp-{PID}``, then one rename to ``{root}/{id}``: an episode folder
    exists complete or not at all. A folder a concurrent generator renamed first is kept (it has the same bytes)."""
    eid = f"{scene}_{n}"
    tmp = root / f".{eid}.tmp-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    try:
        summary = generate_episode(tmp, scene, n, params)
        try:
            os.rename(tmp / eid, root / eid)
        except OSError:
            if episode_on_disk(root, scene, n, params) is None:
                raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return summary


def _last_tick(stop: float) -> int:
    """The last frame written: for either reference horizon (``loop.horizon``; the released one ends later unless
    stop + 0.4 s is whole)."""
    return max(ticks_until(stop) + 3, horizon_tick(stop, "exact"), horizon_tick(stop, "released"))


def episode_on_disk(root: Path, scene: str, n: int, params: SynthParams) -> dict | None:
    """The summary of episode ``n`` of ``scene`` when ``root`` holds it complete, else None. Episodes appear by one
    rename, so this only meets a hand-damaged one: it checks the files exist (frames and GT masks up to the last
    tick), not their bytes."""
    eid = f"{scene}_{n}"
    ep = root / eid
    try:
        frames = set(os.listdir(ep / "frames"))
        labels = json.loads((ep / "label.json").read_text(encoding="utf-8"))
        if not (ep / "info.json").is_file():
            return None
        if params.write_gt:
            gt = json.loads((ep / "gt" / "gt.json").read_text(encoding="utf-8"))
            count, ground, n_sub = int(gt["last_tick"]) + 1, str(gt["ground"]), int(gt["subtask_count"])
            for sub in ["instances", *(f"traversability_{r}" for r in params.robots)]:
                if len(os.listdir(ep / "gt" / sub)) < count:
                    return None
            if not (ep / "gt" / "instances.json").is_file():
                return None
        else:
            count = _last_tick(float(labels[-1]["time_range"][0])) + 1
            n_sub, ground = params.assignment(scene, n) or _first_draws(episode_rng(params.seed, scene, n), scene)
    except (OSError, ValueError, KeyError, IndexError, TypeError):
        return None
    if any(frame_name(k) not in frames for k in range(count)):
        return None
    return {"episode_id": eid, "ground": ground, "subtask_count": n_sub, "frames": count}


PARAMS_FILE = ".synth_params.json"  # the parameters of a split being generated (a resume must not mix two)


def _claim(out: Path, params: SynthParams) -> None:
    """Record the split's parameters in ``out``, or refuse when ``out`` holds (part of) a split of others."""
    want = params.to_dict()
    for name in (MANIFEST, PARAMS_FILE):
        f = out / name
        if f.is_file():
            try:
                have = json.loads(f.read_text(encoding="utf-8"))
            except (OSError, ValueError):
                continue
            have = {k: v for k, v in have.items() if k != "episodes"}
            if have != want:
                diff = sorted(k for k in want.keys() | have.keys() if want.get(k) != have.get(k))
                raise ValueError(f"{out} holds a synthetic split with other parameters ({', '.join(diff)}): "
                                 "choose another folder or remove it")
            return
    atomic_write_json(out / PARAMS_FILE, want)


def generate_split(out: Path | str, params: SynthParams, workers: int = 1, progress: bool = False,
                   desc: str = "synthetic split") -> list[dict]:
    """Write every episode of the split into ``out`` (created), plus ``ground_categories.json`` and a manifest.

    Resumable: episodes already in ``out`` are kept and only the missing ones generated (a damaged one is
    regenerated); ``out`` holding a split of other parameters is refused. ``workers`` processes (0: every core).
    Ctrl-C stops the workers at once and raises ``GenerationInterrupted`` (finished episodes stay)."""
    out = Path(out)
    if params.preset is not None:
        get_preset(params.preset)
    out.mkdir(parents=True, exist_ok=True)
    _claim(out, params)
    remove_stale_temps(out, depth=0)  # episodes half-written by killed workers
    keys = [(s, n) for s in params.scenes for n in range(1, params.episodes_per_scene + 1)]
    done: dict[str, dict] = {}
    todo = []
    for s, n in keys:
        summary = episode_on_disk(out, s, n, params)
        if summary is not None:
            done[summary["episode_id"]] = summary
            continue
        if (out / f"{s}_{n}").exists():  # damaged by hand: made again
            print(f"{out / f'{s}_{n}'}: incomplete, generating it again", file=sys.stderr)
            shutil.rmtree(out / f"{s}_{n}")
        todo.append((str(out), s, n, params))
    if int(workers) <= 0:  # every core this process may use
        workers = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(keys), initial=len(done), desc=desc, unit="ep", file=sys.stderr, dynamic_ncols=True)

    def finished(summary: dict) -> None:
        done[summary["episode_id"]] = summary
        if bar is not None:
            bar.set_postfix_str(summary["episode_id"], refresh=False)
            bar.update(1)

    try:
        if workers > 1 and len(todo) > 1:
            # forkserver: no fork of a parent that may run threads (the run's own pools, tqdm's monitor)
            pool = mp.get_context("forkserver").Pool(min(workers, len(todo)), initializer=_init_worker)
            try:
                for summary in pool.imap_unordered(_gen_one, todo):
                    finished(summary)
                pool.close()
            except BaseException:
                pool.terminate()
                raise
            finally:
                pool.join()
        else:
            for job in todo:
                finished(_gen_one(job))
    except KeyboardInterrupt:
        for tmp in stale_temps(out, depth=0):  # the stopped workers' half-written episodes (quietly: one line)
            shutil.rmtree(tmp, ignore_errors=True)
        have = sum((out / f"{s}_{n}").is_dir() for s, n in keys)  # also those renamed as the pool stopped
        raise GenerationInterrupted(
            f"split generation interrupted: {have} of {len(keys)} episodes are in {out}; "
            "the same command continues from them") from None
    finally:
        if bar is not None:
            bar.close()
    summaries = [done[f"{s}_{n}"] for s, n in keys]
    atomic_write_json(out / GROUND_FILE, {s["episode_id"]: s["ground"] for s in summaries})
    atomic_write_json(out / MANIFEST, {**params.to_dict(), "episodes": summaries})
    (out / PARAMS_FILE).unlink(missing_ok=True)
    return summaries


def split_name(params: SynthParams) -> str:
    """Folder name from the generator version and every parameter (a changed parameter never reuses a split)."""
    blob = json.dumps(params.to_dict(), sort_keys=True).encode()
    h = hashlib.sha1(blob).hexdigest()[:10]
    return f"synth_v{GENERATOR_VERSION}_e{params.episodes_per_scene}_s{params.seed}_{h}"


def split_params(episodes_per_scene: int, seed: int, **kw) -> SynthParams:
    """The ``SynthParams`` of an ``ensure_synthetic`` call (or of its config node): its keyword options without the
    ones that change no byte (``workers``, ``progress``); None values are the defaults. With a preset the split's
    size is the preset's (``episodes_per_scene`` is then not used: the config's default of 2 must not shrink A2A)."""
    for key in ("scenes", "robots"):
        if key in kw and kw[key] is not None:
            kw[key] = tuple(kw[key])
    kw = {k: v for k, v in kw.items() if v is not None and k not in ("workers", "progress")}  # others: TypeError
    if kw.get("preset") is not None:
        episodes_per_scene = get_preset(kw["preset"]).episodes_per_scene
    return SynthParams(episodes_per_scene=int(episodes_per_scene), seed=int(seed), **kw)


def ensure_synthetic(cache_dir: Annotated[Path | str, NEUTRAL],
                     # episodes depend on (seed, scene, n) only: a larger split adds some
                     episodes_per_scene: Annotated[int, ONE_UP, NEUTRAL], seed: int, *,
                     workers: Annotated[int, NONNEG, NEUTRAL] = 0, progress: Annotated[bool, NEUTRAL] = True,
                     **kw) -> Path:
    """The split for these parameters under ``cache_dir``; generated on first use.

    Keyword options: ``SynthParams``' fields (with ``preset`` the split's size is the preset's), ``workers`` (0:
    every core), ``progress`` (a bar on stderr). Built in a hidden ``.NAME.partial`` folder renamed into place when
    complete (a later call continues it); concurrent calls for the same split wait on a file lock.
    """
    workers, progress = int(workers or 0), bool(progress)
    params = split_params(episodes_per_scene, seed, **kw)

    cache_dir = Path(cache_dir)
    final = cache_dir / split_name(params)
    remove_stale_temps(cache_dir, depth=0)  # whole-split temp folders (12-30 MB) of older versions' killed generators
    if (final / MANIFEST).exists():
        return final
    cache_dir.mkdir(parents=True, exist_ok=True)
    partial = cache_dir / f".{final.name}.partial"
    lock = cache_dir / f".{final.name}.lock"
    with open(lock, "a+") as fd:
        if fcntl is not None:  # not POSIX: episodes are still atomic, concurrent calls may both work
            fcntl.flock(fd, fcntl.LOCK_EX)
        if (final / MANIFEST).exists():  # a concurrent generator finished it while this one waited
            return final
        have = sum(1 for p in partial.iterdir() if not p.name.startswith(".")) if partial.is_dir() else 0
        more = f", continuing from {have} entries already written" if have else " (first use only)"
        print(f"generating the synthetic split into {final}{more} ...", file=sys.stderr)
        generate_split(partial, params, workers=workers, progress=progress,
                       desc="synthetic split" + (" (continued)" if have else " (first use)"))
        os.rename(partial, final)
        lock.unlink(missing_ok=True)
    return final


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="tea-synth", description="Generate a synthetic A2A-format split with traversability ground truth.")
    ap.add_argument("--out", required=True, type=Path, help="output folder (the split root); rerun to continue an interrupted one")
    ap.add_argument("--preset", choices=sorted(PRESETS), help="a benchmark's size and mix: a2a = 1,560 episodes, "
                    "260 per scene, A2A's ground categories and subtask counts (docs/performance.md)")
    ap.add_argument("--episodes-per-scene", type=int, default=None,
                    help="default 10, or the preset's size (given with --preset: the preset's mix at this size)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--scenes", nargs="+", default=list(SCENES), choices=list(SCENES))
    ap.add_argument("--robots", nargs="+", default=list(DEFAULT_ROBOTS), choices=list(ROBOTS), help="traversability masks to write")
    ap.add_argument("--jpeg-quality", type=int, default=90)
    ap.add_argument("--no-gt", action="store_true", help="write only the A2A files")
    ap.add_argument("--workers", type=int, default=0, help="generator processes (default 0: every core)")
    ap.add_argument("--quiet", action="store_true")
    a = ap.parse_args(argv)
    eps = a.episodes_per_scene or (PRESETS[a.preset].episodes_per_scene if a.preset else 10)
    params = SynthParams(eps, a.seed, tuple(a.scenes), tuple(a.robots), a.jpeg_quality, not a.no_gt, a.preset)
    t0 = time.time()
    stopped_by = [signal.SIGINT]

    def on_term(signum, _frame):  # kill / a scheduler's stop: as Ctrl-C (the pool stopped first, no worker traceback)
        stopped_by[0] = signum
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_term)
    try:
        summ = generate_split(a.out, params, workers=a.workers, progress=not a.quiet, desc="tea-synth")
    except GenerationInterrupted as e:
        print(f"tea-synth: {e}", file=sys.stderr)
        return 128 + int(stopped_by[0])
    except ValueError as e:
        print(f"tea-synth: {e}", file=sys.stderr)
        return 2
    dt = time.time() - t0
    frames = sum(s["frames"] for s in summ)
    print(f"wrote {len(summ)} episodes, {frames} frames to {a.out} in {dt:.1f}s ({len(summ) / dt:.2f} episodes/s, {frames / dt:.1f} frames/s)")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
