"""Read the A2A benchmark from disk (SPEC section 2).

Layout: ``{root}/{scene}_{n}/info.json``, ``label.json`` and ``frames/frame_{S}'{D}.jpg``. The reader runs the
cheap checks on every load (JSON, keys, label structure); decoding frames is the validator's job
(``tea.data.validate``; the bytes-level frame checks live in ``tea.core.frames``). The checks are written as
functions returning *all* problems, so the reader can raise the first and the validator can report every one with
the same wording.
"""

from __future__ import annotations

import csv
import io
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Iterator, Sequence

from tea.core.errors import EpisodeError
from tea.core.frames import (  # noqa: F401  (re-exported: the data layer's frame API)
    DEFAULT_MAX_FRAME_PIXELS,
    decode_frame,
    decode_frame_bytes,
    frame_problem,
    jpeg_problem,
    jpeg_size,
    set_max_frame_pixels,
)
from tea.core.jsonio import read_json as _read_json
from tea.core.types import (
    GROUND_CATEGORIES,
    LABEL_ACTIONS,
    LABEL_END_SENTINEL,
    SCENES,
    Action,
    Episode,
    LabelSpan,
    frame_name,
    parse_time,
    to_ms,
)

FRAME_SIZE: tuple[int, int] = (640, 360)  # (width, height) of every A2A frame
REQUIRED_INFO_KEYS: tuple[str, ...] = ("episode_id", "instruction", "length")
GROUND_FILE_NAMES: tuple[str, ...] = ("ground_categories.json", "ground_categories.csv")  # auto-detected in root

# matched whole (fullmatch): "$" alone would accept a name ending in a newline ("garden_8\n")
_DIR_NAME = re.compile(r"([A-Za-z]+)_(\d+)")
_FRAME_FILE = re.compile(r"frame_(.*)\.jpg")


# --------------------------------------------------------------------------- names


def parse_episode_dir_name(name: str) -> tuple[str, int]:
    """``"village_12"`` -> ``("village", 12)``. Raises ValueError for other shapes or unknown scenes."""
    m = _DIR_NAME.fullmatch(name)
    if not m:
        raise ValueError(f"folder name {name!r} is not of the form {{scene}}_{{n}}")
    scene, digits = m.group(1), m.group(2)
    if scene not in SCENES:
        raise ValueError(f"unknown scene {scene!r} in folder name {name!r} (expected one of {', '.join(SCENES)})")
    # Leading zeros would let village_012 and village_12 name the same episode.
    if digits != str(int(digits)) or int(digits) < 1:
        raise ValueError(f"folder name {name!r}: n must be a positive integer without leading zeros")
    return scene, int(digits)


def episode_sort_key(scene: str, n: int) -> tuple[int, int]:
    """SPEC table order of scenes, then n numerically (village_2 before village_10)."""
    return (SCENES.index(scene), n)


# --------------------------------------------------------------------------- JSON files


def read_json(path: Path) -> Any:
    """Parse a JSON file; every failure becomes an EpisodeError naming the file (with line and column)."""
    return _read_json(path, EpisodeError)


def _is_number(x: Any) -> bool:
    # bool is an int in Python but never a valid time or length.
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _fmt(x: float) -> str:
    """Short float text for messages: 12.4, not 12.399999999999999."""
    return f"{float(x):.3f}".rstrip("0").rstrip(".") if math.isfinite(x) else str(x)


# --------------------------------------------------------------------------- info.json


def info_problems(obj: Any) -> list[str]:
    """Every problem of a parsed ``info.json`` (empty list: fine). Unknown keys are not problems."""
    if not isinstance(obj, dict):
        return [f"expected a JSON object, got {type(obj).__name__}"]
    out = [f"missing required key {k!r}" for k in REQUIRED_INFO_KEYS if k not in obj]
    if "episode_id" in obj and not (isinstance(obj["episode_id"], str) and obj["episode_id"]):
        out.append(f"'episode_id' must be a non-empty string, got {obj['episode_id']!r}")
    if "instruction" in obj:
        ins = obj["instruction"]
        if not isinstance(ins, str):
            out.append(f"'instruction' must be a string, got {type(ins).__name__}")
        elif not ins.strip():
            out.append("'instruction' is empty")
    if "length" in obj:
        ln = obj["length"]
        if not _is_number(ln):
            out.append(f"'length' must be a number, got {ln!r}")
        elif not math.isfinite(ln):
            out.append(f"'length' must be finite, got {ln!r}")
    return out


def parse_info(obj: Any, path: Path) -> tuple[str, str, float, dict[str, Any]]:
    """-> (episode_id, instruction, length, extra keys). Raises EpisodeError on the first problem."""
    problems = info_problems(obj)
    if problems:
        raise EpisodeError(path, problems[0])
    extra = {k: v for k, v in obj.items() if k not in REQUIRED_INFO_KEYS}
    return obj["episode_id"], obj["instruction"], float(obj["length"]), extra


# --------------------------------------------------------------------------- label.json


def _segment_problems(i: int, seg: Any) -> tuple[list[str], LabelSpan | None]:
    """Problems of one segment, and its span when the times are usable (action may still be bad).

    Keeping the span of a segment with a bad action lets the contiguity checks still run around it.
    """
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
    span = LabelSpan(float(tr[0]), float(tr[1]), action if isinstance(action, str) else "")
    bad_times = False
    if span.start_ms < 0:
        out.append(f"{where}: negative start time {_fmt(span.start)}")
        bad_times = True
    if span.start_ms >= span.end_ms:
        out.append(f"{where}: start {_fmt(span.start)} is not before end {_fmt(span.end)}")
        bad_times = True
    return out, (None if bad_times else span)


def label_problems(obj: Any) -> list[str]:
    """Every problem of a parsed ``label.json`` (empty list: fine)."""
    if not isinstance(obj, list):
        return [f"expected a JSON list of segments, got {type(obj).__name__}"]
    if not obj:
        return ["no segments"]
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
    if isinstance(last, dict) and isinstance(last.get("action"), str) and last["action"] != Action.STOP.value:
        out.append(f"last segment is {last['action']!r}, expected '[STOP]'")
    if spans[-1] is not None and spans[-1].end_ms != to_ms(LABEL_END_SENTINEL):
        out.append(f"last segment ends at {_fmt(spans[-1].end)}, expected {_fmt(LABEL_END_SENTINEL)}")
    return out


def parse_labels(obj: Any, path: Path) -> tuple[LabelSpan, ...]:
    problems = label_problems(obj)
    if problems:
        raise EpisodeError(path, problems[0])
    return tuple(LabelSpan(float(s["time_range"][0]), float(s["time_range"][1]), s["action"]) for s in obj)


# --------------------------------------------------------------------------- frames


@dataclass
class FrameListing:
    """What ``frames/`` holds. Only ``frames`` is used by the reader; the rest is for the validator."""

    frames: dict[int, Path] = field(default_factory=dict)
    bad_names: list[tuple[Path, str]] = field(default_factory=list)  # frame_*.jpg whose time does not parse
    duplicates: list[tuple[Path, Path]] = field(default_factory=list)  # (ignored, kept): same tick twice
    ignored: list[Path] = field(default_factory=list)  # anything else (not frame_*.jpg)


def list_frames(frames_dir: Path) -> FrameListing:
    """List ``frames/`` without opening any image. A missing folder gives an empty listing."""
    out = FrameListing()
    frames_dir = Path(frames_dir)
    try:  # scandir: names and file types from one directory read, no stat per frame; sorted by name (str)
        with os.scandir(frames_dir) as it:
            entries = sorted((e.name, e.is_file()) for e in it)
    except (FileNotFoundError, NotADirectoryError):
        return out
    for name, is_file in entries:
        p = frames_dir / name
        m = _FRAME_FILE.fullmatch(name)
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


def missing_frame_ticks(frames: dict[int, Path], last_tick: int) -> list[int]:
    return [k for k in range(last_tick + 1) if k not in frames]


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


def frames_problem(episode: Episode) -> str | None:
    """The reason the frames cannot serve the episode (a tick 0..label stop without a file), or None."""
    need = episode.label_stop_tick
    miss = missing_frame_ticks(episode.frames, need)
    if not miss:
        return None
    return (
        f"missing {len(miss)} of {need + 1} frames needed up to the label stop "
        f"t={_fmt(episode.label_stop_time)} s (last needed {frame_name(need)}): {describe_ticks(miss)}"
    )


# --------------------------------------------------------------------------- ground categories


def normalise_ground(value: str) -> str:
    """Accept the paper's spellings too: "Paved road", "sparse-plant" -> paved_road, sparse_plant."""
    return re.sub(r"[\s\-]+", "_", value.strip().lower())


def load_ground_categories(path: Path | str) -> dict[str, str]:
    """Read ``{episode_id: category}`` from JSON (an object) or CSV (``episode_id,category``, header optional)."""
    path = Path(path)
    if path.suffix.lower() == ".csv":
        try:
            text = path.read_text(encoding="utf-8-sig")
        except FileNotFoundError:
            raise EpisodeError(path, "missing file") from None
        rows = _ground_csv_rows(text, path)
    else:
        obj = read_json(path)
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


# --------------------------------------------------------------------------- episodes


def load_episode(path: Path, ground: str | None = None, check_frames: bool = False) -> Episode:
    """Load one episode folder. Frames are only listed, not decoded.

    ``check_frames``: also require a frame for every tick 0..label stop (file presence only; the validator
    decodes them).
    """
    path = Path(path)
    try:
        return _load_episode(path, ground, check_frames)
    except EpisodeError as e:  # whichever file it names, the error is this episode's (errors.json, shards)
        if e.episode is None:
            e.episode = path.name
        raise


def _load_episode(path: Path, ground: str | None, check_frames: bool) -> Episode:
    if not path.is_dir():
        raise EpisodeError(path, "not an episode folder" if path.exists() else "missing episode folder")
    try:
        scene, _ = parse_episode_dir_name(path.name)
    except ValueError as e:
        raise EpisodeError(path, str(e)) from None
    info_path = path / "info.json"
    episode_id, instruction, length, extra = parse_info(read_json(info_path), info_path)
    if episode_id != path.name:
        raise EpisodeError(info_path, f"episode_id {episode_id!r} does not match folder name {path.name!r}")
    label_path = path / "label.json"
    labels = parse_labels(read_json(label_path), label_path)
    if ground is not None and normalise_ground(ground) not in GROUND_CATEGORIES:
        raise EpisodeError(path, f"unknown ground category {ground!r} (expected one of {', '.join(GROUND_CATEGORIES)})")
    frames_dir = path / "frames"
    ep = Episode(
        episode_id=episode_id,
        scene=scene,
        instruction=instruction,
        length=length,
        labels=labels,
        frames=list_frames(frames_dir).frames,
        path=path,
        ground=normalise_ground(ground) if ground is not None else None,
        extra=extra,
    )
    if check_frames:
        if not frames_dir.is_dir():
            raise EpisodeError(frames_dir, "missing frames folder")
        reason = frames_problem(ep)
        if reason:
            raise EpisodeError(frames_dir, reason)
    return ep


@dataclass
class Dataset:
    root: Path
    episodes: list[Episode]
    errors: list[EpisodeError] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.episodes)

    def __iter__(self) -> Iterator[Episode]:
        return iter(self.episodes)

    def by_id(self, episode_id: str) -> Episode:
        for ep in self.episodes:
            if ep.episode_id == episode_id:
                return ep
        raise KeyError(f"no episode {episode_id!r} in {self.root}")

    @property
    def ids(self) -> list[str]:
        return [ep.episode_id for ep in self.episodes]


def episode_dirs(root: Path) -> tuple[list[tuple[str, int, Path]], list[EpisodeError]]:
    """Sorted ``(scene, n, folder)`` of every episode folder in root, plus errors for folders with bad names.

    Files in root (README, the ground file) and hidden entries are not episodes and are skipped.
    """
    found, errors = [], []
    for p in Path(root).iterdir():
        if p.name.startswith(".") or not p.is_dir():
            continue
        try:
            scene, n = parse_episode_dir_name(p.name)
        except ValueError as e:
            errors.append(EpisodeError(p, str(e), episode=p.name))
            continue
        found.append((scene, n, p))
    found.sort(key=lambda t: episode_sort_key(t[0], t[1]))
    errors.sort(key=lambda e: e.path.name)
    return found, errors


def select_episode_dirs(
    root: Path,
    found: list[tuple[str, int, Path]],
    scenes: Iterable[str] | None = None,
    ids: Iterable[str] | None = None,
    limit: int | None = None,
) -> tuple[list[tuple[str, int, Path]], list[EpisodeError]]:
    """Apply the selection to sorted episode folders: scenes, then ids, then the first ``limit``.

    Returns the kept folders and an error for each requested id that has no folder.
    """
    scene_set = _check_scenes(scenes)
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
    scenes: Iterable[str] | None = None,
    ids: Iterable[str] | None = None,
    limit: int | None = None,
    ground_file: Path | str | None = None,
    on_error: str = "skip",
    check_frames: bool = False,
    max_frame_pixels: int = DEFAULT_MAX_FRAME_PIXELS,
) -> Dataset:
    """Load the episodes under ``root``, sorted by scene (SPEC order) then n.

    Selection happens on folder names before anything is read: ``scenes``, then ``ids``, then the first
    ``limit`` folders (so a broken episode inside the limit is reported, not replaced by the next one).
    ``on_error="skip"`` collects broken episodes in ``Dataset.errors``; ``"raise"`` raises the first.
    A broken ground file always raises: it is not one episode's problem.
    """
    if on_error not in ("skip", "raise"):
        raise ValueError(f"on_error must be 'skip' or 'raise', got {on_error!r}")
    set_max_frame_pixels(max_frame_pixels)  # process-wide: frames are read later, by the episodes
    root = Path(root)
    if not root.is_dir():
        raise EpisodeError(root, "dataset root is not a folder" if root.exists() else "dataset root does not exist")
    gpath = Path(ground_file) if ground_file is not None else find_ground_file(root)
    ground = load_ground_categories(gpath) if gpath is not None else {}

    found, errors = episode_dirs(root)
    if scenes is not None or ids is not None:
        errors = []  # a folder with a bad name is outside any scene or id selection
    found, missing = select_episode_dirs(root, found, scenes=scenes, ids=ids, limit=limit)
    errors += missing
    if errors and on_error == "raise":
        raise errors[0]
    episodes = []
    for _, _, p in found:
        try:
            episodes.append(load_episode(p, ground=ground.get(p.name), check_frames=check_frames))
        except EpisodeError as e:
            if on_error == "raise":
                raise
            errors.append(e)
    return Dataset(root=root, episodes=episodes, errors=errors)


def _check_scenes(scenes: Iterable[str] | None) -> set[str] | None:
    if scenes is None:
        return None
    if isinstance(scenes, str):  # a single name, not its letters
        scenes = [scenes]
    s = set(scenes)
    unknown = sorted(s - set(SCENES))
    if unknown:
        raise ValueError(f"unknown scene(s) {', '.join(unknown)} (expected one of {', '.join(SCENES)})")
    return s


__all__ = [
    "DEFAULT_MAX_FRAME_PIXELS",
    "FRAME_SIZE",
    "Dataset",
    "EpisodeError",
    "FrameListing",
    "episode_dirs",
    "select_episode_dirs",
    "find_ground_file",
    "info_problems",
    "label_problems",
    "decode_frame",
    "decode_frame_bytes",
    "frame_problem",
    "jpeg_problem",
    "jpeg_size",
    "set_max_frame_pixels",
    "list_frames",
    "load_dataset",
    "load_episode",
    "load_ground_categories",
    "parse_episode_dir_name",
    "read_json",
]
