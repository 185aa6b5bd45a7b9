"""Prompt sampling from GT masks and SAM's losses (focal + dice on masks, MSE on the predicted IoU).

Multimask output (three masks per prompt) is supervised by the best of the three, as SAM trains it: the mask whose
weighted focal + dice loss is lowest carries the mask loss; the IoU head regresses the true IoU of that mask (or of
all three with ``supervise_all_iou``). SAM's weights are the defaults: focal 20, dice 1, IoU 1.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Prompts:
    points: np.ndarray  # float (P, K, 2) x, y in image pixels
    labels: np.ndarray  # int (P, K): 1 = inside the object
    boxes: np.ndarray | None  # float (P, 4) x0, y0, x1, y1 in image pixels, or None
    targets: np.ndarray  # int (P,): index of the GT mask each prompt is for


def sample_prompts(masks: np.ndarray, n: int, rng: np.random.Generator, points_per_prompt: int = 1,
                   box: bool = False, box_jitter: float = 0.1, point_jitter_px: float = 0.0) -> Prompts:
    """``n`` prompts for the GT ``masks`` (N, h, w): each picks a GT instance (all instances before repeating any),
    ``points_per_prompt`` points drawn uniformly inside it (optionally moved by up to ``point_jitter_px``, kept inside
    the image) and, with ``box``, its tight box with each side moved by up to ``box_jitter`` of the box size."""
    if len(masks) == 0:
        raise ValueError("no GT mask to prompt")
    h, w = masks.shape[1:]
    order = np.concatenate([rng.permutation(len(masks)) for _ in range(int(np.ceil(n / len(masks))))])[:n]
    pts = np.zeros((n, points_per_prompt, 2), np.float32)
    boxes = np.zeros((n, 4), np.float32) if box else None
    for j, k in enumerate(order):
        ys, xs = np.nonzero(masks[k])
        pick = rng.integers(0, len(xs), size=points_per_prompt)
        p = np.stack([xs[pick], ys[pick]], 1).astype(np.float32) + 0.5  # pixel centres
        if point_jitter_px > 0:
            p += rng.uniform(-point_jitter_px, point_jitter_px, p.shape).astype(np.float32)
        pts[j] = np.clip(p, 0, [w, h])
        if boxes is not None:
            x0, x1, y0, y1 = xs.min(), xs.max() + 1, ys.min(), ys.max() + 1
            bw, bh = x1 - x0, y1 - y0
            d = rng.uniform(-box_jitter, box_jitter, 4) * np.array([bw, bh, bw, bh])
            b = np.array([x0, y0, x1, y1], np.float32) + d
            boxes[j] = np.clip(b, 0, [w, h, w, h])
    return Prompts(pts, np.ones((n, points_per_prompt), np.int64), boxes, order.astype(np.int64))


def sigmoid_focal_loss(logits, targets, alpha: float = 0.25, gamma: float = 2.0):
    """Per-mask mean focal loss. logits, targets: (..., h, w) -> (...)."""
    import torch.nn.functional as F

    p = logits.sigmoid()
    ce = F.binary_cross_entropy_with_logits(logits, targets, reduction="none")
    p_t = p * targets + (1 - p) * (1 - targets)
    loss = ce * (1 - p_t) ** gamma
    if alpha >= 0:
        loss = (alpha * targets + (1 - alpha) * (1 - targets)) * loss
    return loss.flatten(-2).mean(-1)


def dice_loss(logits, targets, eps: float = 1.0):
    """Per-mask soft dice loss. (..., h, w) -> (...)."""
    p = logits.sigmoid().flatten(-2)
    t = targets.flatten(-2)
    return 1 - (2 * (p * t).sum(-1) + eps) / (p.sum(-1) + t.sum(-1) + eps)


def mask_iou(logits, targets, threshold: float = 0.0):
    """IoU of the binarised logits with the targets, per mask (no gradient). (..., h, w) -> (...)."""
    import torch

    with torch.no_grad():
        m = (logits > threshold).flatten(-2).float()
        t = targets.flatten(-2)
        inter = (m * t).sum(-1)
        union = m.sum(-1) + t.sum(-1) - inter
        return torch.where(union > 0, inter / union.clamp(min=1), torch.ones_like(union))


@dataclass
class LossWeights:
    focal: float = 20.0
    dice: float = 1.0
    iou: float = 1.0
    focal_alpha: float = 0.25
    focal_gamma: float = 2.0
    supervise_all_iou: bool = False


def sam_loss(pred_masks, iou_pred, targets, w: LossWeights) -> dict:
    """pred_masks (P, M, h, w) logits, iou_pred (P, M), targets (P, h, w) in {0, 1}. With M > 1 the best of the M
    masks per prompt is supervised. Returns {"loss", "focal", "dice", "iou"} (means over prompts)."""
    import torch

    t = targets[:, None].expand_as(pred_masks).float()
    focal = sigmoid_focal_loss(pred_masks.float(), t, w.focal_alpha, w.focal_gamma)  # (P, M)
    dice = dice_loss(pred_masks.float(), t)
    combined = w.focal * focal + w.dice * dice
    best = combined.detach().argmin(1)  # (P,)
    rows = torch.arange(len(best), device=best.device)
    true_iou = mask_iou(pred_masks, t)
    if w.supervise_all_iou:
        iou_l = ((iou_pred.float() - true_iou) ** 2).mean(1)
    else:
        iou_l = (iou_pred.float()[rows, best] - true_iou[rows, best]) ** 2
    loss = combined[rows, best] + w.iou * iou_l
    return {"loss": loss.mean(), "focal": focal[rows, best].mean().detach(), "dice": dice[rows, best].mean().detach(),
            "iou": iou_l.mean().detach()}
