"""A COCO instance-segmentation file checked before anything decodes it, and its masks decoded within bounds.

pycocotools trusts its input: one NaN in a polygon makes its rasteriser walk without end (the process grew to
23 GB), an RLE whose size or run lengths exceed the image writes past its buffer (a segfault), a huge size or id
overflows a C integer, and ``COCO.createIndex`` lets a second image of one id replace the first. ``check_coco``
refuses each of those in pure Python, naming the file, the image or annotation id and the rule; only then are
masks decoded (``decode_mask``), each at most ``MAX_IMAGE_PIXELS`` and every image's masks together at most
``MAX_MASK_BYTES``, so memory is bounded whatever the file says. No library validates COCO files this way (the
official API and its forks assume well-formed input), hence the code here.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Callable

import numpy as np

from tea.core.frames import DEFAULT_MAX_FRAME_PIXELS

MAX_IMAGE_PIXELS = DEFAULT_MAX_FRAME_PIXELS  # as a run's frames: a larger image is refused from the JSON alone
MAX_MASK_BYTES = 1 << 30  # one image's decoded masks together (bool, one byte a pixel)
MAX_POLYGON_COORDS = 200_000  # every polygon of one annotation together (x and y counted apart)
MAX_FILE_BYTES = 1 << 30

Fail = Callable[[str], Exception]


def _is_id(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and 0 <= v < 1 << 63


def _is_side(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and 1 <= v <= 1 << 20


def _ids(items: list, what: str, fail: Fail) -> dict[int, dict]:
    """{id: entry} of the images or categories list; each an object with a unique integer id."""
    out: dict[int, dict] = {}
    for i, item in enumerate(items):
        if not isinstance(item, dict):
            raise fail(f"{what} entry {i}: expected an object, got {type(item).__name__}")
        if not _is_id(item.get("id")):
            raise fail(f"{what} entry {i}: 'id' must be a non-negative integer, got {item.get('id')!r}")
        if item["id"] in out:
            raise fail(f"{what} id {item['id']} appears twice (entries must have unique ids)")
        out[item["id"]] = item
    return out


def _check_file_name(name: Any, images_dir: Path, where: str, fail: Fail) -> None:
    if not isinstance(name, str) or not name:
        raise fail(f"{where}: 'file_name' must be a non-empty string, got {name!r}")
    p = Path(name)
    if p.is_absolute() or ".." in p.parts or "\\" in name or "\0" in name:
        raise fail(f"{where}: file_name {name!r} is not a path inside the images folder (no absolute path, no '..')")
    root = images_dir.resolve()
    if root not in (images_dir / p).resolve().parents:  # a symlink that leads out of it
        raise fail(f"{where}: file_name {name!r} leads outside the images folder {images_dir}")


def _check_polygons(seg: list, h: int, w: int, where: str, fail: Fail) -> None:
    total = 0
    for k, poly in enumerate(seg):
        if not isinstance(poly, list) or len(poly) < 6 or len(poly) % 2:
            raise fail(f"{where}: polygon {k} must be a list of at least 3 x, y pairs")
        total += len(poly)
        if total > MAX_POLYGON_COORDS:
            raise fail(f"{where}: more than {MAX_POLYGON_COORDS} polygon coordinates")
        for j, v in enumerate(poly):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise fail(f"{where}: polygon {k} coordinate {j} must be a finite number, got {v!r}")
            side = w if j % 2 == 0 else h
            if not -side <= v <= 2 * side:  # bounded work: the rasteriser walks the outline pixel by pixel
                raise fail(f"{where}: polygon {k} coordinate {j} = {v} is far outside the {w}x{h} image")


def compressed_counts(s: str) -> list[int] | None:
    """The run lengths of a compressed COCO RLE string (the format of pycocotools' ``rleToString``), or None when
    it is not one: 6 bits a character from '0', 5 of value and a continuation bit, the last chunk's top bit the
    sign, and from the third count on a delta from the count two before."""
    counts: list[int] = []
    i, n = 0, len(s)
    while i < n:
        x, k, more = 0, 0, True
        while more:
            if i >= n:
                return None
            c = ord(s[i]) - 48
            if not 0 <= c < 64:
                return None
            x |= (c & 0x1F) << (5 * k)
            more = bool(c & 0x20)
            i += 1
            k += 1
            if not more and (c & 0x10):
                x |= -1 << (5 * k)
            if k > 13:  # more than 64 bits
                return None
        if len(counts) > 2:
            x += counts[-2]
        counts.append(x)
    return counts


def _check_rle(seg: dict, h: int, w: int, where: str, fail: Fail) -> None:
    size, counts = seg.get("size"), seg.get("counts")
    if not (isinstance(size, list) and len(size) == 2 and all(_is_side(v) for v in size)):
        raise fail(f"{where}: RLE 'size' must be [height, width], got {size!r}")
    if size != [h, w]:
        raise fail(f"{where}: RLE size {size[0]}x{size[1]} (h x w) is not the image's {h}x{w}")
    if isinstance(counts, list):
        runs = counts
        if not all(isinstance(v, int) and not isinstance(v, bool) for v in runs):
            raise fail(f"{where}: RLE 'counts' must be integers")
    elif isinstance(counts, str):
        runs = compressed_counts(counts)
        if runs is None:
            raise fail(f"{where}: compressed RLE 'counts' is not decodable")
    else:
        raise fail(f"{where}: RLE 'counts' must be a list of run lengths or a compressed string, got "
                   f"{type(counts).__name__}")
    if any(v < 0 for v in runs) or sum(runs) != h * w:
        raise fail(f"{where}: RLE run lengths must be non-negative and add up to the image's {h * w} pixels, "
                   f"got {sum(runs)}")


def check_coco(data: Any, images_dir: Path, fail: Fail) -> tuple[dict[int, dict], dict[int, str], dict[int, list]]:
    """Check a parsed COCO instance file before use; returns (images by id, category names by id, each image's
    annotations in file order). ``fail(message)`` makes the exception (it names the file)."""
    if not isinstance(data, dict):
        raise fail(f"not a COCO instance file (a JSON {type(data).__name__}, not an object)")
    for key in ("images", "annotations", "categories"):
        if not isinstance(data.get(key), list):
            raise fail(f"not a COCO instance file (no {key!r} list)")
    if not data["images"]:
        raise fail("no images")
    if not data["annotations"]:
        raise fail("no annotations")
    images = _ids(data["images"], "image", fail)
    cats = _ids(data["categories"], "category", fail)
    names = {}
    for cid, c in cats.items():
        if not isinstance(c.get("name"), str) or not c["name"]:
            raise fail(f"category {cid}: 'name' must be a non-empty string, got {c.get('name')!r}")
        names[cid] = c["name"]
    for iid, im in images.items():
        where = f"image {iid}"
        _check_file_name(im.get("file_name"), images_dir, where, fail)
        h, w = im.get("height"), im.get("width")
        if not (_is_side(h) and _is_side(w)):
            raise fail(f"{where}: 'width' and 'height' must be positive integers, got {w!r} x {h!r}")
        if h * w > MAX_IMAGE_PIXELS:
            raise fail(f"{where}: {w}x{h} is more than {MAX_IMAGE_PIXELS} pixels")
        if "episode_id" in im and not isinstance(im["episode_id"], (str, int)):
            raise fail(f"{where}: 'episode_id' must be a string or an integer, got {im['episode_id']!r}")
    per_image: dict[int, list] = {iid: [] for iid in images}
    seen: set[int] = set()
    for i, ann in enumerate(data["annotations"]):
        if not isinstance(ann, dict):
            raise fail(f"annotation entry {i}: expected an object, got {type(ann).__name__}")
        aid = ann.get("id")
        if not _is_id(aid):
            raise fail(f"annotation entry {i}: 'id' must be a non-negative integer, got {aid!r}")
        where = f"annotation {aid}"
        if aid in seen:
            raise fail(f"{where}: the id appears twice (annotations must have unique ids)")
        seen.add(aid)
        if ann.get("image_id") not in images or not _is_id(ann.get("image_id")):
            raise fail(f"{where}: image_id {ann.get('image_id')!r} is no image of the file")
        if ann.get("category_id") not in names or not _is_id(ann.get("category_id")):
            raise fail(f"{where}: category_id {ann.get('category_id')!r} is no category of the file")
        im = images[ann["image_id"]]
        seg = ann.get("segmentation")
        if not seg:
            raise fail(f"{where}: has no segmentation")
        if isinstance(seg, list):
            _check_polygons(seg, im["height"], im["width"], where, fail)
        elif isinstance(seg, dict):
            _check_rle(seg, im["height"], im["width"], where, fail)
        else:
            raise fail(f"{where}: segmentation must be a list of polygons or an RLE object, got {type(seg).__name__}")
        per_image[ann["image_id"]].append(ann)
    for iid, anns in per_image.items():
        im = images[iid]
        if len(anns) * im["height"] * im["width"] > MAX_MASK_BYTES:
            raise fail(f"image {iid}: {len(anns)} masks of {im['width']}x{im['height']} are more than "
                       f"{MAX_MASK_BYTES >> 20} MiB decoded")
    return images, names, per_image


def decode_mask(seg: Any, h: int, w: int) -> np.ndarray:
    """One checked segmentation (``check_coco``) as an (h, w) bool mask, as ``COCO.annToMask`` decodes it."""
    from pycocotools import mask as mask_utils

    if isinstance(seg, list):
        rle = mask_utils.merge(mask_utils.frPyObjects([[float(v) for v in p] for p in seg], h, w))
    elif isinstance(seg["counts"], list):
        rle = mask_utils.frPyObjects({"size": [h, w], "counts": [int(v) for v in seg["counts"]]}, h, w)
    else:
        rle = {"size": [h, w], "counts": seg["counts"].encode("ascii")}
    return mask_utils.decode(rle).astype(bool)
