"""The segmenter protocol (stage one of TEA) and the entries of the per-frame segment cache (COCO RLE).

A segmenter turns one BGR uint8 image (h, w, 3) into plain data: a list of ``Segment`` (bool (h, w) mask, score,
optional label). Segmenters are Hydra config leaves (``conf/segmenter/*.yaml``); ``config_key()`` is a stable string
of every setting that changes the output, so a disk cache keyed by (frame content, config key) never serves masks
made with other settings.
"""

from __future__ import annotations

import json
from typing import Any, Protocol, runtime_checkable

import numpy as np

from tea.core import masks
from tea.core.params import cache_key
from tea.core.types import Segment


@runtime_checkable
class Segmenter(Protocol):
    name: str

    def segment(self, image: np.ndarray) -> list[Segment]:
        """BGR uint8 (h, w, 3) -> instance masks, each bool (h, w)."""
        ...

    def config_key(self) -> str:
        """A stable string of the settings that change the output (for caching)."""
        ...


class SegmenterBase:
    """Shared plumbing: input checking, the default batch loop and the config key format.

    Subclasses set ``name`` and ``version`` (bump ``version`` when the algorithm's output changes, so cached masks
    from the old code are not reused) and implement ``_segment``. The config key holds ``_key_params()``: by default
    the constructor's keyed settings (``tea.core.params.cache_key``: every one not ``NEUTRAL`` or ``UNKEYED``).
    """

    name: str = "base"
    version: int = 1

    def segment(self, image: np.ndarray) -> list[Segment]:
        return self._segment(check_image(image))

    def config_key(self) -> str:
        return make_config_key(self.name, self.version, self._key_params())

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.config_key()})"

    # -- to implement
    def _segment(self, image: np.ndarray) -> list[Segment]:
        raise NotImplementedError

    def _key_params(self) -> dict[str, Any]:
        return cache_key(self)


def make_config_key(name: str, version: int, params: dict[str, Any]) -> str:
    """``name/v<version>:<canonical JSON of params>`` (sorted keys, floats as repr), stable across runs."""
    return f"{name}/v{version}:" + json.dumps(params, sort_keys=True, separators=(",", ":"), default=str)


def check_image(image: np.ndarray) -> np.ndarray:
    if not isinstance(image, np.ndarray) or image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"expected a BGR image (h, w, 3), got {getattr(image, 'shape', type(image))}")
    if image.dtype != np.uint8:
        raise ValueError(f"expected a uint8 image, got {image.dtype}")
    if image.shape[0] == 0 or image.shape[1] == 0:
        raise ValueError(f"empty image {image.shape}")
    return image


def sort_segments(segs: list[Segment]) -> list[Segment]:
    """Area descending, then score descending (stable): numbering is reproducible and large regions come first."""
    return sorted(segs, key=lambda s: (-s.area, -s.score))


# --------------------------------------------------------------------------- cache entries

ENTRY_FORMAT = "coco_rle/1"


def segments_to_entry(segs: list[Segment]) -> dict[str, Any]:
    """Segments -> a segment-cache entry (JSON): ``{"format": "coco_rle/1", "masks": [{"segmentation": <COCO RLE,
    counts as text>, "score": s, "label": l}, ...]}``, as SAM's mask generator lists masks. One size for all."""
    shapes = {s.shape for s in segs}
    if len(shapes) > 1:
        raise ValueError(f"all masks must share one shape; got {sorted(shapes)}")
    return {"format": ENTRY_FORMAT,
            "masks": [{"segmentation": masks.to_json(s.rle), "score": s.score, "label": s.label} for s in segs]}


def segments_from_entry(entry: Any) -> list[Segment]:
    """Inverse of ``segments_to_entry``: segments holding their RLE (pixels decoded only when used). A malformed or
    foreign entry raises ``ValueError`` (the caller recomputes)."""
    if not isinstance(entry, dict) or entry.get("format") != ENTRY_FORMAT or not isinstance(entry.get("masks"), list):
        raise ValueError("not a segment-cache entry")
    try:
        rles = [masks.from_json(m["segmentation"]) for m in entry["masks"]]
        if len({masks.size(r) for r in rles}) > 1:
            raise ValueError("segment-cache entry: masks of different sizes")
        return [Segment(rle=r, score=float(m["score"]), label=m["label"], area=a)
                for r, m, a in zip(rles, entry["masks"], masks.areas(rles))]  # areas counted in one call
    except (KeyError, TypeError) as e:
        raise ValueError(f"segment-cache entry: bad mask record ({e!r})") from None
