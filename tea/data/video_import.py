"""Turn camera videos into A2A-format episodes: ``tea-import VIDEO... --out ROOT --place garden`` (docs/datasets.md,
"Your own recordings").

For each 0.2 s tick before the video's end, the frame shown then (the last whose decoder timestamp is <= t), resized
to ``--size``; ``info.json`` and ``label.json`` templates that ``tea-validate`` names until they are filled in. An
episode is written into a temporary folder and renamed into place when whole; an existing one is never overwritten.
"""

from __future__ import annotations

import argparse
import errno
import json
import math
import os
import shutil
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator, Sequence

import cv2
import numpy as np
from tqdm import tqdm

from tea.core.types import STEP_MS, frame_name
from tea.data.a2a import FRAME_SIZE, PLACEHOLDER_INSTRUCTION, TEMPLATE_LABELS, parse_episode_dir_name

JPEG_QUALITY = 95
_EPS_MS = 0.5  # decoders report times as float ms (199.99999 for 0.2 s): a frame this close to a tick is shown there


class VideoImportError(ValueError):
    """A video that cannot be imported (unreadable, no frames); the message names it."""


@dataclass(frozen=True)
class Imported:
    video: Path
    episode: Path
    frames: int
    fps: float


def ticks_of(frames: Iterator[tuple[float, np.ndarray]], fps: float) -> Iterator[tuple[int, np.ndarray]]:
    """(tick, image) for every tick before the video's end, from (timestamp in ms, image) in decoding order: the
    image shown at tick k is the last one whose timestamp is <= 0.2 k s. The video ends one frame duration
    (1 / ``fps``) after its last frame's timestamp."""
    k, shown, last_ts = 0, None, None
    for ts, img in frames:
        if last_ts is not None and ts < last_ts:
            ts = last_ts  # a decoder glitch (a timestamp going back): keep the order
        while shown is not None and k * STEP_MS + _EPS_MS < ts:  # the next frame comes after tick k
            yield k, shown
            k += 1
        shown, last_ts = img, ts
    if shown is None:
        return
    end = last_ts + (1000.0 / fps if fps and fps > 0 else STEP_MS)
    while k * STEP_MS + _EPS_MS < end:
        yield k, shown
        k += 1


def _decoded(cap) -> Iterator[tuple[float, np.ndarray]]:
    index = 0
    fps = cap.get(cv2.CAP_PROP_FPS) or 0.0
    while True:
        ok, img = cap.read()
        if not ok:
            return
        ts = cap.get(cv2.CAP_PROP_POS_MSEC)
        if ts is None or ts < 0 or (index > 0 and ts == 0):  # no timestamps from this backend: the nominal rate
            ts = index * 1000.0 / fps if fps > 0 else index * STEP_MS
        yield float(ts), img
        index += 1


def next_index(root: Path, place: str) -> int:
    """1 + the largest n of ``{place}_{n}`` in root."""
    best = 0
    if root.is_dir():
        for p in root.iterdir():
            try:
                pl, n = parse_episode_dir_name(p.name, strict=False)
            except ValueError:
                continue
            if pl == place:
                best = max(best, n)
    return best + 1


def import_video(video: Path | str, root: Path | str, place: str, size: tuple[int, int] = FRAME_SIZE,
                 progress: bool = True, on_tick: Callable[[int], None] | None = None) -> Imported:
    """Import one video as the next ``{place}_{n}`` episode of ``root``; returns what was written."""
    video, root = Path(video), Path(root)
    if not video.is_file():
        raise VideoImportError(f"{video}: no such video file")
    cap = cv2.VideoCapture(str(video))
    if not cap.isOpened():
        raise VideoImportError(f"{video}: OpenCV cannot open it as a video")
    root.mkdir(parents=True, exist_ok=True)
    fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
    count = cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0
    expect = math.ceil((count / fps * 1000 - _EPS_MS) / STEP_MS) if fps > 0 and count > 0 else None  # ticks < end
    tmp = Path(tempfile.mkdtemp(prefix=f".{place}.tmp-", dir=root))  # hidden: no loader takes it for an episode
    bar = tqdm(total=expect, desc=video.name, unit="frame", file=sys.stderr, disable=not progress, leave=False)
    try:
        (tmp / "frames").mkdir()
        n = 0
        for k, img in ticks_of(_decoded(cap), fps):
            out = cv2.resize(img, tuple(size), interpolation=cv2.INTER_AREA) if img.shape[1::-1] != tuple(size) else img
            if not cv2.imwrite(str(tmp / "frames" / frame_name(k)), out, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY]):
                raise VideoImportError(f"{tmp / 'frames' / frame_name(k)}: could not write the frame")
            n += 1
            bar.update(1)
            if on_tick is not None:
                on_tick(k)
        if n == 0:
            raise VideoImportError(f"{video}: no frame could be decoded")
        episode = _place(tmp, root, place, video, fps, n)
    except BaseException:  # Ctrl-C included: no partial episode is left behind
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    finally:
        bar.close()
        cap.release()
    return Imported(video, episode, n, fps)


def _place(tmp: Path, root: Path, place: str, video: Path, fps: float, n: int) -> Path:
    """Write the JSON files and rename the folder into the next free ``{place}_{n}``, never over an existing one
    (a rename onto a folder that holds files fails: another import that took the name first makes this one retry)."""
    while True:
        name = f"{place}_{next_index(root, place)}"
        info = {"episode_id": name, "instruction": PLACEHOLDER_INSTRUCTION, "length": -1,
                "source_video": video.name, "source_fps": round(fps, 3), "frames": n}
        (tmp / "info.json").write_text(json.dumps(info, indent=2) + "\n", encoding="utf-8")
        (tmp / "label.json").write_text(json.dumps(TEMPLATE_LABELS, indent=2) + "\n", encoding="utf-8")
        target = root / name
        if os.path.lexists(target):
            continue
        try:
            os.rename(tmp, target)
            return target
        except OSError as e:
            if e.errno not in (errno.EEXIST, errno.ENOTEMPTY):
                raise


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="tea-import",
        description="Turn camera videos into A2A-format episodes ROOT/{place}_{n}/ (frames every 0.2 s, 640x360, "
                    "info.json and label.json templates); then fill in the instruction and label each episode "
                    "(tea-report label ROOT/EPISODE) and check with tea-validate ROOT.")
    ap.add_argument("videos", nargs="+", type=Path, metavar="VIDEO", help="video files (anything OpenCV reads)")
    ap.add_argument("--out", type=Path, required=True, metavar="ROOT", help="dataset root (created if missing)")
    ap.add_argument("--place", required=True, help="the place prefix of the episode folders, e.g. garden")
    ap.add_argument("--size", default=f"{FRAME_SIZE[0]}x{FRAME_SIZE[1]}", metavar="WxH",
                    help=f"frame size written (default {FRAME_SIZE[0]}x{FRAME_SIZE[1]}, A2A's)")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        parse_episode_dir_name(f"{args.place}_1", strict=False)
        w, h = (int(x) for x in args.size.lower().split("x"))
        if w <= 0 or h <= 0:
            raise ValueError
    except ValueError:
        print(f"tea-import: error: --place must be letters, digits, '-' or '_' starting with a letter (got "
              f"{args.place!r}) and --size WxH positive (got {args.size!r})", file=sys.stderr)
        return 2
    done = []
    try:
        for v in args.videos:
            r = import_video(v, args.out, args.place, (w, h), progress=not args.no_progress)
            done.append(r)
            print(f"{r.episode}: {r.frames} frames ({r.frames * STEP_MS / 1000:g} s) from {v} at {r.fps:g} fps")
    except VideoImportError as e:
        print(f"tea-import: error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"tea-import: interrupted; {len(done)} episode(s) written, no partial one", file=sys.stderr)
        return 130
    if done:
        print(f"next: write each instruction in info.json, label each episode (tea-report label "
              f"{done[0].episode}), then check: tea-validate {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
