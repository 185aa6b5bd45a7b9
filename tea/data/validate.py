"""Check an A2A dataset on disk and report every problem: ``tea-validate ROOT`` (docs/datasets.md).

The verdict is the run's (``tea.data.a2a.check_episode`` with the run's defaults); on top, every frame is decoded
(what the run meets only when it reads that frame). Prints ``{file}: {reason}`` per problem, then ``N episodes, M
with problems``; exit code 1 on any error (``--strict``: any warning too).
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

from tea.core.frames import DEFAULT_MAX_FRAME_PIXELS, jpeg_problem, set_max_frame_pixels
from tea.data.a2a import (  # noqa: F401  (Problem, ERROR, WARNING re-exported: the validator's vocabulary)
    ERROR,
    FRAME_SIZE,
    WARNING,
    EpisodeError,
    HasProblems,
    Problem,
    check_episode,
    episode_dirs,
    find_ground_file,
    list_frames,
    load_ground_categories,
    select_episode_dirs,
    size_mismatch,
    warning_lines,
)


@dataclass
class Report(HasProblems):
    root: Path
    episodes: dict[Path, list[Problem]] = field(default_factory=dict)  # folder -> its problems, in order
    dataset_problems: list[Problem] = field(default_factory=list)  # root-level: empty, ground file, ...

    @property
    def problems(self) -> list[Problem]:
        out = [p for ps in self.episodes.values() for p in ps]
        return out + self.dataset_problems

    @property
    def bad_episodes(self) -> list[Path]:
        return [d for d, ps in self.episodes.items() if any(p.level == ERROR for p in ps)]

    def ok(self, strict: bool = False) -> bool:
        return not self.errors and not (strict and self.warnings)

    def summary(self) -> str:
        line = f"{len(self.episodes)} episodes, {len(self.bad_episodes)} with problems"
        if self.dataset_problems:
            line += f", {len(self.dataset_problems)} dataset-level"
        if self.warnings:
            line += f", {len(self.warnings)} warnings"
        return line


# --------------------------------------------------------------------------- one frame


def frame_file_problem(path: Path, sizes: dict) -> str | None:
    """Why this frame is unusable, or None (a JPEG that cv2 decodes; its size is counted in ``sizes``). A frame over
    the run's pixel limit (``tea.core.frames.max_frame_pixels()``) or with too many scans is refused from its
    header."""
    import cv2  # lazy: keeps `import tea.data.validate` fast

    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError as e:
        return f"unreadable file: {e.strerror or e}"
    problem = jpeg_problem(data)  # before decoding: libjpeg "decodes" a truncated file into grey padding
    if problem:
        return problem
    # Grayscale output still entropy-decodes the whole file (so corrupt data fails) at about half the cost.
    img = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_GRAYSCALE)
    if img is None:
        return "unreadable JPEG (cv2 could not decode it)"
    h, w = img.shape[:2]
    sizes.setdefault((w, h), [0, Path(path)])[0] += 1  # (w, h) -> [count, first file]
    return None


# --------------------------------------------------------------------------- one episode


def validate_episode(path: Path, size: tuple[int, int] | None = FRAME_SIZE, decode: bool = True,
                     strict: bool = False) -> list[Problem]:
    """Every problem of one episode folder (empty list: fine). Never raises for bad data."""
    return _check(Path(path), size, decode, strict)[0]


def _check(path: Path, size: tuple[int, int] | None, decode: bool, strict: bool) -> tuple[list[Problem], str | None]:
    """The run's verdict (``check_episode``), then every frame decoded; and the episode_id info.json claims."""
    try:
        chk = check_episode(path, strict=strict, frame_size=size)
        out = list(chk.problems)
        if decode and path.is_dir():
            frames_dir = path / "frames"
            listing = list_frames(frames_dir, base=path.resolve())
            sizes: dict[tuple[int, int], list] = {}
            for k in sorted(listing.frames):
                reason = frame_file_problem(listing.frames[k], sizes)
                if reason:
                    out.append(Problem(listing.frames[k], reason))
            other = {s: v for s, v in sizes.items() if size is not None and s != tuple(size)}
            reported = any("resized to" in p.reason or "frame size" in p.reason for p in out)
            if other and not reported:  # the first frame had the size, later ones do not: the same one line
                most = max(other, key=lambda s: other[s][0])
                out.append(size_mismatch(frames_dir, other[most][1], most, size, strict))
        return out, chk.claimed_id
    except Exception as e:  # a validator bug or an OS fault must not end the run over one episode
        return [Problem(path, f"internal error while checking: {type(e).__name__}: {e}")], None


# --------------------------------------------------------------------------- a dataset


def validate_dataset(
    root: Path | str,
    scenes: Iterable[str] | None = None,
    ids: Iterable[str] | None = None,
    limit: int | None = None,
    ground_file: Path | str | None = None,
    size: tuple[int, int] | None = FRAME_SIZE,
    decode: bool = True,
    jobs: int | None = None,
    on_episode: Callable[[Path, list[Problem]], None] | None = None,
    strict: bool = False,
) -> Report:
    """Check every (selected) episode under ``root``. ``on_episode`` sees each folder's problems as they come.
    The defaults are the run's (``dataset.strict=false``, ``dataset.frame_size=[640, 360]``)."""
    root = Path(root)
    report = Report(root)
    if not root.is_dir():
        report.dataset_problems.append(
            Problem(root, "dataset root is not a folder" if root.exists() else "dataset root does not exist")
        )
        return report
    found, name_errors = episode_dirs(root, strict=strict)
    selected = scenes is not None or ids is not None
    found, missing = select_episode_dirs(root, found, scenes=scenes, ids=ids, limit=limit, strict=strict)
    report.dataset_problems += [Problem(e.path, e.reason) for e in missing]

    # Folders with bad names are still episodes that failed; report them with their other problems too.
    dirs = [p for _, _, p in found] + ([] if selected else [e.path for e in name_errors])
    if not dirs:
        report.dataset_problems.append(Problem(root, "no episodes found" + (" for the selection" if selected else "")))

    ids_seen: dict[str, list[Path]] = {}
    jobs = jobs or min(8, os.cpu_count() or 1)
    # Threads: cv2.imdecode releases the GIL, so decoding frames scales with cores.
    with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        for d, (problems, eid) in zip(dirs, pool.map(lambda d: _check(d, size, decode, strict), dirs)):
            report.episodes[d] = problems
            if eid is not None:
                ids_seen.setdefault(eid, []).append(d)
            if on_episode is not None:
                on_episode(d, problems)

    for eid, folders in ids_seen.items() if strict else ():  # otherwise the folder name is the id: unique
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
                    help=f"the run's frame size (dataset.frame_size): frames of another size are resized to it "
                         f"when read, a warning; with --strict an error (default {FRAME_SIZE[0]}x{FRAME_SIZE[1]})")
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
    ap.add_argument("--strict", action="store_true",
                    help="A2A's own format only, as dataset.strict=true: no episode_id, a finite STOP end, another "
                         "place or frame size are errors; warnings also make the exit code 1")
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
            # Errors print as each episode finishes (a long run over 1,560 episodes shows progress); the warnings
            # of one kind come once, at the end, naming their episodes.
            on_episode=lambda _d, ps: [print(p, flush=True) for p in ps if p.level == ERROR or p.kind is None],
            strict=args.strict,
        )
    except ValueError as e:  # bad selection, e.g. an unknown scene name
        print(f"tea-validate: error: {e}", file=sys.stderr)
        return 2
    for p in report.dataset_problems:
        print(p)
    for line in warning_lines([p for p in report.warnings if p.kind is not None]):
        print(line)
    print(report.summary())
    return 0 if report.ok(strict=args.strict) else 1


if __name__ == "__main__":
    sys.exit(main())
