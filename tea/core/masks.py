"""Masks as COCO run-length encoding (pycocotools.mask), the field's standard and what SAM's mask generator emits
as ``coco_rle``: ``{"size": [h, w], "counts": bytes}``, runs column-major. Areas, unions and intersections are
computed on the runs; pixels are decoded only where something draws or compares them.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from pycocotools import mask as coco_mask

RLE = dict[str, Any]  # {"size": [h, w], "counts": bytes (or str, as JSON holds it)}


def encode(mask: np.ndarray) -> RLE:
    """A 2-D bool (or 0/1) mask -> its RLE (counts as bytes)."""
    m = np.asarray(mask)
    if m.ndim != 2:
        raise ValueError(f"a mask must be 2-D, got shape {m.shape}")
    return coco_mask.encode(np.asfortranarray(m, dtype=np.uint8))


def decode(rle: RLE) -> np.ndarray:
    """RLE -> (h, w) bool, C-contiguous and writable (what OpenCV and numpy indexing expect)."""
    return np.ascontiguousarray(coco_mask.decode(rle)).view(bool)


def area(rle: RLE) -> int:
    return int(coco_mask.area(rle))


def areas(rles: list[RLE]) -> list[int]:
    """The areas of a list of RLEs in one call."""
    return [int(a) for a in coco_mask.area(rles)] if rles else []


def size(rle: RLE) -> tuple[int, int]:
    h, w = rle["size"]
    return int(h), int(w)


def union(rles: list[RLE], shape: tuple[int, int]) -> RLE:
    """The union of ``rles`` (all of ``shape``; pycocotools would silently give an empty mask for mixed sizes)."""
    shape = (int(shape[0]), int(shape[1]))
    for r in rles:
        if size(r) != shape:
            raise ValueError(f"mask of size {size(r)} in a union of {shape} masks")
    if not rles:
        return encode(np.zeros(shape, np.uint8))
    return coco_mask.merge(rles, intersect=False) if len(rles) > 1 else rles[0]


def intersection_area(a: RLE, b: RLE) -> int:
    """|a ∩ b| in pixels."""
    if size(a) != size(b):
        raise ValueError(f"masks of sizes {size(a)} and {size(b)} do not intersect")
    return area(coco_mask.merge([a, b], intersect=True))


def to_json(rle: RLE) -> dict[str, Any]:
    """The RLE with its counts as ASCII text (COCO's JSON form)."""
    c = rle["counts"]
    return {"size": list(size(rle)), "counts": c.decode("ascii") if isinstance(c, (bytes, bytearray)) else c}


def from_json(obj: Any) -> RLE:
    """COCO's JSON form -> RLE (counts as bytes); a malformed object raises ``ValueError``."""
    try:
        h, w = obj["size"]
        counts = obj["counts"]
        if not isinstance(counts, str) or int(h) < 0 or int(w) < 0:
            raise ValueError
        return {"size": [int(h), int(w)], "counts": counts.encode("ascii")}
    except (KeyError, TypeError, ValueError, UnicodeEncodeError):
        raise ValueError(f"not a COCO RLE: {str(obj)[:80]}") from None
