"""Segmenter quality against GT instances (pure numpy), as the fine-tuning evaluation reports it (docs/finetuning.md).

Per frame, GT instances of at least ``tau_a`` of the image (TEA's area filter) are scored: ``miou`` (mean best IoU of
any predicted mask, pooled over all GT instances), ``recall`` (share with some mask at IoU >= ``iou_thresh``) and
``zone_accuracy`` (upper bound of what TEA can see): kept masks take their majority GT traversability label (ties:
non-traversable), the map is drawn as TEA draws it (G- wins, uncovered pixels count as wrong) and scored inside the
alarming zone (``tea.eval.tea_metrics``); ``overall_accuracy`` is the same over the whole frame.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from tea.core.geometry import zone_mask
from tea.eval.tea_metrics import confusion, map_scores

TRAVERSABLE, BLOCKED, UNKNOWN = 1, 0, 255


def iou_matrix(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """(P, G) IoU between bool masks pred (P, h, w) and gt (G, h, w); 0 where both are empty."""
    if len(pred) == 0 or len(gt) == 0:
        return np.zeros((len(pred), len(gt)), np.float64)
    pred = np.asarray(pred, bool).reshape(len(pred), -1)
    gt = np.asarray(gt, bool).reshape(len(gt), -1)
    inter = pred.astype(np.float32) @ gt.T.astype(np.float32)
    union = pred.sum(1)[:, None] + gt.sum(1)[None, :] - inter
    return np.where(union > 0, inter / np.maximum(union, 1), 0.0).astype(np.float64)


def match_scores(pred: np.ndarray, gt: np.ndarray, tau_a: float = 0.02, iou_thresh: float = 0.5) -> dict[str, float]:
    """Sum of best IoUs, number of scored GT instances, number found, for one frame."""
    h, w = gt.shape[1:] if len(gt) else (pred.shape[1:] if len(pred) else (0, 0))
    big = [i for i in range(len(gt)) if gt[i].sum() >= tau_a * h * w]
    if not big:
        return {"iou_sum": 0.0, "n_gt": 0, "found": 0}
    best = iou_matrix(pred, gt[big]).max(0) if len(pred) else np.zeros(len(big))
    return {"iou_sum": float(best.sum()), "n_gt": len(big), "found": int((best >= iou_thresh).sum())}


def majority_labels(pred: np.ndarray, gt_trav: np.ndarray) -> list[int | None]:
    """Per mask: the majority of its GT-known pixels (1 traversable / 0 not; ties 0); None if it has none."""
    out: list[int | None] = []
    for m in pred:
        t = int(np.count_nonzero(m & (gt_trav == TRAVERSABLE)))
        b = int(np.count_nonzero(m & (gt_trav == BLOCKED)))
        out.append(None if t + b == 0 else (TRAVERSABLE if t > b else BLOCKED))
    return out


def upper_bound_map(pred: np.ndarray, gt_trav: np.ndarray, tau_a: float = 0.02) -> np.ndarray:
    """uint8 map (1 / 0 / 255 unpredicted) when every kept mask takes its majority GT label (G- drawn last)."""
    h, w = gt_trav.shape
    keep = [m for m in pred if m.sum() >= tau_a * h * w]
    labels = majority_labels(np.asarray(keep, bool).reshape(len(keep), h, w), gt_trav) if keep else []
    out = np.full((h, w), UNKNOWN, np.uint8)
    for drawn in (TRAVERSABLE, BLOCKED):  # G- last: it wins where masks overlap
        for m, lab in zip(keep, labels):
            if lab == drawn:
                out[m] = drawn
    return out


@dataclass
class SegEval:
    """Counts pooled over frames; ``report()`` turns them into the metrics dict."""

    tau_a: float = 0.02
    iou_thresh: float = 0.5
    frames: int = 0
    masks: int = 0
    iou_sum: float = 0.0
    n_gt: int = 0
    found: int = 0
    seconds: float = 0.0
    zone: dict[str, int] = field(default_factory=dict)
    overall: dict[str, int] = field(default_factory=dict)

    def add(self, pred: np.ndarray, gt: np.ndarray, gt_trav: np.ndarray | None = None,
            zone: np.ndarray | None = None, seconds: float = 0.0) -> None:
        s = match_scores(pred, gt, self.tau_a, self.iou_thresh)
        self.frames += 1
        self.masks += len(pred)
        self.iou_sum += s["iou_sum"]
        self.n_gt += s["n_gt"]
        self.found += s["found"]
        self.seconds += float(seconds)
        if gt_trav is not None:
            ub = upper_bound_map(pred, gt_trav, self.tau_a)
            for name, region in (("overall", None), ("zone", zone)):
                acc = getattr(self, name)
                for k, v in confusion(ub, gt_trav, region).items():
                    acc[k] = acc.get(k, 0) + v

    def report(self) -> dict[str, Any]:
        return {
            "miou": self.iou_sum / self.n_gt if self.n_gt else None,
            "recall": self.found / self.n_gt if self.n_gt else None,
            "zone_accuracy": map_scores(self.zone)["accuracy"] if self.zone else None,
            "overall_accuracy": map_scores(self.overall)["accuracy"] if self.overall else None,
            "gt_instances": self.n_gt,
            "frames": self.frames,
            "masks_per_frame": self.masks / self.frames if self.frames else None,
            "seconds_per_frame": self.seconds / self.frames if self.frames else None,
        }


def evaluate_segmenter(segmenter: Any, samples: list, tau_a: float = 0.02, iou_thresh: float = 0.5,
                       zone_params: dict[str, float] | None = None, keep_masks: int = 0) -> tuple[dict[str, Any], list]:
    """Run ``segmenter.segment`` (the automatic generator TEA really uses) on every sample and score it.
    Returns (report, the first ``keep_masks`` (sample, predicted masks) pairs, for example images)."""
    ev = SegEval(tau_a=tau_a, iou_thresh=iou_thresh)
    kept = []
    zp = dict(zone_params or {})
    for s in samples:
        t0 = time.perf_counter()
        segs = segmenter.segment(s.image)
        dt = time.perf_counter() - t0
        h, w = s.shape
        pred = np.stack([g.mask for g in segs]) if segs else np.zeros((0, h, w), bool)
        ev.add(pred, s.masks, s.traversability, zone_mask(h, w, **zp) if s.traversability is not None else None, dt)
        if len(kept) < keep_masks:
            kept.append((s, pred))
    return ev.report(), kept
