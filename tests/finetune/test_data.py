import json

import numpy as np
import pytest

from tea.finetune.data import (Augment, DatasetError, Sample, check_samples, coco_samples, split_by_episode,
                               synthetic_episodes, synthetic_samples)


def test_split_by_episode_no_leakage_and_stable():
    ids = [f"farm_{i}" for i in range(1, 11)]
    train, held = split_by_episode(ids, 0.3, seed=1)
    assert len(held) == 3 and set(train) | set(held) == set(ids) and not set(train) & set(held)
    # order-independent, and an episode's side does not depend on the others
    assert split_by_episode(list(reversed(ids)), 0.3, seed=1) == (train, held)
    assert split_by_episode(ids, 0.3, seed=2) != (train, held)
    assert split_by_episode(["a_1", "b_1"], 0.9) [0] and split_by_episode(["a_1", "b_1"], 0.01)[1]
    with pytest.raises(DatasetError, match="at least 2"):
        split_by_episode(["farm_1"])
    with pytest.raises(DatasetError, match="not in the selected"):
        split_by_episode(ids, heldout_ids=["nope_1"])
    assert split_by_episode(ids, heldout_ids=["farm_3"]) == (sorted(i for i in ids if i != "farm_3"), ["farm_3"])


def test_synthetic_ground_and_class_filter(fake_split):
    eps = synthetic_episodes(fake_split, "sparse_plant")
    assert sorted(p.name for p in eps) == ["forest_1", "mountain_1"]
    assert len(synthetic_episodes(fake_split, None)) == 3
    with pytest.raises(DatasetError, match="no synthetic episode"):
        synthetic_episodes(fake_split, "paved_road")
    train, held = split_by_episode([p.name for p in eps], 0.5)
    samples = synthetic_samples([p for p in eps if p.name in train], frame_stride=10)
    assert len(samples) == 3 and {s.episode_id for s in samples} == set(train)  # frames never cross the split
    s = samples[0]
    # sky is never a target; ground and the three objects are
    assert sorted(s.classes) == ["bench", "rock", "sparse_plant", "tree"]
    assert s.masks.shape == (4, 360, 640) and s.masks[s.classes.index("rock")].sum() == 120 * 80
    assert s.traversability.shape == (360, 640) and set(np.unique(s.traversability)) <= {0, 1, 255}
    only = synthetic_samples(eps[:1], classes=["tree"], frame_stride=20)
    assert len(only) == 2 and all(x.classes == ["tree"] for x in only)
    assert synthetic_samples(eps[:1], exclude_classes=["sparse_plant"], max_frames_per_episode=1)[0].classes == \
        ["tree", "rock", "bench"]
    with pytest.raises(DatasetError, match="unknown GT class"):
        synthetic_samples(eps[:1], classes=["unicorn"])


def _coco(tmp_path, anns, size=(40, 30)):
    import cv2

    (tmp_path / "img").mkdir(exist_ok=True)
    w, h = size
    cv2.imwrite(str(tmp_path / "img" / "a.png"), np.zeros((h, w, 3), np.uint8))
    data = {"images": [{"id": 1, "file_name": "a.png", "width": w, "height": h, "episode_id": "field_1"}],
            "annotations": anns, "categories": [{"id": 1, "name": "trunk"}, {"id": 2, "name": "leaf"}]}
    p = tmp_path / "ann.json"
    p.write_text(json.dumps(data))
    return p


def test_coco_polygons_and_rle_decode(tmp_path):
    from pycocotools import mask as mask_utils

    ref = np.zeros((30, 40), np.uint8, order="F")
    ref[5:15, 20:32] = 1  # 10 x 12 = 120 px
    rle = mask_utils.encode(ref)
    rle["counts"] = rle["counts"].decode()
    # uncompressed RLE: column-major run lengths starting with zeros
    flat = np.asfortranarray(np.zeros((30, 40), np.uint8))
    flat[0:3, 0:2] = 1  # 6 px
    runs, cur, n = [], 0, 0
    for v in flat.flatten(order="F"):
        if v != cur:
            runs.append(n)
            cur, n = v, 0
        n += 1
    runs.append(n)
    anns = [
        {"id": 1, "image_id": 1, "category_id": 1, "iscrowd": 0, "segmentation": [[2, 2, 12, 2, 12, 12, 2, 12]]},
        {"id": 2, "image_id": 1, "category_id": 2, "iscrowd": 0, "segmentation": rle},
        {"id": 3, "image_id": 1, "category_id": 2, "iscrowd": 1, "segmentation": {"size": [30, 40], "counts": runs}},
    ]
    s = coco_samples(_coco(tmp_path, anns), tmp_path / "img")
    assert len(s) == 1 and s[0].episode_id == "field_1" and s[0].classes == ["trunk", "leaf", "leaf"]
    counts = s[0].masks.reshape(3, -1).sum(1).tolist()
    assert counts[1] == 120 and counts[2] == 6
    assert 100 <= counts[0] <= 121  # a 10 x 10 polygon rasterised by pycocotools
    assert s[0].masks[1][5:15, 20:32].all()
    only = coco_samples(_coco(tmp_path, anns), tmp_path / "img", categories=["trunk"])
    assert only[0].classes == ["trunk"]


def test_coco_errors_name_the_file(tmp_path):
    poly = [{"id": 1, "image_id": 1, "category_id": 1, "segmentation": [[2, 2, 12, 2, 12, 12]]}]
    p = _coco(tmp_path, [])
    with pytest.raises(DatasetError, match="ann.json: no annotations"):
        coco_samples(p, tmp_path / "img")
    p = _coco(tmp_path, poly)
    with pytest.raises(DatasetError, match="a.png: image of ann.json"):
        coco_samples(p, tmp_path / "elsewhere")
    data = json.loads(p.read_text())
    data["images"][0]["width"] = 99
    p.write_text(json.dumps(data))
    with pytest.raises(DatasetError, match="ann.json: image a.png is 40x30, the JSON says 99x30"):
        coco_samples(p, tmp_path / "img")
    p.write_text("{bad")
    with pytest.raises(DatasetError, match="ann.json: invalid JSON"):
        coco_samples(p, tmp_path / "img")
    with pytest.raises(DatasetError, match="has no frames"):
        check_samples([], "held-out", "x")


def test_augment_keeps_masks_aligned():
    img = np.zeros((60, 80, 3), np.uint8)
    m = np.zeros((2, 60, 80), bool)
    m[0, 10:30, 5:25] = True
    m[1, 40:50, 50:70] = True
    img[m[0]] = (0, 0, 255)
    img[m[1]] = (255, 0, 0)
    s = Sample(img, m, ["a", "b"], "e", "f")
    aug = Augment(flip_p=1.0, scale=(1.3, 1.3), brightness=0.0, contrast=0.0, saturation=0.0, hue=0.0)
    out = aug(s, seed=3)
    assert out.masks.shape == m.shape and out.masks.dtype == bool
    # flipped: the red square moved to the right half, and its mask with it
    assert out.masks[0][:, 40:].sum() > out.masks[0][:, :40].sum()
    for k, ch in ((0, 2), (1, 0)):
        inside = out.image[out.masks[k]][:, ch].astype(int)
        assert inside.mean() > 200  # the mask covers the pixels of its colour
    # same seed, same result; colour jitter leaves the masks alone
    again = aug(s, seed=3)
    assert np.array_equal(again.masks, out.masks) and np.array_equal(again.image, out.image)
    col = Augment(flip_p=0.0, scale=(1.0, 1.0), brightness=0.5)(s, seed=1)
    assert np.array_equal(col.masks, m)
