import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tea.segment.base import (
    Segmenter,
    SegmenterBase,
    check_image,
    make_config_key,
    segments_from_entry,
    segments_to_entry,
    sort_segments,
)
from tea.core.types import Segment

ROOT = Path(__file__).resolve().parents[2]


def _segs(h=37, w=53, n=4, seed=0):
    rng = np.random.default_rng(seed)
    return [
        Segment(mask=rng.random((h, w)) < 0.3, score=float(rng.random()), label=(None if i % 2 else f"c{i}"))
        for i in range(n)
    ]


def test_entry_roundtrip_odd_shape_through_json():
    import json

    segs = _segs()
    entry = json.loads(json.dumps(segments_to_entry(segs)))  # what the cache stores and gives back
    assert entry["format"] == "coco_rle/1"
    rle = entry["masks"][0]["segmentation"]
    assert rle["size"] == [37, 53] and isinstance(rle["counts"], str)  # COCO's compressed RLE, counts as text
    back = segments_from_entry(entry)
    assert len(back) == len(segs)
    for a, b in zip(segs, back):
        assert not b.decoded and b.area == a.area and b.shape == a.shape  # area from the runs
        assert b.mask.dtype == bool and np.array_equal(a.mask, b.mask)
        assert b.score == a.score and b.label == a.label
    back[0].mask[0, 0] = not back[0].mask[0, 0]  # writable


def test_entry_empty_and_compact():
    import json

    assert segments_from_entry(segments_to_entry([])) == []
    big = [Segment(mask=np.zeros((360, 640), bool)) for _ in range(20)]
    big[0].mask[100:200, 100:300] = True
    assert len(json.dumps(segments_to_entry(big))) < 4_000  # run-length encoded, not 20 x 230 kB


def test_entry_rejects_mixed_shapes_and_foreign_or_damaged_entries():
    with pytest.raises(ValueError):
        segments_to_entry([Segment(np.zeros((4, 4), bool)), Segment(np.zeros((4, 5), bool))])
    good = segments_to_entry(_segs(n=2))
    bad_size = {**good, "masks": [good["masks"][0], {**good["masks"][1], "segmentation": {"size": [3, 3], "counts": "9"}}]}
    for bad in (None, [], {"format": 2}, {**good, "format": "npz"}, {**good, "masks": [{"score": 1}]},
                {**good, "masks": [{**good["masks"][0], "segmentation": {"size": [37, 53], "counts": 5}}]}, bad_size):
        with pytest.raises(ValueError):
            segments_from_entry(bad)


def test_config_key_stable():
    a = make_config_key("x", 1, {"b": 0.1, "a": [1, 2], "c": None})
    b = make_config_key("x", 1, {"c": None, "a": [1, 2], "b": 0.1})
    assert a == b and a.startswith("x/v1:")
    assert make_config_key("x", 2, {"b": 0.1, "a": [1, 2], "c": None}) != a


def test_check_image():
    check_image(np.zeros((2, 3, 3), np.uint8))
    for bad in (np.zeros((2, 3), np.uint8), np.zeros((2, 3, 4), np.uint8), np.zeros((2, 3, 3), np.float32)):
        with pytest.raises(ValueError):
            check_image(bad)


def test_sort_and_default_batch():
    class Two(SegmenterBase):
        name = "two"

        def _segment(self, image):
            h, w = image.shape[:2]
            small = np.zeros((h, w), bool)
            small[0, 0] = True
            return sort_segments([Segment(small, 0.9), Segment(~small, 0.1)])

        def _key_params(self):
            return {}

    seg = Two()
    assert isinstance(seg, Segmenter)
    assert [s.area for s in seg.segment(np.zeros((4, 4, 3), np.uint8))] == [15, 1]


def test_import_is_light():
    code = (
        "import sys, tea.segment.base, tea.segment.sam2, tea.segment.superpixel, tea.segment.zone\n"
        "heavy = [m for m in ('torch', 'transformers', 'cv2', 'torchvision') if m in sys.modules]\n"
        "assert not heavy, heavy\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


@pytest.mark.parametrize("name", ["sam2", "superpixel", "zone"])
def test_yaml_instantiates(name, monkeypatch, tmp_path):
    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    monkeypatch.setenv("TEA_CHECKPOINTS", str(tmp_path))
    raw = OmegaConf.load(ROOT / "conf" / "segmenter" / f"{name}.yaml")
    # the zone segmenter reads the alarming zone of the main config (${tea.t_z} ...): give it one
    cfg = OmegaConf.merge({"tea": {"t_z": 0.32, "b_z": 0.4, "h_z": 0.1}}, {"segmenter": raw}).segmenter
    seg = instantiate(cfg)  # sam2 does not load weights here: loading is lazy
    assert seg.name == name
    assert isinstance(seg, Segmenter)
    assert isinstance(seg.config_key(), str)
    if name == "sam2":
        assert seg.checkpoints_dir == str(tmp_path) and seg._loaded is None
    # every constructor parameter is spelled out in the YAML
    import inspect

    params = set(inspect.signature(type(seg).__init__).parameters) - {"self"}
    assert params == set(k for k in cfg if k != "_target_")
