"""SAM 2.1 through transformers (``Sam2Model`` / ``Sam2Processor``) with our own automatic mask generator.

We do not import the ``sam2`` package: its ``build_sam2`` goes through Hydra's global state, which collides with our
own Hydra app. The generator follows SAM's automatic mask generation on top of the model's prompt-point API:

1. (optionally) split the image into overlapping crops, layer by layer (``crop_n_layers``; 0 = the whole image);
2. per crop, compute the image embedding once, then prompt a regular ``points_per_side`` grid, one point per prompt,
   ``points_per_batch`` prompts per decoder call, 3 masks per point (multimask output);
3. drop masks whose predicted IoU < ``pred_iou_thresh``; upsample the kept logits to the crop size; drop masks whose
   stability score (IoU of the mask thresholded at ``mask_threshold +/- stability_score_offset``) is
   < ``stability_score_thresh``; binarise at ``mask_threshold``; in partial crops drop masks touching an inner edge;
4. box NMS per crop (``box_nms_thresh``, ranked by predicted IoU), then across crops (``crop_nms_thresh``, preferring
   masks from smaller crops);
5. (optionally) remove islands and fill holes smaller than ``min_mask_region_area`` and NMS again.

Masks come back sorted by area, descending (ties: higher predicted IoU first); ``Segment.score`` is the predicted IoU.

Weights are looked up, in order, at: ``model`` itself when it is a directory; ``<checkpoints_dir>/<last path
component of model>`` (e.g. ``checkpoints/sam2.1-hiera-large``); the Hugging Face cache. Missing weights raise
``Sam2WeightsNotFound`` naming every path tried; nothing is downloaded unless ``allow_download=True``.
"""

from __future__ import annotations

import math
import os
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import annotated_types as at
import numpy as np

from tea.core.batching import EPISODES, BatchScheduler
from tea.core.errors import require_extra
from tea.core.params import NEUTRAL, NONNEG, ONE_UP, TORCH_DTYPES, UNIT, UNKEYED, cache_key
from tea.core.types import Segment
from tea.segment.base import SegmenterBase, sort_segments

DEFAULT_MODEL = "facebook/sam2.1-hiera-large"
# the weight files of a model folder (transformers format); checkpoints/<name> is where we look first
_WEIGHT_FILES = ("model.safetensors", "model.safetensors.index.json", "pytorch_model.bin",
                 "pytorch_model.bin.index.json")


class Sam2WeightsNotFound(FileNotFoundError):
    """No SAM2 weights at any of the expected places."""


# --------------------------------------------------------------------------- loading (reused by fine-tuning)


def checkpoint_name(model: str) -> str:
    """The folder name under checkpoints/ for a model id: its last path component."""
    return model.rstrip("/\\").replace("\\", "/").rsplit("/", 1)[-1]


def _has_weights(d: Path) -> bool:
    return (d / "config.json").is_file() and any((d / f).is_file() for f in _WEIGHT_FILES)


def resolve_sam2_weights(model: str = DEFAULT_MODEL, checkpoints_dir: str | os.PathLike | None = "checkpoints") -> Path:
    """The local folder holding ``model``'s weights (config.json + model.safetensors), or ``Sam2WeightsNotFound``."""
    model = str(model)
    tried: list[str] = []
    p = Path(model).expanduser()
    if p.is_dir():
        if _has_weights(p):
            return p
        tried.append(f"{p.resolve()} (incomplete: needs config.json and model.safetensors)")
    if checkpoints_dir is not None and str(checkpoints_dir) != "":
        d = Path(checkpoints_dir).expanduser() / checkpoint_name(model)
        if _has_weights(d):
            return d
        why = "incomplete: needs config.json and model.safetensors" if d.is_dir() else "missing"
        tried.append(f"{d.resolve()} ({why})")
    if "/" in model and not p.is_absolute():
        snap = _hf_cache_snapshot(model)
        if snap is not None:
            return snap
        from huggingface_hub import constants

        tried.append(f"Hugging Face cache for {model!r} ({constants.HF_HUB_CACHE})")
    dest = Path(checkpoints_dir or "checkpoints") / checkpoint_name(model)
    raise Sam2WeightsNotFound(
        f"SAM2 weights for {model!r} not found. Looked at:\n  - " + "\n  - ".join(tried)
        + "\nPut the transformers-format files (config.json, model.safetensors, processor_config.json / "
        f"preprocessor_config.json) in {dest}, e.g. with `hf download {model} --local-dir {dest}`, "
        "or set allow_download=true."
    )


def _hf_cache_snapshot(model: str) -> Path | None:
    """The cached snapshot folder of a hub repo when its config and weights are cached (no network)."""
    from huggingface_hub import try_to_load_from_cache

    cfg = try_to_load_from_cache(model, "config.json")
    if not isinstance(cfg, str):
        return None
    snap = Path(cfg).parent
    return snap if _has_weights(snap) else None


def local_weights_fingerprint(model: str) -> str | None:
    """Size and mtime of the weight files when ``model`` is a local folder (None for hub ids): part of the segment
    cache key, so masks cached for an earlier checkpoint written to the same folder are not served for a new one."""
    p = Path(str(model)).expanduser()
    if not p.is_dir():
        return None
    parts = [f"{f}:{(p / f).stat().st_size}:{(p / f).stat().st_mtime_ns}" for f in _WEIGHT_FILES if (p / f).is_file()]
    return ";".join(parts) or None


def resolve_device(device: str = "auto") -> str:
    import torch

    if device in (None, "", "auto"):
        return "cuda" if torch.cuda.is_available() else "cpu"
    return str(device)


def resolve_dtype(dtype: str = "auto", device: str = "cpu") -> str:
    """``auto``: bfloat16 on CUDA (what SAM2 runs in upstream), float32 elsewhere. Returns a torch dtype name."""
    aliases = {"fp32": "float32", "float": "float32", "bf16": "bfloat16", "fp16": "float16", "half": "float16"}
    if dtype in (None, "", "auto"):
        return "bfloat16" if str(device).startswith("cuda") else "float32"
    d = aliases.get(str(dtype), str(dtype)).replace("torch.", "")
    if d not in ("float32", "bfloat16", "float16"):
        raise ValueError(f"dtype must be auto, float32, bfloat16 or float16, got {dtype!r}")
    return d


@dataclass
class LoadedSam2:
    model: Any  # transformers Sam2Model, in eval mode on ``device``
    processor: Any  # transformers Sam2Processor
    path: Path  # the folder the weights came from
    device: str
    dtype: str


def load_sam2(
    model: str = DEFAULT_MODEL,
    checkpoints_dir: str | os.PathLike | None = "checkpoints",
    device: str = "auto",
    dtype: str = "auto",
    allow_download: bool = False,
) -> LoadedSam2:
    """Resolve and load a SAM2 model and its processor. Kept separate from the segmenter so fine-tuning reuses it
    (call ``.model.train()`` afterwards). Strict: the processor config must sit beside the weights."""
    import torch
    from transformers import Sam2Model, Sam2Processor

    dev = resolve_device(device)
    dt = resolve_dtype(dtype, dev)
    try:
        src: str | Path = resolve_sam2_weights(model, checkpoints_dir)
        local_only = True
    except Sam2WeightsNotFound:
        if not allow_download:
            raise
        src, local_only = model, False  # explicit opt-in: fetch from the hub into the HF cache
    try:
        processor = Sam2Processor.from_pretrained(str(src), local_files_only=local_only)
    except (OSError, ValueError) as e:
        raise Sam2WeightsNotFound(
            f"SAM2 processor config (processor_config.json or preprocessor_config.json) not loadable from {src}: {e}"
        ) from e
    net = Sam2Model.from_pretrained(str(src), dtype=getattr(torch, dt), local_files_only=local_only)
    net.to(dev).eval()
    path = Path(src) if local_only else (_hf_cache_snapshot(model) or Path(model))
    return LoadedSam2(model=net, processor=processor, path=path, device=dev, dtype=dt)


# --------------------------------------------------------------------------- the segmenter


class Sam2Segmenter(SegmenterBase):
    """SAM 2.1 automatic mask generation (see the module docstring). Loads lazily on first use or ``load()``.

    Settings: conf/segmenter/sam2.yaml and the module docstring (0 disables a threshold). ``crop_n_layers``: extra
    crop layers (layer k has 4**k crops); ``crop_overlap_ratio``: of the short image side (layer 1; halves per
    layer); the grid side shrinks by ``crop_n_points_downscale_factor`` per layer; ``max_masks``: at most this many
    after sorting. ``encoder_batch_size``: a ``tea.core.batching.BatchScheduler`` batches the image-encoder calls of
    concurrently segmenting episodes up to this many crops (1: each encoded alone).

    Episodes in threads share one segmenter: the encoder goes through the batching scheduler, the prompt decoder
    runs one image at a time under a device lock, and preprocessing runs in each caller's thread.
    """

    name = "sam2"
    version = 1

    def __init__(
        self,
        model: str = DEFAULT_MODEL,
        checkpoints_dir: Annotated[str | os.PathLike, UNKEYED] | None = "checkpoints",
        device: Annotated[str, NEUTRAL] = "auto",  # placement of the same computation
        dtype: Literal[TORCH_DTYPES] = "auto",
        allow_download: Annotated[bool, UNKEYED] = False,
        points_per_side: Annotated[int, ONE_UP] = 32,
        points_per_batch: Annotated[int, ONE_UP, NEUTRAL] = 64,  # batching of the same computation
        pred_iou_thresh: Annotated[float, UNIT] = 0.8,
        stability_score_thresh: Annotated[float, UNIT] = 0.95,
        stability_score_offset: float = 1.0,
        mask_threshold: float = 0.0,
        box_nms_thresh: Annotated[float, UNIT] = 0.7,
        crop_n_layers: Annotated[int, NONNEG] = 0,
        crop_nms_thresh: Annotated[float, UNIT] = 0.7,
        crop_overlap_ratio: Annotated[float, at.Ge(0), at.Lt(1)] = 512 / 1500,
        crop_n_points_downscale_factor: Annotated[int, ONE_UP] = 1,
        min_mask_region_area: Annotated[int, NONNEG] = 0,
        multimask_output: bool = True,
        max_masks: Annotated[int, ONE_UP] | None = None,
        encoder_batch_size: Annotated[int, ONE_UP, UNKEYED] = 8,
        encoder_max_wait_ms: Annotated[float, NONNEG, UNKEYED] = 5.0,
    ) -> None:
        require_extra("segmenter=sam2", "hf", "torch", "transformers", "huggingface_hub")
        self.model = str(model)
        self.checkpoints_dir = None if checkpoints_dir is None else str(checkpoints_dir)
        self.device = str(device)
        self.dtype = str(dtype)
        self.allow_download = bool(allow_download)
        self.points_per_side = int(points_per_side)
        self.points_per_batch = int(points_per_batch)
        self.pred_iou_thresh = float(pred_iou_thresh)
        self.stability_score_thresh = float(stability_score_thresh)
        self.stability_score_offset = float(stability_score_offset)
        self.mask_threshold = float(mask_threshold)
        self.box_nms_thresh = float(box_nms_thresh)
        self.crop_n_layers = int(crop_n_layers)
        self.crop_nms_thresh = float(crop_nms_thresh)
        self.crop_overlap_ratio = float(crop_overlap_ratio)
        self.crop_n_points_downscale_factor = int(crop_n_points_downscale_factor)
        self.min_mask_region_area = int(min_mask_region_area)
        self.multimask_output = bool(multimask_output)
        self.max_masks = None if max_masks is None else int(max_masks)
        self.encoder_batch_size = int(encoder_batch_size)
        self.encoder_max_wait_ms = float(encoder_max_wait_ms)
        self._loaded: LoadedSam2 | None = None
        self._lock = threading.RLock()  # loading, once
        self._device_lock = threading.Lock()  # the prompt decoder (and the unbatched encoder): one image at a time
        self._encoder: Any = None  # BatchScheduler of image-encoder calls, made on first use

    # ------------------------------------------------------------------ loading

    def load(self) -> "Sam2Segmenter":
        """Load the weights now (idempotent). Raises ``Sam2WeightsNotFound`` when they are missing."""
        if self._loaded is None:
            with self._lock:
                if self._loaded is None:
                    self._loaded = load_sam2(self.model, self.checkpoints_dir, self.device, self.dtype,
                                             self.allow_download)
        return self

    @property
    def loaded(self) -> LoadedSam2:
        return self.load()._loaded  # type: ignore[return-value]

    def _key_params(self) -> dict[str, Any]:
        # device is left out (same masks up to float noise); the resolved dtype is in, bf16 masks differ from fp32
        dtype = self._loaded.dtype if self._loaded else resolve_dtype(self.dtype, resolve_device(self.device))
        key = cache_key(self, dtype=dtype)
        weights = local_weights_fingerprint(self.model)
        if weights is not None:  # a local folder (e.g. a fine-tuned checkpoint) retrained under the same path
            key["weights"] = weights
        return key

    # ------------------------------------------------------------------ the image encoder, batched

    def encoder_scheduler(self):
        """The scheduler that batches image-encoder calls across threads (one per segmenter)."""
        if self._encoder is None:
            with self._lock:
                if self._encoder is None:
                    self._encoder = BatchScheduler(self._encode_batch, batch_size=self.encoder_batch_size,
                                                   max_wait_ms=self.encoder_max_wait_ms,
                                                   key=lambda pv: tuple(pv.shape), expected=EPISODES,
                                                   name=f"sam2-encoder:{checkpoint_name(self.model)}")
        return self._encoder

    def _encode_batch(self, items: list) -> list[list]:
        """Pixel values (1, 3, S, S) of several crops -> each crop's multi-level embeddings, one encoder call."""
        import torch

        lm = self.loaded
        with torch.inference_mode():
            pv = torch.cat(items).to(lm.device, getattr(torch, lm.dtype))
            levels = lm.model.get_image_embeddings(pv)
        return [[lvl[i : i + 1] for lvl in levels] for i in range(len(items))]

    def _encode(self, pixel_values) -> list:
        if self.encoder_batch_size <= 1:
            with self._device_lock:
                return self._encode_batch([pixel_values])[0]
        return self.encoder_scheduler()(pixel_values)

    def _segment(self, image: np.ndarray) -> list[Segment]:
        import torch

        self.load()
        h, w = image.shape[:2]
        rgb = np.ascontiguousarray(image[..., ::-1])  # the processor expects RGB
        crops = crop_boxes(h, w, self.crop_n_layers, self.crop_overlap_ratio)

        parts = []  # (masks, scores, boxes, crop areas) of each crop with a mask
        with torch.inference_mode():
            for box, layer in crops:
                side = max(1, self.points_per_side // (self.crop_n_points_downscale_factor**layer))
                m, s, b = self._process_crop(rgb, box, side, (h, w))
                if len(s):
                    parts.append((m, s, b, torch.full_like(s, float((box[2] - box[0]) * (box[3] - box[1])))))
            if not parts:
                return []
            masks, scores, boxes, crop_areas = (torch.cat(x) for x in zip(*parts))
            if len(crops) > 1:
                # across crops prefer masks from smaller crops (they saw the object at a higher resolution)
                keep = _nms(boxes, 1.0 / crop_areas, self.crop_nms_thresh)
                masks, scores, boxes = masks[keep], scores[keep], boxes[keep]
            masks_np = masks.cpu().numpy()
            scores_np = scores.float().cpu().numpy()

        if self.min_mask_region_area > 0:
            masks_np, scores_np = self._clean_small_regions(masks_np, scores_np)

        segs = sort_segments([Segment(mask=masks_np[i], score=float(scores_np[i])) for i in range(len(scores_np))])
        return segs if self.max_masks is None else segs[: self.max_masks]

    def _process_crop(self, rgb: np.ndarray, box: tuple[int, int, int, int], side: int, full_hw: tuple[int, int]):
        """Masks (full-image size, bool), predicted IoUs and boxes (x0, y0, x1, y1, full-image coords) of one crop,
        after the IoU / stability filters and the per-crop box NMS."""
        lm = self.loaded
        x0, y0, x1, y1 = box
        crop = rgb[y0:y1, x0:x1]
        pixel_values = lm.processor.image_processor(images=crop, return_tensors="pt")["pixel_values"]
        embeddings = self._encode(pixel_values)  # once per crop, batched with other episodes' crops
        with self._device_lock:  # the prompt decoder: one image at a time
            return self._decode_crop(embeddings, box, side, full_hw, crop.shape[:2])

    def _decode_crop(self, embeddings, box, side, full_hw, crop_hw):
        import torch
        import torch.nn.functional as F

        net, dev = self.loaded.model, self.loaded.device
        x0, y0, x1, y1 = box
        ch, cw = crop_hw
        # prompts live in the model's square input frame; the processor resizes without keeping the aspect ratio
        size = net.config.prompt_encoder_config.image_size
        grid = point_grid(side) * np.array([cw, ch], dtype=np.float64)  # crop pixel coords (x, y)
        scale = torch.tensor([size / cw, size / ch], dtype=torch.float32, device=dev)
        pts_all = torch.from_numpy(grid).float().to(dev) * scale

        kept = []  # (masks, predicted IoUs, boxes) per prompt batch
        for start in range(0, len(pts_all), self.points_per_batch):
            pts = pts_all[start : start + self.points_per_batch]
            n = len(pts)
            out = net(
                image_embeddings=embeddings,
                input_points=pts.view(1, n, 1, 2),
                input_labels=torch.ones(1, n, 1, dtype=torch.int32, device=dev),
                multimask_output=self.multimask_output,
            )
            logits = out.pred_masks[0].flatten(0, 1)  # (n * k, h', w') low-res logits
            iou = out.iou_scores[0].flatten(0, 1).float()
            sel = iou > self.pred_iou_thresh if self.pred_iou_thresh > 0 else torch.ones_like(iou, dtype=torch.bool)
            if not sel.any():
                continue
            logits, iou = logits[sel], iou[sel]
            logits = F.interpolate(logits[:, None].float(), (ch, cw), mode="bilinear", align_corners=False)[:, 0]
            stab = stability_score(logits, self.mask_threshold, self.stability_score_offset)
            thr = self.stability_score_thresh
            sel = stab >= thr if thr > 0 else torch.ones_like(stab, dtype=torch.bool)
            if not sel.any():
                continue
            masks = logits[sel] > self.mask_threshold
            iou = iou[sel]
            del logits
            boxes = mask_boxes(masks)
            nonempty = masks.amax(2).amax(1)
            masks, iou, boxes = masks[nonempty], iou[nonempty], boxes[nonempty]
            if (cw, ch) != (full_hw[1], full_hw[0]):
                # in a partial crop a mask cut by an inner crop edge is an artefact of the crop
                ok = ~_near_crop_edge(boxes, box, full_hw)
                masks, iou, boxes = masks[ok], iou[ok], boxes[ok]
            kept.append((masks, iou, boxes))

        if not kept:
            e = torch.zeros(0, device=dev)
            return torch.zeros((0, *full_hw), dtype=torch.bool, device=dev), e, e.view(0, 4)
        masks, scores, boxes = (torch.cat(x) for x in zip(*kept))
        keep = _nms(boxes, scores, self.box_nms_thresh)
        masks, scores, boxes = masks[keep], scores[keep], boxes[keep]
        # back into full-image coordinates
        boxes = boxes + torch.tensor([x0, y0, x0, y0], dtype=boxes.dtype, device=boxes.device)
        if (cw, ch) != (full_hw[1], full_hw[0]):
            full = torch.zeros((len(masks), *full_hw), dtype=torch.bool, device=masks.device)
            full[:, y0:y1, x0:x1] = masks
            masks = full
        return masks, scores, boxes

    def _clean_small_regions(self, masks: np.ndarray, scores: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Fill small holes, remove small islands; then NMS again, preferring untouched masks (as SAM does)."""
        import torch

        area = self.min_mask_region_area
        out, changed = [], []
        for m in masks:
            m2, c1 = remove_small_regions(m, area, "holes")
            m2, c2 = remove_small_regions(m2, area, "islands")
            out.append(m2)
            changed.append(c1 or c2)
        keep_nonempty = [i for i, m in enumerate(out) if m.any()]
        if not keep_nonempty:
            return masks[:0], scores[:0]
        cleaned = np.stack([out[i] for i in keep_nonempty])
        pref = torch.tensor([0.0 if changed[i] else 1.0 for i in keep_nonempty])
        boxes = mask_boxes(torch.from_numpy(cleaned))
        keep = _nms(boxes, pref, self.box_nms_thresh).numpy()
        return cleaned[keep], scores[np.asarray(keep_nonempty)[keep]]


# --------------------------------------------------------------------------- automatic mask generation helpers


def point_grid(n: int) -> np.ndarray:
    """n*n points (x, y) in [0, 1]^2 at the centres of an n x n tiling, row-major."""
    c = (np.arange(n, dtype=np.float64) + 0.5) / n
    xs, ys = np.meshgrid(c, c)
    return np.stack([xs.ravel(), ys.ravel()], axis=1)


def crop_boxes(h: int, w: int, n_layers: int, overlap_ratio: float) -> list[tuple[tuple[int, int, int, int], int]]:
    """(x0, y0, x1, y1) crop boxes with their layer: layer 0 is the whole image, layer k tiles it into 2^k x 2^k
    overlapping crops whose overlap is ``overlap_ratio * short side * 2 / 2^k`` pixels."""
    out = [((0, 0, w, h), 0)]
    short = min(h, w)
    for layer in range(1, n_layers + 1):
        k = 2**layer
        overlap = int(overlap_ratio * short * 2 / k)
        cw = math.ceil((w + overlap * (k - 1)) / k)  # k crops of width cw overlapping by `overlap` span w
        ch = math.ceil((h + overlap * (k - 1)) / k)
        for i in range(k):
            for j in range(k):
                bx, by = (cw - overlap) * i, (ch - overlap) * j
                out.append(((bx, by, min(bx + cw, w), min(by + ch, h)), layer))
    return out


def stability_score(logits, threshold: float, offset: float):
    """IoU between the masks at ``threshold + offset`` and ``threshold - offset`` (the first is inside the second)."""
    import torch

    inner = _count(logits > threshold + offset)
    outer = _count(logits > threshold - offset)
    # a mask empty at both thresholds counts as stable; it is dropped later as empty
    ratio = inner.float() / outer.clamp(min=1).float()
    return torch.where(outer > 0, ratio, torch.ones_like(ratio))


def _count(masks):
    """True pixels per mask of a bool (n, h, w) tensor. Row sums in int16 first: several times faster than one
    int64 reduction of a bool tensor on CPU."""
    import torch

    row_dtype = torch.int16 if masks.shape[-1] < 2**15 else torch.int32
    return masks.sum(-1, dtype=row_dtype).sum(-1, dtype=torch.int64)


def mask_boxes(masks):
    """Tight (x0, y0, x1, y1) boxes of bool masks (n, h, w), inclusive pixel indices; empty masks give zeros."""
    import torch

    n, h, w = masks.shape
    if n == 0:
        return torch.zeros((0, 4), dtype=torch.float32, device=masks.device)
    rows = masks.amax(2)  # (n, h); amax is much faster than any() on CPU
    cols = masks.amax(1)  # (n, w)
    ar_h = torch.arange(h, device=masks.device)
    ar_w = torch.arange(w, device=masks.device)
    y0 = torch.where(rows, ar_h, h).min(1).values
    y1 = torch.where(rows, ar_h, -1).max(1).values
    x0 = torch.where(cols, ar_w, w).min(1).values
    x1 = torch.where(cols, ar_w, -1).max(1).values
    boxes = torch.stack([x0, y0, x1, y1], 1).float()
    empty = ~rows.amax(1)
    boxes[empty] = 0.0
    return boxes


def _near_crop_edge(boxes, crop_box, full_hw, atol: float = 20.0):
    """Boxes within ``atol`` px of a crop edge that is not also an image edge."""
    import torch

    x0, y0, _, _ = crop_box
    h, w = full_hw
    crop_t = torch.tensor(crop_box, dtype=torch.float32, device=boxes.device)
    img_t = torch.tensor([0, 0, w, h], dtype=torch.float32, device=boxes.device)
    b = boxes + torch.tensor([x0, y0, x0, y0], dtype=torch.float32, device=boxes.device)
    near_crop = torch.isclose(b, crop_t[None], atol=atol, rtol=0)
    near_img = torch.isclose(b, img_t[None], atol=atol, rtol=0)
    return (near_crop & ~near_img).any(1)


def _nms(boxes, scores, thresh: float):
    """Indices kept by box NMS, highest score first. Boxes are inclusive pixel boxes; +1 on the far edge makes
    one-pixel boxes non-degenerate."""
    import torch
    from torchvision.ops import nms

    if len(scores) == 0:
        return torch.zeros(0, dtype=torch.int64, device=scores.device)
    b = boxes.float().clone()
    b[:, 2:] += 1.0
    return nms(b, scores.float(), float(thresh))


def remove_small_regions(mask: np.ndarray, area_thresh: float, mode: Literal["holes", "islands"]
                         ) -> tuple[np.ndarray, bool]:
    """Fill holes (``mode='holes'``) or remove islands (``'islands'``) with fewer than ``area_thresh`` pixels.
    If every island is small, the largest one stays. Returns (mask, changed)."""
    import cv2

    holes = mode == "holes"
    work = ((~mask) if holes else mask).astype(np.uint8)
    n, lbl, stats, _ = cv2.connectedComponentsWithStats(work, connectivity=8)
    sizes = stats[1:, cv2.CC_STAT_AREA]  # label 0 is the background of `work`
    small = [i + 1 for i, s in enumerate(sizes) if s < area_thresh]
    if not small:
        return mask, False
    keep = [i for i in range(1, n) if i not in set(small)]
    if not holes and not keep:
        keep = [int(np.argmax(sizes)) + 1]
    region = np.isin(lbl, keep)
    return (~region if holes else region), True


# --------------------------------------------------------------------------- testing helper


def save_tiny_random_sam2(folder: str | os.PathLike, image_size: int = 256, seed: int = 0) -> Path:
    """Write a tiny randomly initialised Sam2Model + Sam2Processor (transformers format) to ``folder``.

    For tests and pipeline benchmarks only (its masks are meaningless): ~0.3 M parameters, a 4-stage Hiera with
    one or two blocks per stage, ``image_size`` x ``image_size`` input (a multiple of 64). Load it through the real
    path with ``Sam2Segmenter(model="<anything>/<folder name>", checkpoints_dir=<parent of folder>)``.
    """
    import torch
    from transformers import Sam2Config, Sam2ImageProcessor, Sam2Model, Sam2Processor

    s = int(image_size)
    if s % 64:
        raise ValueError("image_size must be a multiple of 64 (patch stride 4, three 2x poolings, 16 px prompts)")
    hidden = 32
    backbone = dict(model_type="sam2_hiera_det_model", image_size=[s, s], hidden_size=16, num_attention_heads=1,
                    blocks_per_stage=[1, 1, 2, 1], embed_dim_per_stage=[16, 32, 64, 128],
                    num_attention_heads_per_stage=[1, 1, 1, 1], window_size_per_stage=[8, 4, 4, 4],
                    global_attention_blocks=[3],  # global attention must not sit on a stage's first (pooling) block
                    window_positional_embedding_background_size=[4, 4])
    cfg = Sam2Config(
        vision_config=dict(model_type="sam2_vision_model", backbone_config=backbone,
                           backbone_channel_list=[128, 64, 32, 16], fpn_hidden_size=hidden,
                           backbone_feature_sizes=[[s // 4, s // 4], [s // 8, s // 8], [s // 16, s // 16]]),
        prompt_encoder_config=dict(hidden_size=hidden, image_size=s, patch_size=16, mask_input_channels=8),
        mask_decoder_config=dict(hidden_size=hidden, mlp_dim=64, num_hidden_layers=1, num_attention_heads=2,
                                 iou_head_hidden_dim=32),
    )
    torch.manual_seed(seed)
    model = Sam2Model(cfg).eval()
    processor = Sam2Processor(image_processor=Sam2ImageProcessor(size={"height": s, "width": s},
                                                                 mask_size={"height": s // 4, "width": s // 4}))
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    model.save_pretrained(out)
    processor.save_pretrained(out)
    return out
