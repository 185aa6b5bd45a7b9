"""A tiny synthetic-format split written by hand (fast) and a tiny random SAM 2 checkpoint."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from tea.core.types import frame_name

H, W = 360, 640
# instance id -> (class, box x0, y0, x1, y1); ids 0..9 are stuff in the generator (0 sky, 6 sparse_plant)
OBJECTS = {10: ("tree", 60, 120, 140, 300), 11: ("rock", 300, 250, 420, 330), 12: ("bench", 480, 180, 600, 260)}


def write_fake_episode(root: Path, eid: str, ground: str, ticks=(0, 10, 20), shift: int = 0) -> Path:
    import cv2

    ep = root / eid
    (ep / "frames").mkdir(parents=True)
    (ep / "gt" / "instances").mkdir(parents=True)
    (ep / "gt" / "gt.json").write_text(json.dumps({"ground": ground}))
    inst = {"0": {"class": "sky", "height": 0.0}, "6": {"class": "sparse_plant", "height": 0.0}}
    inst.update({str(i): {"class": c, "height": 1.0} for i, (c, *_) in OBJECTS.items()})
    (ep / "gt" / "instances.json").write_text(json.dumps(inst))
    colours = {0: (230, 200, 170), 6: (60, 120, 90), 10: (40, 60, 80), 11: (128, 128, 128), 12: (30, 30, 215)}
    for k, t in enumerate(ticks):
        ids = np.zeros((H, W), np.uint8)
        ids[120:] = 6
        for i, (_, x0, y0, x1, y1) in OBJECTS.items():
            dx = shift + 8 * k
            ids[y0:y1, x0 + dx : x1 + dx] = i
        img = np.zeros((H, W, 3), np.uint8)
        for i, c in colours.items():
            img[ids == i] = c
        cv2.imwrite(str(ep / "frames" / frame_name(t)), img)
        cv2.imwrite(str(ep / "gt" / "instances" / frame_name(t).replace(".jpg", ".png")), ids)
    return ep


@pytest.fixture(scope="session")
def fake_split(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("fake_synth")
    write_fake_episode(root, "forest_1", "sparse_plant")
    write_fake_episode(root, "mountain_1", "sparse_plant", shift=20)
    write_fake_episode(root, "farm_1", "dirt")
    return root


@pytest.fixture(scope="session")
def tiny_sam2(tmp_path_factory) -> Path:
    pytest.importorskip("transformers")
    from tea.segment.sam2 import save_tiny_random_sam2

    return save_tiny_random_sam2(tmp_path_factory.mktemp("tiny") / "tiny-sam2")
