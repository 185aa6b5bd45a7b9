"""Check an A2A dataset on disk and report every problem: ``python -m tea.data.validate ROOT``.

Each problem is printed as ``{file}: {reason}`` (warnings as ``{file}: warning: {reason}``), then a summary
line ``N episodes, M with problems``. Exit code 1 when there is any error (with ``--strict``, any warning too).
A broken episode is reported and skipped; nothing in one episode can stop the run.

Errors are what would make the reader reject an episode or the evaluation go wrong (bad JSON, labels, missing
or undecodable frames, wrong size, duplicate ids). A frame over the run's size limit (``--max-frame-pixels``, the
runner's ``dataset.max_frame_pixels``, same default) is reported from its header and never decoded. Warnings are
oddities that do no harm to the protocol: stray files in ``frames/``, a first label segment that does not start at
0, ground entries for absent episodes.
"""

from __future__ import annotations

import argparse
import os
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Sequence

import numpy as np

from tea.core.types import Episode
from tea.data.a2a import (
    DEFAULT_MAX_FRAME_PIXELS,
    FRAME_SIZE,
    EpisodeError,
    episode_dirs,
    find_ground_file,
    frames_problem,
    info_problems,
    jpeg_problem,
    label_problems,
    list_frames,
    load_ground_categories,
    parse_episode_dir_name,
    parse_labels,
    read_json,
    select_episode_dirs,
    set_max_frame_pixels,
)

ERROR = "error"
WARNING = "warning"


@dataclass(frozen=True)
class Problem:
    path: Path  # the offending file or folder
    reason: str
    level: str = ERROR

    def __str__(self) -> str:
        tag = "" if self.level == ERROR else f"{self.level}: "
        return f"{self.path}: {tag}{self.reason}"


@dataclass
class Report:
    root: Path
    episodes: dict[Path, list[Problem]] = field(default_factory=dict)  # folder -> its problems, in order
    dataset_problems: list[Problem] = field(default_factory=list)  # root-level: empty, ground file, ...

    @property
    def problems(self) -> list[Problem]:
        out = [p for ps in self.episodes.values() for p in ps]
        return out + self.dataset_problems

    @property
    def errors(self) -> list[Problem]:
        return [p for p in self.problems if p.level == ERROR]

    @property
    def warnings(self) -> list[Problem]:
        return [p for p in self.problems if p.level == WARNING]

    @property
    def bad_episodes(self) -> list[Path]:
        return [d for d, ps in self.episodes.items() if any(p.level == ERROR for p in ps)]

    def ok(self, strict: bool = False) -> bool:
        if self.errors:
            return False
        return not (strict and self.warnings)

    def summary(self) -> str:
        line = f"{len(self.episodes)} episodes, {len(self.bad_episodes)} with problems"
        if self.dataset_problems:
            line += f", {len(self.dataset_problems)} dataset-level"
        if self.warnings:
            line += f", {len(self.warnings)} warnings"
        return line


# --------------------------------------------------------------------------- one frame


def frame_file_problem(path: Path, size: tuple[int, int] = FRAME_SIZE, max_pixels: int | None = None) -> str | None:
    """Why this frame is unusable, or None (a JPEG that cv2 decodes, of exactly ``size`` = (w, h)). A frame over
    ``max_pixels`` (default: the run's limit, ``tea.core.frames.max_frame_pixels()``) is refused from its header."""
    import cv2  # lazy: keeps `import tea.data.validate` fast

    try:
        data = Path(path).read_bytes()
    except OSError as e:
        return f"unreadable file: {e.strerror or e}"
    problem = jpeg_problem(data, max_pixels)  # before decoding: libjpeg "decodes" a truncated file into grey padding
    if problem:
        return problem
    # Grayscale output still entropy-decodes the whole file (so corrupt data fails) at about half the cost.
    img = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_GRAYSCALE)
    if img is None:
        return "unreadable JPEG (cv2 could not decode it)"
    h, w = img.shape[:2]
    if (w, h) != tuple(size):
        return f"frame size {w}x{h}, expected {size[0]}x{size[1]}"
    return None


# --------------------------------------------------------------------------- one episode


def _check_episode(
    path: Path, size: tuple[int, int] = FRAME_SIZE, decode: bool = True
) -> tuple[list[Problem], str | None]:
    """All problems of one episode folder, and the episode_id its info.json claims (for duplicate checks)."""
    path = Path(path)
    out: list[Problem] = []
    if not path.is_dir():
        return [Problem(path, "not an episode folder" if path.exists() else "missing episode folder")], None
    try:
        parse_episode_dir_name(path.name)
    except ValueError as e:
        out.append(Problem(path, str(e)))

    # info.json and label.json are checked independently so both files' problems show up at once.
    claimed_id = None
    info_path = path / "info.json"
    try:
        info = read_json(info_path)
        out += [Problem(info_path, r) for r in info_problems(info)]
        eid = info.get("episode_id") if isinstance(info, dict) else None
        if isinstance(eid, str) and eid:
            claimed_id = eid
            if eid != path.name:
                out.append(Problem(info_path, f"episode_id {eid!r} does not match folder name {path.name!r}"))
    except EpisodeError as e:
        out.append(Problem(e.path, e.reason))

    labels = None
    label_path = path / "label.json"
    try:
        raw = read_json(label_path)
        reasons = label_problems(raw)
        out += [Problem(label_path, r) for r in reasons]
        if not reasons:
            labels = parse_labels(raw, label_path)
            if labels[0].start_ms != 0:
                out.append(Problem(label_path, f"first segment starts at {labels[0].start:g} s, not 0", WARNING))
    except EpisodeError as e:
        out.append(Problem(e.path, e.reason))

    out += _frame_problems(path / "frames", labels, size, decode)
    return out, claimed_id


def _frame_problems(frames_dir: Path, labels, size: tuple[int, int], decode: bool) -> list[Problem]:
    if not frames_dir.is_dir():
        return [Problem(frames_dir, "missing frames folder")]
    listing = list_frames(frames_dir)
    out = [Problem(p, f"bad frame name: {why}") for p, why in listing.bad_names]
    out += [Problem(p, f"same tick as {kept.name} (two frames for one time)") for p, kept in listing.duplicates]
    out += [Problem(p, "not a frame_S'D.jpg file, ignored", WARNING) for p in listing.ignored]
    if labels is not None:
        # A stand-in episode: frames_problem only needs the labels and the frame listing.
        ep = Episode("", "", "", 0.0, labels, frames=listing.frames)
        reason = frames_problem(ep)
        if reason:
            out.append(Problem(frames_dir, reason))
    if decode:
        for k in sorted(listing.frames):
            reason = frame_file_problem(listing.frames[k], size)
            if reason:
                out.append(Problem(listing.frames[k], reason))
    return out


def validate_episode(path: Path, size: tuple[int, int] = FRAME_SIZE, decode: bool = True) -> list[Problem]:
    """Every problem of one episode folder (empty list: fine). Never raises for bad data."""
    return _safe_check(Path(path), size, decode)[0]


def _safe_check(path: Path, size: tuple[int, int], decode: bool) -> tuple[list[Problem], str | None]:
    try:
        return _check_episode(path, size, decode)
    except Exception as e:  # a validator bug or an OS fault must not end the run over one episode
        return [Problem(path, f"internal error while checking: {type(e).__name__}: {e}")], None


# --------------------------------------------------------------------------- a dataset


def validate_dataset(
    root: Path | str,
    scenes: Iterable[str] | None = None,
    ids: Iterable[str] | None = None,
    limit: int | None = None,
    ground_file: Path | str | None = None,
    size: tuple[int, int] = FRAME_SIZE,
    decode: bool = True,
    jobs: int | None = None,
    on_episode: Callable[[Path, list[Problem]], None] | None = None,
) -> Report:
    """Check every (selected) episode under ``root``. ``on_episode`` sees each folder's problems as they come."""
    root = Path(root)
    report = Report(root)
    if not root.is_dir():
        report.dataset_problems.append(
            Problem(root, "dataset root is not a folder" if root.exists() else "dataset root does not exist")
        )
        return report
    found, name_errors = episode_dirs(root)
    selected = scenes is not None or ids is not None
    found, missing = select_episode_dirs(root, found, scenes=scenes, ids=ids, limit=limit)
    report.dataset_problems += [Problem(e.path, e.reason) for e in missing]

    # Folders with bad names are still episodes that failed; report them with their other problems too.
    dirs = [p for _, _, p in found] + ([] if selected else [e.path for e in name_errors])
    if not dirs:
        report.dataset_problems.append(Problem(root, "no episodes found" + (" for the selection" if selected else "")))

    ids_seen: dict[str, list[Path]] = {}
    jobs = jobs or min(8, os.cpu_count() or 1)
    # Threads: cv2.imdecode releases the GIL, so decoding frames scales with cores.
    with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        for d, (problems, eid) in zip(dirs, pool.map(lambda d: _safe_check(d, size, decode), dirs)):
            report.episodes[d] = problems
            if eid is not None:
                ids_seen.setdefault(eid, []).append(d)
            if on_episode is not None:
                on_episode(d, problems)

    for eid, folders in ids_seen.items():
        for d in folders if len(folders) > 1 else ():
            others = ", ".join(o.name for o in folders if o != d)
            dup = Problem(d / "info.json", f"duplicate episode_id {eid!r} (also claimed by {others})")
            report.episodes[d].append(dup)
            if on_episode is not None:
                on_episode(d, [dup])

    report.dataset_problems += _ground_problems(root, ground_file, {d.name for d in dirs}, selected or limit is not None)
    return report


def _ground_problems(root: Path, ground_file, names: set[str], partial: bool) -> list[Problem]:
    gpath = Path(ground_file) if ground_file is not None else find_ground_file(root)
    if gpath is None:
        return []
    try:
        ground = load_ground_categories(gpath)
    except EpisodeError as e:
        return [Problem(e.path, e.reason)]
    if partial:  # with a selection, absent episodes are expected
        return []
    extra = sorted(set(ground) - names)
    if not extra:
        return []
    shown = ", ".join(extra[:10]) + (f", ... ({len(extra) - 10} more)" if len(extra) > 10 else "")
    return [Problem(gpath, f"{len(extra)} entries for episodes not in the dataset: {shown}", WARNING)]


# --------------------------------------------------------------------------- CLI


def _parse_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WxH (e.g. 640x360), got {text!r}") from None
    if w <= 0 or h <= 0:
        raise argparse.ArgumentTypeError(f"size must be positive, got {text!r}")
    return w, h


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="tea-validate",
        description="Check an A2A dataset folder and print every problem as 'file: reason'.",
    )
    ap.add_argument("root", type=Path, help="dataset root holding {scene}_{n} episode folders")
    ap.add_argument("--size", type=_parse_size, default=FRAME_SIZE, metavar="WxH",
                    help=f"expected frame size (default {FRAME_SIZE[0]}x{FRAME_SIZE[1]})")
    ap.add_argument("--no-frames", action="store_true",
                    help="do not decode frames (still checks that every needed frame file exists)")
    ap.add_argument("--scene", action="append", dest="scenes", metavar="SCENE", help="only this scene (repeatable)")
    ap.add_argument("--id", action="append", dest="ids", metavar="EPISODE_ID", help="only this episode (repeatable)")
    ap.add_argument("--limit", type=int, help="only the first N episodes (after sorting and selection)")
    ap.add_argument("--ground", type=Path, metavar="FILE",
                    help="ground-category file (default: ROOT/ground_categories.json or .csv if present)")
    ap.add_argument("--max-frame-pixels", type=int, default=DEFAULT_MAX_FRAME_PIXELS, metavar="N",
                    help="largest width x height a frame may have, read from its header before decoding (the "
                         f"runner's dataset.max_frame_pixels; default {DEFAULT_MAX_FRAME_PIXELS:,})")
    ap.add_argument("--jobs", type=int, default=None, help="threads for decoding frames (default: min(8, cores))")
    ap.add_argument("--strict", action="store_true", help="warnings also make the exit code 1")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        set_max_frame_pixels(args.max_frame_pixels)
        report = validate_dataset(
            args.root,
            scenes=args.scenes,
            ids=args.ids,
            limit=args.limit,
            ground_file=args.ground,
            size=args.size,
            decode=not args.no_frames,
            jobs=args.jobs,
            # Print as each episode finishes, so a long run over 1,560 episodes shows progress.
            on_episode=lambda _d, ps: [print(p, flush=True) for p in ps],
        )
    except ValueError as e:  # bad selection, e.g. an unknown scene name
        print(f"tea-validate: error: {e}", file=sys.stderr)
        return 2
    for p in report.dataset_problems:
        print(p)
    print(report.summary())
    return 0 if report.ok(strict=args.strict) else 1


if __name__ == "__main__":
    sys.exit(main())
