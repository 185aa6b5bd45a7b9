"""Training / evaluation frames with ground-truth instance masks (docs/finetuning.md, "Data").

Two sources, one output type (``Sample``: BGR frame, (N, h, w) bool instance masks, their classes, the episode it
came from and, for synthetic data, the dog's GT traversability map): ``synthetic_samples`` (the generator's
``{ep}/gt/instances`` PNGs, episodes by ground category, instances by class; "unknown" classes are never targets)
and ``coco_samples`` (COCO instance JSON checked by ``tea.finetune.coco``, plus an image folder; an image's
"episode" is its ``episode_id`` field, else the image). ``split_by_episode`` splits episode ids, never frames, so no
held-out frame has a near-duplicate in training. ``Augment``: flip, scale and colour jitter (torchvision v2).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from tea.core.jsonio import read_json
from tea.data.a2a import episode_dirs, list_frames, normalise_ground
from tea.data.synth import load_gt_episode, load_gt_traversability
from tea.data.synth.gt import load_instance_classes
from tea.data.synth.vocab import ALL_CLASSES, UNKNOWN_CLASSES
from tea.finetune.coco import MAX_FILE_BYTES, check_coco, decode_mask


class DatasetError(ValueError):
    """A dataset that cannot be used; the message names the file and the problem."""


@dataclass
class Sample:
    image: np.ndarray  # BGR uint8 (h, w, 3)
    masks: np.ndarray  # bool (n, h, w), one per GT instance
    classes: list[str]
    episode_id: str
    frame: str  # frame file name (or COCO file_name)
    traversability: np.ndarray | None = field(default=None, repr=False)  # uint8 (h, w) 1/0/255, synthetic only

    @property
    def shape(self) -> tuple[int, int]:
        return self.image.shape[:2]


# --------------------------------------------------------------------------- the split


def split_by_episode(episode_ids: Sequence[str], heldout_fraction: float = 0.34, seed: int = 0,
                     heldout_ids: Sequence[str] | None = None) -> tuple[list[str], list[str]]:
    """(train ids, held-out ids): a seeded, order-independent split of *episodes*. ``heldout_ids`` fixes the held-out
    set explicitly. At least one episode lands on each side; fewer than two episodes is an error."""
    ids = sorted(dict.fromkeys(episode_ids))
    if heldout_ids is not None:
        held = list(dict.fromkeys(heldout_ids))
        unknown = [i for i in held if i not in ids]
        if unknown:
            raise DatasetError(f"data.heldout_ids: episode(s) {unknown} are not in the selected data")
        train = [i for i in ids if i not in set(held)]
        if not train or not held:
            raise DatasetError("data.heldout_ids leaves no training or no held-out episode")
        return train, sorted(held)
    if len(ids) < 2:
        raise DatasetError(f"need at least 2 episodes to split train / held-out by episode, got {len(ids)}: {ids}")
    if not 0.0 < float(heldout_fraction) < 1.0:
        raise DatasetError(f"data.heldout_fraction must be in (0, 1), got {heldout_fraction}")
    # rank by a seeded hash: the split of an episode does not depend on which other episodes are present
    ranked = sorted(ids, key=lambda i: hashlib.sha256(f"{seed}:{i}".encode()).hexdigest())
    n_held = min(len(ids) - 1, max(1, round(len(ids) * float(heldout_fraction))))
    held = sorted(ranked[:n_held])
    return [i for i in ids if i not in set(held)], held


# --------------------------------------------------------------------------- synthetic GT


def synthetic_episodes(root: Path | str, ground: str | Sequence[str] | None = "sparse_plant") -> list[Path]:
    """Episode folders of a synthetic split whose ground category is ``ground`` (one name, a list, or None: all)."""
    root = Path(root)
    if not root.is_dir():
        raise DatasetError(f"{root}: synthetic data root is not a folder")
    found, _ = episode_dirs(root)
    wanted = None
    if ground is not None:
        wanted = {normalise_ground(g) for g in ([ground] if isinstance(ground, str) else ground)}
    out = []
    for _, _, p in found:
        if not (p / "gt" / "gt.json").is_file():
            continue
        if wanted is None or normalise_ground(load_gt_episode(p)["ground"]) in wanted:
            out.append(p)
    if not out:
        raise DatasetError(f"{root}: no synthetic episode with ground truth (gt/gt.json) and ground {sorted(wanted or [])}")
    return out


def target_classes(classes: Iterable[str] | None, exclude: Iterable[str] | None) -> set[str]:
    known = set(ALL_CLASSES) - set(UNKNOWN_CLASSES)
    chosen = set(known if classes is None else classes)
    bad = sorted(chosen - known) + sorted(set(exclude or ()) - set(ALL_CLASSES))
    if bad:
        raise DatasetError(f"unknown GT class(es) {bad}; known: {sorted(known)}")
    return chosen - set(exclude or ())


def synthetic_samples(episodes: Sequence[Path], classes: Iterable[str] | None = None,
                      exclude_classes: Iterable[str] | None = None, frame_stride: int = 10,
                      max_frames_per_episode: int | None = None, min_area_px: int = 1, robot: str = "dog") -> list[Sample]:
    """Frames of ``episodes`` every ``frame_stride`` ticks with their instance masks of the chosen classes."""
    import cv2

    keep = target_classes(classes, exclude_classes)
    stride = max(1, int(frame_stride))
    out: list[Sample] = []
    for ep in episodes:
        ep = Path(ep)
        frames = list_frames(ep / "frames").frames
        inst = load_instance_classes(ep)
        ticks = [t for t in sorted(frames) if t % stride == 0]
        if max_frames_per_episode is not None:
            ticks = ticks[: int(max_frames_per_episode)]
        for t in ticks:
            img = cv2.imread(str(frames[t]), cv2.IMREAD_COLOR)
            if img is None:
                raise DatasetError(f"{frames[t]}: unreadable frame")
            png = ep / "gt" / "instances" / frames[t].name.replace(".jpg", ".png")
            ids = cv2.imread(str(png), cv2.IMREAD_UNCHANGED)
            if ids is None:
                raise DatasetError(f"{png}: missing or unreadable GT instance mask")
            if ids.shape[:2] != img.shape[:2]:
                raise DatasetError(f"{png}: GT mask is {ids.shape[:2]}, frame {frames[t].name} is {img.shape[:2]}")
            masks, cls = [], []
            for i in np.unique(ids):
                c = inst.get(int(i), {}).get("class")
                if c is None:
                    raise DatasetError(f"{png}: instance id {int(i)} is not listed in {ep / 'gt' / 'instances.json'}")
                if c in keep:
                    m = ids == i
                    if int(m.sum()) >= int(min_area_px):
                        masks.append(m)
                        cls.append(c)
            stack = np.stack(masks) if masks else np.zeros((0, *ids.shape[:2]), bool)
            trav = load_gt_traversability(ep, t, robot)
            out.append(Sample(img, stack, cls, ep.name, frames[t].name, trav))
    return out


# --------------------------------------------------------------------------- COCO


def coco_samples(annotations: Path | str, images_dir: Path | str, categories: Iterable[str] | None = None,
                 min_area_px: int = 1) -> list[Sample]:
    """Images of a COCO instance-segmentation file with their decoded masks. The whole file is checked first
    (``tea.finetune.coco.check_coco``), then each image must be the size the JSON says. Every error is a
    ``DatasetError`` naming the file (and the image or annotation id and the rule)."""
    import cv2

    ann_path = Path(annotations)
    img_dir = Path(images_dir)

    def fail(why: str) -> DatasetError:
        return DatasetError(f"{ann_path}: {why}")

    try:
        if ann_path.is_file() and ann_path.stat().st_size > MAX_FILE_BYTES:
            raise fail(f"larger than {MAX_FILE_BYTES >> 20} MiB")
        data = read_json(ann_path, lambda p, why: DatasetError(f"{p}: {why} (a COCO instance annotation file)"))
    except RecursionError:
        raise fail("nested too deeply to be a COCO instance file") from None
    images, cat_names, per_image = check_coco(data, img_dir, fail)
    wanted = None if categories is None else set(categories)
    if wanted is not None and not wanted & set(cat_names.values()):
        raise fail(f"none of the categories {sorted(wanted)} exist (have {sorted(cat_names.values())})")
    out: list[Sample] = []
    for img_id in sorted(images):
        info = images[img_id]
        p = img_dir / info["file_name"]
        img = cv2.imread(str(p), cv2.IMREAD_COLOR) if p.is_file() else None
        if img is None:
            raise DatasetError(f"{p}: image of {ann_path.name} (id {img_id}) missing or unreadable")
        h, w = img.shape[:2]
        if (info["height"], info["width"]) != (h, w):
            raise fail(f"image {info['file_name']} is {w}x{h}, the JSON says {info['width']}x{info['height']}")
        masks, cls = [], []
        for ann in per_image[img_id]:
            name = cat_names[ann["category_id"]]
            if wanted is not None and name not in wanted:
                continue
            m = decode_mask(ann["segmentation"], h, w)
            if int(m.sum()) >= int(min_area_px):
                masks.append(m)
                cls.append(name)
        stack = np.stack(masks) if masks else np.zeros((0, h, w), bool)
        ep = str(info.get("episode_id", Path(info["file_name"]).stem))
        out.append(Sample(img, stack, cls, ep, info["file_name"], None))
    if not any(len(s.masks) for s in out):
        raise fail(f"no instance mask of at least {min_area_px} px in any image")
    return out


def check_samples(samples: Sequence[Sample], what: str, where: str) -> None:
    """A clear error for a split with no frames or no masks at all."""
    if not samples:
        raise DatasetError(f"{where}: the {what} split has no frames")
    if not any(len(s.masks) for s in samples):
        raise DatasetError(f"{where}: the {what} split has frames but no GT instance of the selected classes")


# --------------------------------------------------------------------------- augmentation


@dataclass
class Augment:
    """Flip, scale jitter and colour jitter, the same geometry for the frame and every mask (torchvision v2).

    ``scale``: (min, max) zoom of a random affine around the centre (out-of-frame pixels become black / no mask);
    ``colour``: brightness, contrast, saturation jitter strengths and hue jitter; ``flip_p``: horizontal flip.
    """

    flip_p: float = 0.5
    scale: tuple[float, float] = (0.8, 1.25)
    brightness: float = 0.2
    contrast: float = 0.2
    saturation: float = 0.2
    hue: float = 0.02

    def __call__(self, sample: Sample, seed: int) -> Sample:
        import torch
        from torchvision import tv_tensors
        from torchvision.transforms import v2

        t = v2.Compose([
            v2.RandomHorizontalFlip(self.flip_p),
            v2.RandomAffine(degrees=0.0, scale=tuple(self.scale)),
            v2.ColorJitter(self.brightness, self.contrast, self.saturation, self.hue),
        ])
        rgb = torch.from_numpy(np.ascontiguousarray(sample.image[..., ::-1])).permute(2, 0, 1)
        torch.manual_seed(int(seed))
        if len(sample.masks):
            img, m = t(tv_tensors.Image(rgb), tv_tensors.Mask(torch.from_numpy(sample.masks.astype(np.uint8))))
            masks_out = m.numpy().astype(bool)
        else:
            img, masks_out = t(tv_tensors.Image(rgb)), sample.masks
        bgr = np.ascontiguousarray(img.permute(1, 2, 0).numpy()[..., ::-1])
        # training only: the traversability map is not needed (and would need an "outside the frame" label)
        return Sample(bgr, masks_out, list(sample.classes), sample.episode_id, sample.frame, None)
