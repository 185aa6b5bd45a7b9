"""COCO input for tea-finetune is checked before pycocotools sees it (issue 28): crafted files that made it grow to
23 GB (a NaN in a polygon), segfault (an RLE of 100000 x 100000, run lengths past the image), raise raw KeyError /
TypeError / OverflowError, or read outside the images folder are each one DatasetError naming the file, the id and
the rule."""

from __future__ import annotations

import copy
import json
import os

import numpy as np
import pytest

from tea.finetune import coco
from tea.finetune.data import DatasetError, coco_samples

W, H = 40, 30
POLY = [[2, 2, 12, 2, 12, 12, 2, 12]]


def base() -> dict:
    return {"images": [{"id": 1, "file_name": "a.png", "width": W, "height": H}],
            "annotations": [{"id": 7, "image_id": 1, "category_id": 1, "segmentation": copy.deepcopy(POLY)}],
            "categories": [{"id": 1, "name": "sparse_plant"}]}


@pytest.fixture
def folder(tmp_path):
    import cv2

    (tmp_path / "img").mkdir()
    cv2.imwrite(str(tmp_path / "img" / "a.png"), np.zeros((H, W, 3), np.uint8))
    return tmp_path


def load(folder, data, raw: str | None = None):
    p = folder / "ann.json"
    p.write_text(raw if raw is not None else json.dumps(data))
    return coco_samples(p, folder / "img")


def ann(**changes):
    def f(d):
        d["annotations"][0].update(changes)
    return f


def image(**changes):
    def f(d):
        d["images"][0].update(changes)
    return f


def _compressed(mask: np.ndarray) -> str:
    from pycocotools import mask as mask_utils

    return mask_utils.encode(np.asfortranarray(mask.astype(np.uint8)))["counts"].decode()


def _dup_image(d):
    d["images"].append(dict(d["images"][0], file_name="b.png"))


def _dup_ann(d):
    d["annotations"].append(dict(d["annotations"][0]))


RULES = {  # the cases: each a rule of check_coco, named in the message with the annotation or image id
    "NaN in a polygon": (ann(segmentation=[[2, 2, float("nan"), 2, 12, 12]]), "annotation 7: .*finite number"),
    "Infinity in a polygon": (ann(segmentation=[[2, 2, float("inf"), 2, 12, 12]]), "annotation 7: .*finite number"),
    "a coordinate of 1e12": (ann(segmentation=[[2, 2, 1e12, 2, 12, 12]]), "annotation 7: .*far outside"),
    "an RLE of 100000 x 100000": (ann(segmentation={"size": [100000, 100000], "counts": [10 ** 10]}),
                                  "annotation 7: RLE size 100000x100000 .* not the image's 30x40"),
    "an RLE larger than its image": (ann(segmentation={"size": [60, 80], "counts": [4800]}),
                                     "annotation 7: RLE size 60x80"),
    "run lengths past the image": (ann(segmentation={"size": [H, W], "counts": [0, 5000]}),
                                   "annotation 7: RLE run lengths .* add up to the image's 1200"),
    "a negative run length": (ann(segmentation={"size": [H, W], "counts": [1300, -100]}), "annotation 7: RLE run"),
    "a garbage compressed RLE": (ann(segmentation={"size": [H, W], "counts": "\x7f\x01garbage~~"}),
                                 "annotation 7: compressed RLE 'counts' is not decodable"),
    "a compressed RLE of another size": (
        ann(segmentation={"size": [H, W], "counts": _compressed(np.ones((H + 5, W), bool))}),
        "annotation 7: RLE run lengths .* got 1400"),
    "an unknown category": (ann(category_id=9), "annotation 7: category_id 9 is no category"),
    "an unknown image": (ann(image_id=5), "annotation 7: image_id 5 is no image"),
    "a duplicate image id": (_dup_image, "image id 1 appears twice"),
    "a duplicate annotation id": (_dup_ann, "annotation 7: the id appears twice"),
    "file_name with ../": (image(file_name="../secret.png"), "image 1: file_name '../secret.png' is not a path inside"),
    "an absolute file_name": (image(file_name="/etc/passwd"), "image 1: file_name '/etc/passwd' is not a path inside"),
    "an image beyond the pixel limit": (image(width=5000, height=5000), "image 1: 5000x5000 is more than"),
}

MALFORMED = {  # the 13 shapes (and more) that ended in raw KeyError / TypeError / OverflowError tracebacks
    "top level a list": (lambda d: None, "not a COCO instance file", "[]"),
    "images an object": (lambda d: d.update(images={"id": 1}), "no 'images' list", None),
    "an image a string": (lambda d: d.update(images=["a.png"]), "image entry 0: expected an object", None),
    "an image without id": (lambda d: d["images"][0].pop("id"), "image entry 0: 'id' must be", None),
    "an image id a string": (image(id="1"), "image entry 0: 'id' must be", None),
    "an image id 1e30": (image(id=10 ** 30), "image entry 0: 'id' must be", None),
    "an image without file_name": (lambda d: d["images"][0].pop("file_name"), "image 1: 'file_name' must be", None),
    "width a string": (image(width="40"), "image 1: 'width' and 'height' must be positive integers", None),
    "height 10**30": (image(height=10 ** 30), "image 1: 'width' and 'height'", None),
    "width 0": (image(width=0), "image 1: 'width' and 'height'", None),
    "an annotation without image_id": (lambda d: d["annotations"][0].pop("image_id"), "annotation 7: image_id None",
                                       None),
    "an annotation without category_id": (lambda d: d["annotations"][0].pop("category_id"),
                                          "annotation 7: category_id None", None),
    "an annotation null": (lambda d: d["annotations"].append(None), "annotation entry 1: expected an object", None),
    "an annotation id a float": (ann(id=7.5), "annotation entry 0: 'id' must be", None),
    "segmentation a number": (ann(segmentation=5), "annotation 7: segmentation must be", None),
    "no segmentation": (ann(segmentation=[]), "annotation 7: has no segmentation", None),
    "a polygon of strings": (ann(segmentation=[["2", "2", "12", "2", "12", "12"]]), "coordinate 0 must be a finite",
                             None),
    "a polygon of odd length": (ann(segmentation=[[2, 2, 12, 2, 12]]), "polygon 0 must be a list of at least 3", None),
    "a polygon a number": (ann(segmentation=[5]), "polygon 0 must be a list", None),
    "an RLE without size": (ann(segmentation={"counts": [1200]}), "annotation 7: RLE 'size' must be", None),
    "RLE counts an object": (ann(segmentation={"size": [H, W], "counts": {"a": 1}}), "RLE 'counts' must be", None),
    "RLE counts floats": (ann(segmentation={"size": [H, W], "counts": [600.5, 599.5]}), "RLE 'counts' must be integers",
                          None),
    "a category without name": (lambda d: d["categories"][0].pop("name"), "category 1: 'name' must be", None),
    "a category id a list": (lambda d: d["categories"][0].update(id=[1]), "category entry 0: 'id' must be", None),
    "episode_id an object": (image(episode_id={"x": 1}), "image 1: 'episode_id' must be", None),
    "100k-deep JSON": (lambda d: None, "ann.json: ", "[" * 100_000),
    "not JSON": (lambda d: None, "ann.json: invalid JSON", "{bad"),
}


@pytest.mark.parametrize("case", RULES)
def test_each_rule_is_one_error_naming_the_id(folder, case):
    tamper, match = RULES[case]
    d = base()
    tamper(d)
    with pytest.raises(DatasetError, match=match) as info:
        load(folder, d)
    assert str(info.value).startswith(str(folder / "ann.json")) and "\n" not in str(info.value)


@pytest.mark.parametrize("case", MALFORMED)
def test_malformed_files_are_one_error_never_a_raw_traceback(folder, case):
    tamper, match, raw = MALFORMED[case]
    d = base()
    tamper(d)
    with pytest.raises(DatasetError, match=match):
        load(folder, d, raw)


def test_a_symlink_out_of_the_images_folder_is_refused(folder):
    os.symlink(folder / "outside", folder / "img" / "link")
    (folder / "outside").mkdir()
    with pytest.raises(DatasetError, match="image 1: file_name 'link/a.png' leads outside the images folder"):
        load(folder, _with(image(file_name="link/a.png")))


def _with(tamper):
    d = base()
    tamper(d)
    return d


def test_memory_is_bounded_before_decoding(folder, monkeypatch):
    """Many masks of a large image are refused from the JSON alone, before any is decoded."""
    d = _with(image(width=1000, height=1000))
    d["annotations"] = [{"id": i, "image_id": 1, "category_id": 1, "segmentation": POLY} for i in range(1100)]
    monkeypatch.setattr(coco, "decode_mask", lambda *a: pytest.fail("decoded before the check"))
    with pytest.raises(DatasetError, match="image 1: 1100 masks of 1000x1000 are more than 1024 MiB decoded"):
        load(folder, d)


def test_valid_masks_decode_as_pycocotools_does(folder):
    """The checked path decodes polygons, uncompressed and compressed RLE exactly as COCO.annToMask."""
    from pycocotools.coco import COCO

    ref = np.zeros((H, W), bool)
    ref[5:15, 20:32] = True
    runs = [H * 3, 6, H * W - H * 3 - 6]
    d = base()
    d["annotations"] += [{"id": 8, "image_id": 1, "category_id": 1, "segmentation": {"size": [H, W],
                                                                                      "counts": _compressed(ref)}},
                         {"id": 9, "image_id": 1, "category_id": 1, "segmentation": {"size": [H, W], "counts": runs}}]
    s = load(folder, d)
    api = COCO()
    api.dataset = d
    api.createIndex()
    for k, a in enumerate(d["annotations"]):
        assert np.array_equal(s[0].masks[k], api.annToMask(a).astype(bool)), a["id"]
    assert s[0].masks[1].sum() == 120 and s[0].masks[2].sum() == 6


@pytest.mark.parametrize("mask_seed", range(4))
def test_compressed_counts_reads_what_pycocotools_writes(mask_seed):
    from pycocotools import mask as mask_utils

    rng = np.random.default_rng(mask_seed)
    m = rng.random((37, 53)) < [0.02, 0.5, 0.98, 0.3][mask_seed]
    rle = mask_utils.encode(np.asfortranarray(m.astype(np.uint8)))
    runs = coco.compressed_counts(rle["counts"].decode())
    flat = m.flatten(order="F")
    assert sum(runs) == m.size and flat[: runs[0]].sum() == 0
    assert coco.compressed_counts("\x7f") is None and coco.compressed_counts("h") is None  # bad char, unfinished
