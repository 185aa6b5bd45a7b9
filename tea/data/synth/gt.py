"""Ground truth the A2A data lacks: per-frame instance and traversability masks, per-episode facts.

Layout next to the A2A files (A2A readers ignore it)::

    {ep}/gt/gt.json                      ground category, subtask list, landmarks, camera, poses per tick
    {ep}/gt/instances.json               {id: {"class", "height"[, "name"]}} for every id in the masks
    {ep}/gt/instances/frame_S'D.png      instance ids: 8-bit PNG when every id of the episode is < 256, else 16-bit
    {ep}/gt/traversability_{robot}/frame_S'D.png   uint8: 1 traversable, 0 not, 255 unknown (sky)

Traversability is a rule table per robot identity over GT classes. A rule is True/False, or a number: the
tallest plant (m) the robot walks through (crops and clumps lower than that are traversable).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from tea.core.types import frame_name

from .vocab import OBJECT_CLASSES, UNKNOWN_CLASSES

TRAVERSABLE, BLOCKED, UNKNOWN = 1, 0, 255

_COMMON_BLOCKED = {c: False for c in OBJECT_CLASSES}
TRAVERSABILITY_RULES: dict[str, dict[str, bool | float]] = {
    # four-leg robotic dog: steps through low vegetation, not through tall crops or anything solid
    "dog": {**_COMMON_BLOCKED, "paved_road": True, "dirt": True, "meadow": True, "sparse_plant": True, "water": False, "crop": 0.3, "plant_clump": 0.3},
    # a person could step over tiny plants but should not trample seedling fields or crop rows
    "human": {**_COMMON_BLOCKED, "paved_road": True, "dirt": True, "meadow": True, "sparse_plant": False, "water": False, "crop": False, "plant_clump": 0.15},
    # a small wheeled rover: needs firm, fairly even ground
    "wheeled": {**_COMMON_BLOCKED, "paved_road": True, "dirt": True, "meadow": True, "sparse_plant": False, "water": False, "crop": False, "plant_clump": 0.05},
}
ROBOTS: tuple[str, ...] = tuple(TRAVERSABILITY_RULES)
DEFAULT_ROBOTS: tuple[str, ...] = ("dog",)


def traversable(robot: str, cls: str, height: float = 0.0) -> int:
    """1 / 0 / 255 for one instance of class ``cls`` (of ``height`` m) and a robot identity."""
    if cls in UNKNOWN_CLASSES:
        return UNKNOWN
    try:
        rule = TRAVERSABILITY_RULES[robot][cls]
    except KeyError:
        raise KeyError(f"no traversability rule for robot {robot!r}, class {cls!r} (robots: {ROBOTS})") from None
    if isinstance(rule, bool):
        return TRAVERSABLE if rule else BLOCKED
    return TRAVERSABLE if height <= float(rule) else BLOCKED


def traversability_lut(robot: str, instances: dict[int, dict]) -> np.ndarray:
    """uint8 lookup table id -> 1/0/255 for an episode's instances (unlisted ids: 255)."""
    n = max([0] + [int(i) for i in instances]) + 1
    lut = np.full(n, UNKNOWN, np.uint8)
    for i, d in instances.items():
        lut[int(i)] = traversable(robot, d["class"], float(d.get("height", 0.0)))
    return lut


# --------------------------------------------------------------------------- readers


def load_gt_episode(ep_path: Path | str) -> dict:
    """The per-episode GT (``gt/gt.json``): ground, subtask_count, subtasks, landmarks, camera, poses, ..."""
    p = Path(ep_path, "gt") / "gt.json"
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise FileNotFoundError(f"{p}: no synthetic ground truth here (not a tea-synth episode?)") from None


def load_instance_classes(ep_path: Path | str) -> dict[int, dict]:
    p = Path(ep_path, "gt") / "instances.json"
    return {int(k): v for k, v in json.loads(p.read_text(encoding="utf-8")).items()}


def _read_png(p: Path) -> np.ndarray:
    import cv2

    a = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
    if a is None:
        raise FileNotFoundError(f"{p}: missing or unreadable GT mask")
    return a


def load_gt_instances(ep_path: Path | str, tick: int) -> tuple[np.ndarray, dict[int, str]]:
    """(uint16 instance ids (h, w), {id: class name}) of the frame at ``tick``."""
    ids = _read_png(Path(ep_path, "gt", "instances", frame_name(tick).replace(".jpg", ".png")))
    return ids.astype(np.uint16, copy=False), {i: d["class"] for i, d in load_instance_classes(ep_path).items()}


def load_gt_traversability(ep_path: Path | str, tick: int, robot: str = "dog") -> np.ndarray:
    """uint8 (h, w): 1 traversable, 0 non-traversable, 255 unknown, for ``robot``.

    Reads the stored mask when the split was generated for that robot, else derives it from the
    instance masks and ``TRAVERSABILITY_RULES`` (identical result).
    """
    p = Path(ep_path, "gt") / f"traversability_{robot}" / frame_name(tick).replace(".jpg", ".png")
    if p.exists():
        return _read_png(p)
    ids, _ = load_gt_instances(ep_path, tick)
    lut = traversability_lut(robot, load_instance_classes(ep_path))
    return lut[np.minimum(ids, len(lut) - 1)]
