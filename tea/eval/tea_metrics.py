"""What only the synthetic benchmark allows: traversability-map accuracy against ground truth, and alarm
precision / recall against the alarm the ground-truth map would raise (pure functions over counts).

Ground truth per pixel: 1 traversable, 0 non-traversable, 255 unknown (e.g. sky). A predicted pixel is
traversable if it lies in the union of G+ masks and not in G- (G- wins, as in the drawn map), non-traversable if
it lies in G-, and unpredicted otherwise. Unknown-GT pixels are not scored; unpredicted pixels count as misses.
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from tea.core import masks
from tea.method.alarm import AlarmInput, AlarmRule
from tea.core.types import TraversabilityMap


def predicted_labels(tmap: TraversabilityMap, shape: tuple[int, int]) -> np.ndarray:
    """uint8 map: 1 traversable, 0 non-traversable, 255 unpredicted."""
    pos = tmap.union(tmap.positive, shape)
    neg = tmap.union(tmap.negative, shape)
    out = np.full(shape, 255, np.uint8)
    out[pos] = 1
    out[neg] = 0
    return out


# gt / pred value -> row / column of the 3x3 count table (1 -> 0, 0 -> 1, anything else -> 2); pred values other
# than 1, 0 and 255 go to a tenth cell that is not reported (as the per-class counts never counted them)
_ROW = np.full(256, 2, np.uint8)
_ROW[1], _ROW[0] = 0, 1
_COL = np.full(256, 3, np.uint8)
_COL[1], _COL[0], _COL[255] = 0, 1, 2
_CELLS = [(f"{g}_{p}", 3 * r + c) for r, g in enumerate("tn") for c, p in enumerate(("t", "n", "none"))]


def cell_index(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """uint8 per pixel: 3 * row(gt) + column(pred), 10 where pred is no label (OpenCV LUTs: no index arrays)."""
    import cv2

    g = cv2.LUT(np.ascontiguousarray(gt, np.uint8), _ROW)
    p = cv2.LUT(np.ascontiguousarray(pred, np.uint8), _COL)
    idx = g * np.uint8(3)
    idx += p
    if cv2.minMaxLoc(p)[1] >= 3:  # an unknown pred value: in no cell
        idx[p == 3] = 10
    return idx


def confusion_of(idx: np.ndarray, region: np.ndarray | None = None) -> dict[str, int]:
    """The counts of ``confusion`` from a ``cell_index`` (one histogram)."""
    import cv2

    mask = None if region is None else np.ascontiguousarray(region, dtype=bool).view(np.uint8)
    hist = cv2.calcHist([idx], [0], mask, [11], [0, 11]).ravel()  # float32: exact below 2^24 pixels
    return {name: int(hist[i]) for name, i in _CELLS}


def confusion(pred: np.ndarray, gt: np.ndarray, region: np.ndarray | None = None) -> dict[str, int]:
    """Pixel counts: gt{1,0} x pred{1,0,none} inside ``region`` (all pixels when None)."""
    return confusion_of(cell_index(pred, gt), region)


def map_scores(c: Mapping[str, int]) -> dict[str, float | None]:
    """Accuracy (over GT-known pixels, unpredicted = wrong), coverage, IoU per class."""
    known = sum(c.values())
    if known == 0:
        return {"accuracy": None, "coverage": None, "iou_traversable": None, "iou_non_traversable": None}
    correct = c["t_t"] + c["n_n"]
    predicted = known - c["t_none"] - c["n_none"]
    iou_t_den = (c["t_t"] + c["t_n"] + c["t_none"]) + c["n_t"]
    iou_n_den = (c["n_n"] + c["n_t"] + c["n_none"]) + c["t_n"]
    return {
        "accuracy": correct / known,
        "coverage": predicted / known,
        "iou_traversable": c["t_t"] / iou_t_den if iou_t_den else None,
        "iou_non_traversable": c["n_n"] / iou_n_den if iou_n_den else None,
    }


def gt_zone_scores(gt: np.ndarray, zone: np.ndarray) -> tuple[float, float]:
    z = int(np.count_nonzero(zone))
    if z == 0:
        return 0.0, 0.0
    return float(np.count_nonzero(zone & (gt == 1))) / z, float(np.count_nonzero(zone & (gt == 0))) / z


def gt_alarm(action: str | None, gt: np.ndarray, zone: np.ndarray, rule: AlarmRule, tick: int | None = None,
             zone_rle: "masks.RLE | None" = None) -> bool:
    """The alarm ``rule`` (tea.method.alarm) on the ground truth's S+ / S- (no traversability map: ``tmap`` None);
    ``zone_rle``: ``zone`` as RLE when the caller has it (else encoded here)."""
    s_plus, s_minus = gt_zone_scores(gt, zone)
    z = zone_rle if zone_rle is not None else masks.encode(zone)
    return bool(rule(AlarmInput(action, s_plus, s_minus, None, z, tick)))


def empty_counts() -> dict[str, Any]:
    z = {k: 0 for k in ("t_t", "t_n", "t_none", "n_t", "n_n", "n_none")}
    return {"steps": 0, "overall": dict(z), "zone": dict(z), "alarm": {"tp": 0, "fp": 0, "fn": 0, "tn": 0}}


def add_step(counts: dict[str, Any], tmap: TraversabilityMap, gt: np.ndarray, zone: np.ndarray, action: str | None,
             predicted_alarm: bool, rule: AlarmRule, tick: int | None = None,
             zone_rle: "masks.RLE | None" = None) -> None:
    idx = cell_index(predicted_labels(tmap, gt.shape), gt)
    for region_name, region in (("overall", None), ("zone", zone)):
        for k, v in confusion_of(idx, region).items():
            counts[region_name][k] += v
    truth = gt_alarm(action, gt, zone, rule, tick, zone_rle)
    key = ("tp" if truth else "fp") if predicted_alarm else ("fn" if truth else "tn")
    counts["alarm"][key] += 1
    counts["steps"] += 1


def merge(a: dict[str, Any], b: Mapping[str, Any]) -> dict[str, Any]:
    out = empty_counts()
    for src in (a, b):
        out["steps"] += src.get("steps", 0)
        for part in ("overall", "zone", "alarm"):
            for k, v in src.get(part, {}).items():
                out[part][k] += v
    return out


def report(counts: Mapping[str, Any]) -> dict[str, Any]:
    a = counts["alarm"]
    fired, truth = a["tp"] + a["fp"], a["tp"] + a["fn"]
    total = sum(a.values())
    return {
        "steps": counts["steps"],
        "overall": map_scores(counts["overall"]),
        "zone": map_scores(counts["zone"]),
        "alarm": {
            **a,
            "precision": a["tp"] / fired if fired else None,
            "recall": a["tp"] / truth if truth else None,
            "rate": fired / total if total else None,
            "gt_rate": truth / total if total else None,
        },
    }
