"""Stage one's filter (paper section "TEA Module"): which of the segmenter's masks become numbered segments.

The paper: masks with area < tau_a * h * w are dropped. Where it is silent (the order of the kept masks, which fixes
their numbers, and near-duplicates), the released code's choices are the defaults (docs/fidelity.md): largest first,
then a mask whose IoU with an already kept one exceeds ``iou`` is dropped.
"""

from __future__ import annotations

from tea.core import masks
from tea.core.geometry import keep_by_area
from tea.core.types import Segment

FILTER_ORDERS = ("area", "segmenter")


def iou(a: Segment, b: Segment) -> float:
    """|a ∩ b| / |a ∪ b| of two masks (0 for two empty masks), on their RLEs."""
    inter = masks.intersection_area(a.rle, b.rle)
    union = a.area + b.area - inter
    return inter / union if union else 0.0


def dedupe(segments: list[Segment], threshold: float) -> list[Segment]:
    """Keep each mask unless its IoU with an earlier kept one is > ``threshold`` (earlier masks win)."""
    kept: list[Segment] = []
    for s in segments:
        # IoU <= min(|s|, |k|) / max(|s|, |k|) (and float division is monotone), so a pair whose areas differ by
        # more than the threshold allows needs no RLE intersection: the same masks are kept, most pairs skipped
        if all(iou(s, k) <= threshold for k in kept
               if max(s.area, k.area) == 0 or min(s.area, k.area) / max(s.area, k.area) > threshold):
            kept.append(s)
    return kept


def filter_segments(segments: list[Segment], h: int, w: int, tau_a: float = 0.02, strict: bool = False,
                    order: str = "area", iou_threshold: float | None = 0.9) -> list[Segment]:
    """The kept segments, in the order they are numbered 1..m'.

    ``h`` x ``w``: the area the threshold is a share of. ``strict``: keep area > tau_a*h*w (released) instead of
    >= (the paper drops areas less than it). ``order``: ``area`` (largest first, ties in the segmenter's order) or
    ``segmenter``. ``iou_threshold``: drop near-duplicates after ordering; ``None``: keep them.
    """
    kept = [segments[i] for i in keep_by_area([s.area for s in segments], h, w, tau_a, strict)]
    if order == "area":
        kept = sorted(kept, key=lambda s: -s.area)  # stable: equal areas keep the segmenter's order
    if iou_threshold is not None:
        kept = dedupe(kept, float(iou_threshold))
    return kept
