"""The fine-tuning module: SAM 2.1 (transformers ``Sam2Model``, loaded by ``tea.segment.sam2.load_sam2``), what is
trained, the embedding cache, the losses and one training step. Lightning-style: the module knows nothing of
devices, precision or accumulation (the ``Trainer`` does). The choices where the paper is silent:
``conf/finetune/model/sam2.yaml`` and docs/finetuning.md, "What is trained, and how".
"""

from __future__ import annotations

import contextlib
import copy
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tea.finetune.data import Augment, Sample
from tea.finetune.losses import LossWeights, Prompts, sam_loss, sample_prompts


@dataclass
class LoraSettings:
    r: int = 0  # 0: no LoRA
    alpha: float = 16.0
    dropout: float = 0.0
    target_modules: list[str] = field(default_factory=lambda: ["qkv"])


@dataclass
class PromptSettings:
    per_image: int = 8
    points_per_prompt: int = 1
    box_prob: float = 0.5
    box_jitter: float = 0.1
    point_jitter_px: float = 0.0


@dataclass
class TrainItem:
    """One training view: the (augmented) sample and, with a frozen encoder, its cached embeddings."""

    sample: Sample
    embeddings: list | None = None  # per level (1, C, h, w), CPU tensors


class Sam2FinetuneModule:
    """Owns the SAM 2 model being fine-tuned, its processor, what is trained, the loss and the training step."""

    def __init__(self, loaded: Any, freeze_encoder: bool = True, train_modules: list[str] | None = None,
                 lora: LoraSettings | dict | None = None, prompts: PromptSettings | dict | None = None,
                 loss: LossWeights | dict | None = None, multimask_output: bool = True, cache_dtype: str = "float32",
                 views_per_frame: int = 1, augment: Augment | dict | None = None,
                 cache_embeddings: bool = True) -> None:
        self.loaded = loaded
        self.net = loaded.model
        self.processor = loaded.processor
        self.lora = lora if isinstance(lora, LoraSettings) else LoraSettings(**(lora or {}))
        self.prompts = prompts if isinstance(prompts, PromptSettings) else PromptSettings(**(prompts or {}))
        self.loss_weights = loss if isinstance(loss, LossWeights) else LossWeights(**(loss or {}))
        self.multimask_output = bool(multimask_output)
        self.cache_dtype = str(cache_dtype)
        self.views_per_frame = max(1, int(views_per_frame))
        self.augment = augment if isinstance(augment, Augment) or augment is None else Augment(**augment)
        self.train_modules = list(train_modules if train_modules is not None else ["mask_decoder", "prompt_encoder"])
        self.freeze_encoder = bool(freeze_encoder)
        self.cache_embeddings = bool(cache_embeddings)
        self._setup_trainable()

    # ------------------------------------------------------------------ what is trained

    @property
    def encoder_trainable(self) -> bool:
        return self.lora.r > 0 or not self.freeze_encoder

    @property
    def uses_cache(self) -> bool:
        """Frozen encoder and ``cache_embeddings`` (off: the frozen encoder runs every step, for speed comparisons)."""
        return not self.encoder_trainable and self.cache_embeddings

    def _setup_trainable(self) -> None:
        net = self.net
        for p in net.parameters():
            p.requires_grad_(False)
        names = dict(net.named_children())
        for m in self.train_modules:
            if m not in names:
                raise ValueError(f"model.train_modules: {m!r} is not a part of Sam2Model (parts: {sorted(names)})")
            for p in names[m].parameters():
                p.requires_grad_(True)
        if not self.freeze_encoder and self.lora.r == 0:
            for p in net.vision_encoder.parameters():
                p.requires_grad_(True)
        if self.lora.r > 0:
            from peft import LoraConfig, get_peft_model

            cfg = LoraConfig(r=int(self.lora.r), lora_alpha=float(self.lora.alpha), lora_dropout=float(self.lora.dropout),
                             target_modules=list(self.lora.target_modules))
            try:
                net.vision_encoder = get_peft_model(net.vision_encoder, cfg)
            except ValueError as e:
                raise ValueError(f"model.lora.target_modules {list(self.lora.target_modules)}: {e}") from None
        if not self.encoder_trainable:
            # applied inside get_image_embeddings, i.e. cached with the encoder output: frozen with it
            for p in list(net.mask_decoder.conv_s0.parameters()) + list(net.mask_decoder.conv_s1.parameters()):
                p.requires_grad_(False)

    def trainable_parameters(self) -> list:
        return [p for p in self.net.parameters() if p.requires_grad]

    def parameter_counts(self) -> dict[str, int]:
        return {"trainable": sum(p.numel() for p in self.trainable_parameters()),
                "total": sum(p.numel() for p in self.net.parameters())}

    def configure_optimizers(self, lr: float, weight_decay: float, total_steps: int, warmup_steps: int = 0,
                             schedule: str = "cosine"):
        import torch
        from transformers import get_constant_schedule_with_warmup, get_cosine_schedule_with_warmup

        opt = torch.optim.AdamW(self.trainable_parameters(), lr=float(lr), weight_decay=float(weight_decay))
        if schedule == "cosine":
            sched = get_cosine_schedule_with_warmup(opt, int(warmup_steps), max(1, int(total_steps)))
        elif schedule == "constant":
            sched = get_constant_schedule_with_warmup(opt, int(warmup_steps))
        else:
            raise ValueError(f"trainer.schedule must be cosine or constant, got {schedule!r}")
        return opt, sched

    # ------------------------------------------------------------------ encoder

    @property
    def device(self):
        return next(self.net.parameters()).device

    def pixel_values(self, image_bgr: np.ndarray):
        rgb = np.ascontiguousarray(image_bgr[..., ::-1])
        return self.processor.image_processor(images=rgb, return_tensors="pt")["pixel_values"]

    def encode(self, pixel_values):
        """Image embeddings per level, as ``Sam2Model.get_image_embeddings`` computes them, but with gradients when
        the encoder is trained (``get_image_embeddings`` itself is no-grad)."""
        import torch

        net = self.net
        if not self.encoder_trainable:
            with torch.no_grad():
                return net.get_image_embeddings(pixel_values)
        feats = list(net.get_image_features(pixel_values, return_dict=True).fpn_hidden_states)
        feats[-1] = feats[-1] + net.no_memory_embedding
        b = pixel_values.shape[0]
        return [f.permute(1, 2, 0).view(b, -1, *s) for f, s in zip(feats, net.backbone_feature_sizes)]

    def build_items(self, samples: list[Sample], seed: int = 0, autocast=None, progress: bool = False) -> list[TrainItem]:
        """Training views; with a frozen encoder each is encoded now, once (the cache every epoch reuses)."""
        import torch

        items: list[TrainItem] = []
        views = self.views_per_frame if (self.augment is not None and self.uses_cache) else 1
        for i, s in enumerate(samples):
            if not len(s.masks):
                continue
            for v in range(views):
                items.append(TrainItem(s if v == 0 else self.augment(s, seed * 100003 + i * 101 + v)))
        if self.uses_cache:
            dt = getattr(torch, self.cache_dtype)
            ctx = autocast if autocast is not None else contextlib.nullcontext
            it = items
            if progress:
                from tqdm import tqdm

                it = tqdm(items, desc="caching embeddings", leave=False)
            for item in it:
                with ctx():
                    emb = self.encode(self.pixel_values(item.sample.image).to(self.device, self._model_dtype()))
                item.embeddings = [e.detach().to("cpu", dt) for e in emb]
        return items

    def _model_dtype(self):
        return next(self.net.parameters()).dtype

    # ------------------------------------------------------------------ the step

    def training_step(self, item: TrainItem, rng: np.random.Generator, augment_seed: int | None = None) -> dict:
        """Loss of one image: sample prompts from its GT masks, decode, best-of-three focal + dice + IoU MSE."""
        import torch
        import torch.nn.functional as F

        dev = self.device
        sample = item.sample
        if item.embeddings is not None:
            emb = [e.to(dev, self._model_dtype()) for e in item.embeddings]
        else:
            if self.augment is not None and augment_seed is not None:
                sample = self.augment(sample, augment_seed)
                if not len(sample.masks):
                    sample = item.sample
            emb = self.encode(self.pixel_values(sample.image).to(dev, self._model_dtype()))
        masks = sample.masks
        keep = masks.reshape(len(masks), -1).any(1)
        masks = masks[keep]
        if not len(masks):  # an augmentation pushed every object out of the frame
            masks = item.sample.masks
        ps = self.prompts
        box = bool(rng.random() < ps.box_prob)
        p = sample_prompts(masks, ps.per_image, rng, ps.points_per_prompt, box, ps.box_jitter, ps.point_jitter_px)
        out = self._decode(emb, p, sample.shape)
        pred = out.pred_masks[0]  # (P, M, h', w')
        tgt = torch.from_numpy(masks[p.targets].astype(np.float32)).to(dev)
        tgt = (F.interpolate(tgt[:, None], pred.shape[-2:], mode="bilinear", align_corners=False)[:, 0] >= 0.5).float()
        return sam_loss(pred, out.iou_scores[0], tgt, self.loss_weights)

    def _decode(self, embeddings, p: Prompts, hw: tuple[int, int]):
        import torch

        dev = self.device
        size = self.net.config.prompt_encoder_config.image_size
        h, w = hw
        scale = torch.tensor([size / w, size / h], dtype=torch.float32, device=dev)
        pts = torch.from_numpy(p.points).to(dev) * scale
        boxes = None
        if p.boxes is not None:
            boxes = (torch.from_numpy(p.boxes).to(dev) * scale.repeat(2))[None]
        return self.net(image_embeddings=embeddings, input_points=pts[None],
                        input_labels=torch.from_numpy(p.labels).to(dev, torch.int32)[None], input_boxes=boxes,
                        multimask_output=self.multimask_output)

    # ------------------------------------------------------------------ saving

    def merged_model(self):
        """The model to save or evaluate: a copy with LoRA merged into the encoder weights (the model itself without
        LoRA)."""
        if self.lora.r <= 0:
            return self.net
        net = copy.deepcopy(self.net)
        net.vision_encoder = net.vision_encoder.merge_and_unload()
        return net

    def save(self, folder: Path | str) -> Path:
        """transformers layout (config.json, model.safetensors, processor config): ``run.py segmenter=sam2
        segmenter.model=<folder>`` loads it unchanged."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        self.merged_model().save_pretrained(folder, safe_serialization=True)
        self.processor.save_pretrained(folder)
        return folder
