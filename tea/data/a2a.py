"""Read the A2A benchmark from disk (SPEC section 2; the format and the variants it reads: docs/datasets.md).

``check_episode`` gives every episode's verdict for both the run and the validator (``tea.data.validate``), without
decoding a frame (frame bytes are checked in ``tea.core.frames``). What other groups publish in A2A's format is read
with one warning per kind naming the episodes; ``strict=True`` (``dataset.strict``, ``tea-validate --strict``)
refuses it.
"""

from __future__ import annotations

import csv
import io
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Iterable, Iterator, Sequence

from tea.core.errors import EpisodeError
from tea.core.frames import DEFAULT_MAX_FRAME_PIXELS, header_size, set_max_frame_pixels
from tea.core.jsonio import read_json as _read_json, read_text
from tea.core.params import NEUTRAL, ONE_UP
from tea.core.types import (
    GROUND_CATEGORIES,
    LABEL_ACTIONS,
    LABEL_END_SENTINEL,
    SCENES,
    STOP,
    Episode,
    LabelSpan,
    frame_name,
    parse_time,
    ticks_until,
    to_ms,
)

FRAME_SIZE: tuple[int, int] = (640, 360)  # (width, height) of every A2A frame, what the released TEA code assumes
REQUIRED_INFO_KEYS: tuple[str, ...] = ("episode_id", "instruction", "length")
GROUND_FILE_NAMES: tuple[str, ...] = ("ground_categories.json", "ground_categories.csv")  # auto-detected in root
MAX_EPISODE_JSON_BYTES = 1 << 20  # info.json / label.json: A2A's are under 2 kB
MAX_GROUND_JSON_BYTES = 16 << 20
MAX_TIME_S = 999.0  # label times lie in [0, 999]: 999 is the end sentinel of the last segment
MAX_LENGTH_M = 10_000.0  # a path length in metres; A2A's are 2 to 60
UNKNOWN_LENGTHS = (0.0, -1.0)  # the "unknown length" convention (NE then uses FORWARD time x 1.3 m/s)
# what tea-import writes, so the validator can say what is left to fill in
PLACEHOLDER_INSTRUCTION = "TODO: write the instruction the robot followed"
TEMPLATE_LABELS: list[dict[str, Any]] = [{"time_range": [0.0, 0.0], "action": "TODO"},
                                         {"time_range": [0.0, 999.0], "action": "[STOP]"}]

ERROR = "error"
WARNING = "warning"
# warnings reported once per kind, naming the episodes (the variants other groups publish)
W_NO_ID = "no 'episode_id' in info.json: the folder name is the id"
W_OTHER_ID = "'episode_id' in info.json differs from the folder name: the folder name is the id"
W_FINITE_STOP = ("the last [STOP] segment ends at a finite time, not 999: kept, and a prediction at or past its end "
                 "is judged wrong, as the published scorer does")
W_PLACE = "a place outside the six A2A scenes: its own scene group in tables and figures, after the six"
W_IGNORED = "files in frames/ that are not frame_S'D.jpg: ignored"
W_FIRST_START = "the first label segment does not start at 0 (a prediction before it is judged wrong)"

# matched whole (fullmatch): "$" alone would accept a name ending in a newline ("garden_8\n")
_DIR_NAME = re.compile(r"([A-Za-z][A-Za-z0-9_\-]*)_(\d+)")
_FRAME_FILE = re.compile(r"frame_(.*)\.jpg")


@dataclass(frozen=True)
class Problem:
    """One finding: ``path`` the offending file or folder, ``reason`` why. Warnings with a ``kind`` are reported
    once per kind, naming their episodes (``warning_lines``)."""

    path: Path
    reason: str
    level: str = ERROR
    kind: str | None = None

    def __str__(self) -> str:
        tag = "" if self.level == ERROR else f"{self.level}: "
        return f"{self.path}: {tag}{self.reason}"


class HasProblems:
    """``errors`` and ``warnings`` of a verdict's ``problems`` (an episode's check, the validator's report)."""

    problems: list[Problem]

    @property
    def errors(self) -> list[Problem]:
        return [p for p in self.problems if p.level == ERROR]

    @property
    def warnings(self) -> list[Problem]:
        return [p for p in self.problems if p.level == WARNING]


# --------------------------------------------------------------------------- names


def parse_episode_dir_name(name: str, strict: bool = True) -> tuple[str, int]:
    """``"village_12"`` -> ``("village", 12)``. Raises ValueError for other shapes, and (``strict``) for places
    outside the six A2A scenes; otherwise any place of letters, digits, ``-`` and ``_`` (``farmB_3``) is its own."""
    m = _DIR_NAME.fullmatch(name)
    if not m:
        raise ValueError(f"folder name {name!r} is not of the form {{scene}}_{{n}}")
    scene, digits = m.group(1), m.group(2)
    if strict and scene not in SCENES:
        raise ValueError(f"unknown scene {scene!r} in folder name {name!r} (expected one of {', '.join(SCENES)})")
    # Leading zeros would let village_012 and village_12 name the same episode.
    if digits != str(int(digits)) or int(digits) < 1:
        raise ValueError(f"folder name {name!r}: n must be a positive integer without leading zeros")
    return scene, int(digits)


# --------------------------------------------------------------------------- JSON files


def read_json(path: Path, max_bytes: int | None = MAX_EPISODE_JSON_BYTES) -> Any:
    """Parse a JSON file, bounded (regular files only, ``max_bytes``, nesting depth); every failure becomes an
    EpisodeError naming the file (with line and column)."""
    return _read_json(path, EpisodeError, max_bytes=max_bytes)


def _is_number(x: Any) -> bool:
    # bool is an int in Python but never a valid time or length.
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _fmt(x: float) -> str:
    """Short float text for messages: 12.4, not 12.399999999999999."""
    return f"{float(x):.3f}".rstrip("0").rstrip(".") if math.isfinite(x) else str(x)


# --------------------------------------------------------------------------- info.json


def info_problems(obj: Any, strict: bool = True) -> list[str]:
    """Every problem of a parsed ``info.json`` (empty list: fine). Unknown keys are not problems; without
    ``strict`` a missing ``episode_id`` is not one either (the folder name is the id)."""
    if not isinstance(obj, dict):
        return [f"expected a JSON object, got {type(obj).__name__}"]
    out = [f"missing required key {k!r}" for k in REQUIRED_INFO_KEYS if k not in obj
           and (strict or k != "episode_id")]
    if "episode_id" in obj and not (isinstance(obj["episode_id"], str) and obj["episode_id"]):
        out.append(f"'episode_id' must be a non-empty string, got {obj['episode_id']!r}")
    if "instruction" in obj:
        ins = obj["instruction"]
        if not isinstance(ins, str):
            out.append(f"'instruction' must be a string, got {type(ins).__name__}")
        elif not ins.strip():
            out.append("'instruction' is empty")
        elif ins.strip() == PLACEHOLDER_INSTRUCTION:
            out.append("'instruction' is still tea-import's placeholder: write the instruction the robot followed")
    if "length" in obj:
        ln = obj["length"]
        if not _is_number(ln):
            out.append(f"'length' must be a number, got {ln!r}")
        elif not math.isfinite(ln):
            out.append(f"'length' must be finite, got {ln!r}")
        elif ln not in UNKNOWN_LENGTHS and not 0 < ln <= MAX_LENGTH_M:
            out.append(f"'length' must be metres in (0, {MAX_LENGTH_M:g}] or -1 (unknown), got {_fmt(ln)}")
    return out


# --------------------------------------------------------------------------- label.json


def _segment_problems(i: int, seg: Any) -> tuple[list[str], LabelSpan | None]:
    """Problems of one segment, and its span when the times are usable (kept with a bad action: the contiguity
    checks still run around it)."""
    where = f"segments[{i}]"
    if not isinstance(seg, dict):
        return [f"{where}: expected an object, got {type(seg).__name__}"], None
    out = [f"{where}: missing key {k!r}" for k in ("time_range", "action") if k not in seg]
    tr, action = seg.get("time_range"), seg.get("action")
    if "action" in seg:
        if not isinstance(action, str):
            out.append(f"{where}: 'action' must be a string, got {action!r}")
        elif action not in LABEL_ACTIONS:
            out.append(f"{where}: unknown action {action!r} (expected one of {', '.join(LABEL_ACTIONS)})")
    if "time_range" not in seg:
        return out, None
    if not (isinstance(tr, list) and len(tr) == 2 and all(_is_number(x) for x in tr)):
        return out + [f"{where}: 'time_range' must be a list of two numbers, got {tr!r}"], None
    if not all(math.isfinite(x) for x in tr):
        return out + [f"{where}: 'time_range' must be finite, got {tr!r}"], None
    if any(x > MAX_TIME_S for x in tr):  # also keeps 1e308 away from the ms conversion (an OverflowError)
        return out + [f"{where}: 'time_range' {tr!r} is out of range (times lie in [0, {MAX_TIME_S:g}] s)"], None
    span = LabelSpan(float(tr[0]), float(tr[1]), action if isinstance(action, str) else "")
    bad_times = False
    if span.start_ms < 0:
        out.append(f"{where}: negative start time {_fmt(span.start)}")
        bad_times = True
    if span.start_ms >= span.end_ms:
        out.append(f"{where}: start {_fmt(span.start)} is not before end {_fmt(span.end)}")
        bad_times = True
    return out, (None if bad_times else span)


def label_problems(obj: Any, strict: bool = True) -> list[str]:
    """Every problem of a parsed ``label.json`` (empty list: fine). Without ``strict`` the last STOP segment may end
    at any time after its start (the authors' loader and scorer take it: ``W_FINITE_STOP``)."""
    if not isinstance(obj, list):
        return [f"expected a JSON list of segments, got {type(obj).__name__}"]
    if not obj:
        return ["no segments"]
    if obj == TEMPLATE_LABELS:
        return ["still tea-import's template: label the episode (tea-report label EPISODE_FOLDER writes a page "
                "that saves label.json)"]
    out: list[str] = []
    spans: list[LabelSpan | None] = []
    for i, seg in enumerate(obj):
        p, span = _segment_problems(i, seg)
        out += p
        spans.append(span)
    # Contiguity, in integer ms (times are hand-annotated floats); skip pairs with an unusable side.
    for i in range(1, len(spans)):
        a, b = spans[i - 1], spans[i]
        if a is None or b is None or a.end_ms == b.start_ms:
            continue
        kind = "gap" if b.start_ms > a.end_ms else "overlap"
        out.append(
            f"segments[{i}] starts at {_fmt(b.start)} but segments[{i - 1}] ends at {_fmt(a.end)} "
            f"({kind}; segments must be contiguous and in order)"
        )
    last = obj[-1]
    if isinstance(last, dict) and isinstance(last.get("action"), str) and last["action"] != STOP:
        out.append(f"last segment is {last['action']!r}, expected '[STOP]'")
    if strict and spans[-1] is not None and spans[-1].end_ms != to_ms(LABEL_END_SENTINEL):
        out.append(f"last segment ends at {_fmt(spans[-1].end)}, expected {_fmt(LABEL_END_SENTINEL)}")
    return out


# --------------------------------------------------------------------------- frames


@dataclass
class FrameListing:
    """What ``frames/`` holds. Only ``frames`` is used by the reader; the rest is for the validator."""

    frames: dict[int, Path] = field(default_factory=dict)
    bad_names: list[tuple[Path, str]] = field(default_factory=list)  # frame_*.jpg whose time does not parse
    duplicates: list[tuple[Path, Path]] = field(default_factory=list)  # (ignored, kept): same tick twice
    ignored: list[Path] = field(default_factory=list)  # anything else (not frame_*.jpg)
    bad_links: list[tuple[Path, str]] = field(default_factory=list)  # symlinks that loop or leave the episode
    error: str | None = None  # the folder itself could not be listed


def link_problem(path: Path, base: Path | None) -> str | None:
    """Why the symlink ``path`` may not be followed (a loop, or a target outside ``base``), or None. A dangling
    link is left to the read that follows (a missing file)."""
    try:
        target = Path(os.path.realpath(path, strict=True))
    except FileNotFoundError:
        return None
    except (OSError, RuntimeError) as e:
        return f"symlink loop, not followed ({getattr(e, 'strerror', None) or e})"
    if base is not None and not target.is_relative_to(base):
        return f"symlink leads outside the episode folder (to {target}), not followed"
    return None


def _is_file(entry: os.DirEntry) -> bool:
    try:
        return entry.is_file()
    except OSError:  # a symlink loop: not a file (link_problem names it)
        return False


def list_frames(frames_dir: Path, base: Path | None = None) -> FrameListing:
    """List ``frames/`` without opening any image. A missing folder gives an empty listing. Symlinked entries that
    loop or leave ``base`` (the episode folder, resolved) are listed in ``bad_links``, not as frames."""
    out = FrameListing()
    frames_dir = Path(frames_dir)
    try:  # scandir: names and file types from one directory read, no stat per frame; sorted by name (str)
        with os.scandir(frames_dir) as it:
            entries = sorted((e.name, _is_file(e), e.is_symlink()) for e in it)
    except (FileNotFoundError, NotADirectoryError):
        return out
    except OSError as e:
        out.error = f"frames folder cannot be listed: {e.strerror or e}"
        return out
    for name, is_file, is_link in entries:
        p = frames_dir / name
        m = _FRAME_FILE.fullmatch(name)
        if is_link and m:
            why = link_problem(p, base)
            if why:
                out.bad_links.append((p, why))
                continue
        if not m or not is_file:
            out.ignored.append(p)
            continue
        try:
            k = parse_time(m.group(1))
        except ValueError as e:
            out.bad_names.append((p, str(e)))
            continue
        if k in out.frames:  # e.g. frame_1'0.jpg and frame_01'0.jpg; sorted, so the kept one is stable
            out.duplicates.append((p, out.frames[k]))
            continue
        out.frames[k] = p
    return out


def describe_ticks(ticks: Sequence[int], max_runs: int = 8) -> str:
    """``[5, 6, 7, 20]`` -> ``frame_1'0.jpg..frame_1'4.jpg, frame_4'0.jpg`` (runs collapsed)."""
    runs: list[tuple[int, int]] = []
    for k in ticks:
        if runs and k == runs[-1][1] + 1:
            runs[-1] = (runs[-1][0], k)
        else:
            runs.append((k, k))
    parts = [frame_name(a) if a == b else f"{frame_name(a)}..{frame_name(b)}" for a, b in runs[:max_runs]]
    if len(runs) > max_runs:
        parts.append(f"... ({len(runs) - max_runs} more runs)")
    return ", ".join(parts)


def frames_problem(frames: dict[int, Path], labels: Sequence[LabelSpan] | None) -> str | None:
    """Why the frames cannot serve the episode, or None: a tick 0..label stop without a file (``labels`` None, they
    cannot be read: a tick missing between 0 and the last frame, or no frame at all)."""
    if labels is None and not frames:
        return "no frame_S'D.jpg files"
    need = max(frames) if labels is None else ticks_until(labels[-1].start)
    miss = [k for k in range(need + 1) if k not in frames]
    if not miss:
        return None
    runs = describe_ticks(miss)
    if labels is None:
        return f"missing {len(miss)} of {need + 1} frames up to the last one, {frame_name(need)}: {runs}"
    return (f"missing {len(miss)} of {need + 1} frames needed up to the label stop t={_fmt(labels[-1].start)} s "
            f"(last needed {frame_name(need)}): {runs}")


# --------------------------------------------------------------------------- ground categories


def normalise_ground(value: str) -> str:
    """Accept the paper's spellings too: "Paved road", "sparse-plant" -> paved_road, sparse_plant."""
    return re.sub(r"[\s\-]+", "_", value.strip().lower())


def load_ground_categories(path: Path | str) -> dict[str, str]:
    """Read ``{episode_id: category}`` from JSON (an object) or CSV (``episode_id,category``, header optional)."""
    path = Path(path)
    if path.suffix.lower() == ".csv":
        rows = _ground_csv_rows(read_text(path, EpisodeError, MAX_GROUND_JSON_BYTES, "utf-8-sig"), path)
    else:
        obj = read_json(path, MAX_GROUND_JSON_BYTES)
        if not isinstance(obj, dict):
            raise EpisodeError(path, f"expected a JSON object {{episode_id: category}}, got {type(obj).__name__}")
        rows = [(None, k, v) for k, v in obj.items()]
    out: dict[str, str] = {}
    for line, ep_id, cat in rows:
        where = f"line {line}: " if line is not None else ""
        if not isinstance(cat, str) or normalise_ground(cat) not in GROUND_CATEGORIES:
            raise EpisodeError(
                path,
                f"{where}unknown ground category {cat!r} for {ep_id!r} (expected one of {', '.join(GROUND_CATEGORIES)})",
            )
        if ep_id in out:
            raise EpisodeError(path, f"{where}episode {ep_id!r} listed twice")
        out[ep_id] = normalise_ground(cat)
    return out


def _ground_csv_rows(text: str, path: Path) -> list[tuple[int, str, Any]]:
    rows = []
    for line, row in enumerate(csv.reader(io.StringIO(text)), start=1):
        cells = [c.strip() for c in row]
        if not cells or not any(cells) or cells[0].startswith("#"):
            continue
        if len(cells) != 2:
            raise EpisodeError(path, f"line {line}: expected 2 columns (episode_id,category), got {len(cells)}")
        if line == 1 and cells[0].lower() in ("episode_id", "id", "episode"):
            continue  # header
        rows.append((line, cells[0], cells[1]))
    return rows


def find_ground_file(root: Path) -> Path | None:
    for name in GROUND_FILE_NAMES:
        if (Path(root) / name).is_file():
            return Path(root) / name
    return None


# --------------------------------------------------------------------------- episodes: the one check


@dataclass
class EpisodeCheck(HasProblems):
    """``check_episode``'s verdict: the episode (None when any error), and every problem found, in order."""

    path: Path
    episode: Episode | None
    problems: list[Problem]
    claimed_id: str | None = None  # the episode_id its info.json gives (the validator's duplicate check)

    def error(self) -> EpisodeError | None:
        """The first error as the exception the reader raises (it names the file and the rule)."""
        errs = self.errors
        return EpisodeError(errs[0].path, errs[0].reason, episode=self.path.name) if errs else None


_UNREAD = object()


def _read_episode_json(path: Path, base: Path | None, out: list[Problem]) -> Any:
    """A JSON file of the episode, or ``_UNREAD`` after adding its problem (a bad symlink, an unreadable file)."""
    if path.is_symlink():
        why = link_problem(path, base)
        if why:
            out.append(Problem(path, why))
            return _UNREAD
    try:
        return read_json(path)
    except EpisodeError as e:
        out.append(Problem(e.path, e.reason))
        return _UNREAD


def check_episode(
    path: Path | str,
    strict: bool = False,
    frame_size: tuple[int, int] | None = FRAME_SIZE,
    ground: str | None = None,
    check_frames: bool = True,
) -> EpisodeCheck:
    """Every problem of one episode folder that decides whether it runs, and the episode when none is an error.

    The run (``load_dataset``) and the validator both call it: one verdict, one wording. Frames are listed and the
    first one's header read, nothing decoded: every tick up to the label stop must have a file (unreadable labels:
    no gap from 0 to the last frame). ``frame_size`` (w, h): frames of another size are resized to it when read, one
    warning for the episode (``strict``: an error); None keeps every size.
    """
    path = Path(path)
    out: list[Problem] = []
    if not path.is_dir():
        why = "not an episode folder" if path.exists() or path.is_symlink() else "missing episode folder"
        return EpisodeCheck(path, None, [Problem(path, why)])
    try:
        base = Path(os.path.realpath(path, strict=True))
    except (OSError, RuntimeError) as e:
        return EpisodeCheck(path, None, [Problem(path, f"episode folder cannot be resolved: {e}")])
    scene = None
    try:
        scene, _ = parse_episode_dir_name(path.name, strict=strict)
        if scene not in SCENES:
            out.append(Problem(path, f"place {scene!r}", WARNING, W_PLACE))
    except ValueError as e:
        out.append(Problem(path, str(e)))

    # info.json and label.json are checked independently so both files' problems show up at once.
    info_path, claimed_id, parsed_info = path / "info.json", None, None
    info = _read_episode_json(info_path, base, out)
    if info is not _UNREAD:
        reasons = info_problems(info, strict)
        out += [Problem(info_path, r) for r in reasons]
        eid = info.get("episode_id") if isinstance(info, dict) else None
        if isinstance(eid, str) and eid:
            claimed_id = eid
            if eid != path.name:
                if strict:
                    out.append(Problem(info_path, f"episode_id {eid!r} does not match folder name {path.name!r}"))
                else:
                    out.append(Problem(info_path, f"episode_id {eid!r}", WARNING, W_OTHER_ID))
        elif isinstance(info, dict) and "episode_id" not in info and not strict:
            out.append(Problem(info_path, "no episode_id", WARNING, W_NO_ID))
        if not reasons:
            extra = {k: v for k, v in info.items() if k not in REQUIRED_INFO_KEYS}
            parsed_info = info["instruction"], float(info["length"]), extra

    labels = None
    label_path = path / "label.json"
    raw = _read_episode_json(label_path, base, out)
    if raw is not _UNREAD:
        reasons = label_problems(raw, strict)
        out += [Problem(label_path, r) for r in reasons]
        if not reasons:
            labels = tuple(LabelSpan(float(s["time_range"][0]), float(s["time_range"][1]), s["action"]) for s in raw)
            if labels[-1].end_ms != to_ms(LABEL_END_SENTINEL):  # a variant other groups publish
                out.append(Problem(label_path, f"[STOP] ends at {_fmt(labels[-1].end)}", WARNING, W_FINITE_STOP))
            if labels[0].start_ms != 0:
                out.append(Problem(label_path, f"first segment starts at {_fmt(labels[0].start)} s",
                                   WARNING, W_FIRST_START))

    if ground is not None and normalise_ground(ground) not in GROUND_CATEGORIES:
        out.append(Problem(path, f"unknown ground category {ground!r} (expected one of {', '.join(GROUND_CATEGORIES)})"))

    frames_dir = path / "frames"
    listing, first_size = _check_frames(frames_dir, base, labels, strict, frame_size, out, check_frames)
    if any(p.level == ERROR for p in out):
        return EpisodeCheck(path, None, out, claimed_id)
    instruction, length, extra = parsed_info
    ep = Episode(
        episode_id=path.name,  # == info's episode_id in strict mode; the folder name is the id otherwise
        scene=scene,
        instruction=instruction,
        length=length,
        labels=labels,
        frames=listing.frames,
        path=path,
        ground=normalise_ground(ground) if ground is not None else None,
        extra=extra,
        frame_size=tuple(frame_size) if frame_size is not None and first_size is not None else None,
    )
    return EpisodeCheck(path, ep, out, claimed_id)


def _check_frames(frames_dir: Path, base: Path, labels, strict: bool, frame_size, out: list[Problem],
                  check_frames: bool) -> tuple[FrameListing, tuple[int, int] | None]:
    """The frame listing's problems (added to ``out``), the listing, and the first frame's size (None: unread)."""
    if frames_dir.is_symlink():
        why = link_problem(frames_dir, base)
        if why:
            out.append(Problem(frames_dir, why))
            return FrameListing(), None
    if not frames_dir.is_dir():
        if check_frames:
            out.append(Problem(frames_dir, "missing frames folder"))
        return FrameListing(), None
    listing = list_frames(frames_dir, base)
    if listing.error:
        out.append(Problem(frames_dir, listing.error))
        return listing, None
    out += [Problem(p, why) for p, why in listing.bad_links]
    out += [Problem(p, f"bad frame name: {why}") for p, why in listing.bad_names]
    out += [Problem(p, f"same tick as {kept.name} (two frames for one time)") for p, kept in listing.duplicates]
    if listing.ignored:
        shown = ", ".join(p.name for p in listing.ignored[:3]) + (f" +{len(listing.ignored) - 3} more"
                                                                   if len(listing.ignored) > 3 else "")
        out.append(Problem(frames_dir, f"{len(listing.ignored)} other file(s): {shown}", WARNING, W_IGNORED))
    if not check_frames:
        return listing, None
    reason = frames_problem(listing.frames, labels)  # unreadable labels: the frames are checked as far as they can be
    if reason:
        out.append(Problem(frames_dir, reason))
    if not listing.frames:
        return listing, None
    first = listing.frames[min(listing.frames)]
    size = header_size(first)
    if size is not None and frame_size is not None and tuple(size) != tuple(frame_size):
        out.append(size_mismatch(frames_dir, first, size, frame_size, strict))
    return listing, size


def size_mismatch(frames_dir: Path, frame: Path, size, frame_size, strict: bool) -> Problem:
    """The one problem an episode of another frame size gets (the run and the validator word it alike)."""
    w, h = size
    if strict:
        return Problem(frame, f"frame size {w}x{h}, expected {frame_size[0]}x{frame_size[1]}")
    return Problem(frames_dir, f"frames of {w}x{h} (e.g. {frame.name}): resized to {frame_size[0]}x{frame_size[1]} "
                               "when read (dataset.frame_size)", WARNING)


def load_episode(path: Path, ground: str | None = None, check_frames: bool = False, strict: bool = True,
                 frame_size: tuple[int, int] | None = None) -> Episode:
    """Load one episode folder (``check_episode``), raising its first error as an EpisodeError naming the file.

    ``check_frames``: also require a frame for every tick 0..label stop (file presence; the validator decodes them)
    and read the first frame's size. The defaults are A2A's own format, frames kept as they are.
    """
    chk = check_episode(path, strict=strict, frame_size=frame_size, ground=ground, check_frames=check_frames)
    err = chk.error()
    if err is not None:
        raise err
    return chk.episode


def warning_lines(problems: Iterable[Problem], max_names: int = 10) -> list[str]:
    """Warnings as printed: one line per kind naming its episodes (``+N more``), others one line each."""
    kinds: dict[str, list[str]] = {}
    lines: list[str] = []
    for p in problems:
        if p.level != WARNING:
            continue
        if p.kind is None:
            lines.append(str(p))
            continue
        ep = _episode_of(p.path)
        names = kinds.setdefault(p.kind, [])
        if ep not in names:
            names.append(ep)
    grouped = []
    for kind, names in kinds.items():
        shown = ", ".join(names[:max_names]) + (f" +{len(names) - max_names} more" if len(names) > max_names else "")
        grouped.append(f"warning: {kind}: {len(names)} episode(s): {shown}")
    return grouped + lines


def _episode_of(path: Path) -> str:
    """The episode folder a problem's path lies in: the folder itself, or the parent of info.json / frames/..."""
    p = Path(path)
    if p.parent.name == "frames":
        return p.parent.parent.name
    if p.name in ("info.json", "label.json", "frames", "gt"):
        return p.parent.name
    return p.name


def reason_counts(errors: Iterable[Any]) -> list[tuple[str, int]]:
    """(rule, count) over errors, most frequent first: the rule is the file name and the reason with its numbers
    and quoted names blanked ("label.json: last segment ends at N, expected N")."""
    counts: dict[str, int] = {}
    for e in errors:
        reason = re.sub(r"'[^']*'|\"[^\"]*\"", "'...'", e.reason)
        reason = re.sub(r"\d+(?:\.\d+)?", "N", reason.split(": ", 1)[0] if len(reason) > 80 else reason)
        key = f"{Path(e.path).name}: {reason}"
        counts[key] = counts.get(key, 0) + 1
    return sorted(counts.items(), key=lambda kv: -kv[1])


@dataclass
class Dataset:
    root: Path
    episodes: list[Episode]
    errors: list[EpisodeError] = field(default_factory=list)
    warnings: list[Problem] = field(default_factory=list)  # of the loaded episodes (``warning_lines`` prints them)

    def __len__(self) -> int:
        return len(self.episodes)

    def __iter__(self) -> Iterator[Episode]:
        return iter(self.episodes)

    @property
    def ids(self) -> list[str]:
        return [ep.episode_id for ep in self.episodes]


def episode_dirs(root: Path, strict: bool = True) -> tuple[list[tuple[str, int, Path]], list[EpisodeError]]:
    """Sorted ``(scene, n, folder)`` of every episode folder in root, plus errors for folders with bad names
    (``strict``: also for places outside the six A2A scenes).

    Files in root (README, the ground file) and hidden entries are not episodes and are skipped.
    """
    found, errors = [], []
    for p in Path(root).iterdir():
        if p.name.startswith(".") or not p.is_dir():
            continue
        try:
            scene, n = parse_episode_dir_name(p.name, strict=strict)
        except ValueError as e:
            errors.append(EpisodeError(p, str(e), episode=p.name))
            continue
        found.append((scene, n, p))
    # SPEC table order of scenes (other places after them, by name), then n numerically (village_2 before village_10)
    found.sort(key=lambda t: (SCENES.index(t[0]) if t[0] in SCENES else len(SCENES), t[0], t[1]))
    errors.sort(key=lambda e: e.path.name)
    return found, errors


def select_episode_dirs(
    root: Path,
    found: list[tuple[str, int, Path]],
    scenes: Iterable[str] | None = None,
    ids: Iterable[str] | None = None,
    limit: int | None = None,
    strict: bool = False,
) -> tuple[list[tuple[str, int, Path]], list[EpisodeError]]:
    """Apply the selection to sorted episode folders: scenes, then ids, then the first ``limit``.

    Returns the kept folders and an error for each requested id that has no folder.
    """
    scene_set = _check_scenes(scenes, strict)
    present = {p.name for _, _, p in found}  # before the scene filter: scenes x ids is an intersection
    errors: list[EpisodeError] = []
    if scene_set is not None:
        found = [t for t in found if t[0] in scene_set]
    if ids is not None:
        wanted = list(dict.fromkeys([ids] if isinstance(ids, str) else ids))
        keep = set(wanted)
        found = [t for t in found if t[2].name in keep]
        # Asking for an episode that is not there is an error, never a silently shorter run.
        errors = [EpisodeError(Path(root) / i, "requested episode not found", episode=i)
                  for i in wanted if i not in present]
    if limit is not None:
        found = found[: max(0, int(limit))]
    return found, errors


def load_dataset(
    root: Path | str,
    # which episodes and how they are read, never what an episode's result is: neutral
    scenes: Annotated[Iterable[str], NEUTRAL] | None = None,  # A2A's six, or another group's place prefix ({place}_{n})
    ids: Annotated[Iterable[str], NEUTRAL] | None = None,
    limit: Annotated[int, ONE_UP, NEUTRAL] | None = None,
    ground_file: Path | str | None = None,
    on_error: str = "skip",
    check_frames: bool = True,
    max_frame_pixels: Annotated[int, ONE_UP, NEUTRAL] = DEFAULT_MAX_FRAME_PIXELS,
    strict: bool = False,
    frame_size: Annotated[tuple[int, int], ONE_UP] | None = FRAME_SIZE,  # (w, h)
) -> Dataset:
    """Load the episodes under ``root``, sorted by scene (SPEC order, other places after) then n.

    Selection happens on folder names before anything is read: ``scenes``, then ``ids``, then the first
    ``limit`` folders (so a broken episode inside the limit is reported, not replaced by the next one).
    Each episode gets ``check_episode``'s verdict (the validator's): ``on_error="skip"`` collects broken episodes
    in ``Dataset.errors`` (the first error of each), ``"raise"`` raises the first; warnings go to
    ``Dataset.warnings``. ``strict``: A2A's own format only. ``frame_size``: frames of another size are resized
    to it when read. ``check_frames=False`` (rescoring a run) skips the frame checks. A broken ground file always
    raises: it is not one episode's problem.
    """
    if on_error not in ("skip", "raise"):
        raise ValueError(f"on_error must be 'skip' or 'raise', got {on_error!r}")
    set_max_frame_pixels(max_frame_pixels)  # process-wide: frames are read later, by the episodes
    root = Path(root)
    if not root.is_dir():
        raise EpisodeError(root, "dataset root is not a folder" if root.exists() else "dataset root does not exist")
    gpath = Path(ground_file) if ground_file is not None else find_ground_file(root)
    ground = load_ground_categories(gpath) if gpath is not None else {}

    found, errors = episode_dirs(root, strict=strict)
    if scenes is not None or ids is not None:
        errors = []  # a folder with a bad name is outside any scene or id selection
    found, missing = select_episode_dirs(root, found, scenes=scenes, ids=ids, limit=limit, strict=strict)
    errors += missing
    if errors and on_error == "raise":
        raise errors[0]
    episodes, warnings = [], []
    for _, _, p in found:
        try:
            chk = check_episode(p, strict=strict, frame_size=frame_size, ground=ground.get(p.name),
                                check_frames=check_frames)
        except Exception as e:  # a bug or an OS fault is this episode's error, never the end of the load
            chk = EpisodeCheck(p, None, [Problem(p, f"internal error while checking: {type(e).__name__}: {e}")])
        err = chk.error()
        if err is not None:
            if on_error == "raise":
                raise err
            errors.append(err)
            continue
        episodes.append(chk.episode)
        warnings += chk.warnings
    return Dataset(root=root, episodes=episodes, errors=errors, warnings=warnings)


def _check_scenes(scenes: Iterable[str] | None, strict: bool = False) -> set[str] | None:
    if scenes is None:
        return None
    if isinstance(scenes, str):  # a single name, not its letters
        scenes = [scenes]
    s = set(scenes)
    if strict:
        unknown = sorted(s - set(SCENES))
        if unknown:
            raise ValueError(f"unknown scene(s) {', '.join(unknown)} (expected one of {', '.join(SCENES)})")
    bad = sorted(x for x in s if not isinstance(x, str) or not re.fullmatch(r"[A-Za-z][A-Za-z0-9_\-]*", x))
    if bad:
        raise ValueError(f"bad scene name(s) {', '.join(map(repr, bad))} (A2A's: {', '.join(SCENES)}; "
                         "or another place's prefix, letters first)")
    return s

