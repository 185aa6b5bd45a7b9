"""A thin trainer over ``accelerate``: device placement, mixed precision (bf16 on GPU by default), gradient
accumulation, seeding, the step loop, logging (a local ``train_log.jsonl`` plus the tracker) and per-epoch hooks.

``max_steps`` counts optimizer steps (each is ``grad_accum`` micro-steps of ``batch_size`` images); with
``max_steps: null`` the run lasts ``epochs`` passes over the training views.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from tea.segment.sam2 import resolve_device

log = logging.getLogger("tea.finetune")


def resolve_precision(precision: str, device: str) -> str:
    """``auto``: bf16 on CUDA, no mixed precision elsewhere. Otherwise accelerate's names: no | bf16 | fp16."""
    aliases = {"fp32": "no", "float32": "no", "none": "no", "bfloat16": "bf16", "float16": "fp16"}
    p = aliases.get(str(precision), str(precision))
    if p == "auto":
        return "bf16" if str(device).startswith("cuda") else "no"
    if p not in ("no", "bf16", "fp16"):
        raise ValueError(f"trainer.precision must be auto, no (fp32), bf16 or fp16, got {precision!r}")
    return p


@dataclass
class Trainer:
    epochs: int = 10
    max_steps: int | None = None
    batch_size: int = 4  # images per micro-step
    grad_accum: int = 1
    lr: float = 1e-4
    weight_decay: float = 0.01
    warmup_steps: int = 0
    schedule: str = "cosine"
    clip_grad: float | None = 1.0
    precision: str = "auto"
    device: str = "auto"
    seed: int = 0
    log_every: int = 1
    eval_every_epochs: int = 0  # 0: evaluate only before and after training

    def __post_init__(self) -> None:
        self.device = resolve_device(self.device)
        self.precision = resolve_precision(self.precision, self.device)
        if int(self.batch_size) < 1 or int(self.grad_accum) < 1:
            raise ValueError("trainer.batch_size and trainer.grad_accum must be >= 1")
        from accelerate import Accelerator
        from accelerate.utils import set_seed

        set_seed(int(self.seed))
        self.accelerator = Accelerator(mixed_precision=self.precision, gradient_accumulation_steps=int(self.grad_accum),
                                       cpu=self.device == "cpu")
        self.history: list[dict[str, Any]] = []

    def setup(self, module) -> None:
        """Put the module's model on the device (before caching embeddings)."""
        module.net.to(self.accelerator.device)

    def total_steps(self, n_items: int) -> int:
        if self.max_steps is not None:
            return int(self.max_steps)
        per_epoch = math.ceil(n_items / int(self.batch_size) / int(self.grad_accum))
        return max(1, per_epoch * int(self.epochs))

    def fit(self, module, items: list, tracker: Any = None, log_path: Path | str | None = None,
            on_epoch_end: Callable[[int, int], dict | None] | None = None,
            progress: bool = False) -> list[dict[str, Any]]:
        """Train until ``total_steps`` optimizer steps. Returns the logged rows (also in ``log_path``, and on the
        ``tea.finetune`` logger at DEBUG: the app's finetune.log). ``progress``: a bar of the optimizer steps
        with the last logged loss."""
        import torch
        from tqdm import tqdm
        from tqdm.contrib.logging import logging_redirect_tqdm

        if not items:
            raise ValueError("no training views (no frame with a GT mask)")
        acc = self.accelerator
        total = self.total_steps(len(items))
        opt, sched = module.configure_optimizers(self.lr, self.weight_decay, total, self.warmup_steps, self.schedule)
        net, opt, sched = acc.prepare(module.net, opt, sched)
        module.net = net
        net.train()
        rng = np.random.default_rng(int(self.seed))
        log_f = open(log_path, "a", encoding="utf-8") if log_path else None
        step, epoch, seen, t0 = 0, 0, 0, time.perf_counter()
        bar = tqdm(total=total, desc="train", unit="step", file=sys.stderr, disable=not progress, dynamic_ncols=True)
        redirect = contextlib.ExitStack()
        if progress:  # log lines (the per-epoch evaluation) go above the bar instead of breaking it
            root = logging.getLogger()
            before = list(root.handlers)
            console = [h.level for h in before if isinstance(h, logging.StreamHandler)
                       and not isinstance(h, logging.FileHandler)]
            redirect.enter_context(logging_redirect_tqdm())
            for h in root.handlers:  # tqdm's stand-in drops the console's level: the DEBUG step lines are the log's
                if h not in before and console:
                    h.setLevel(console[0])
        try:
            while step < total:
                order = rng.permutation(len(items))
                for start in range(0, len(order), int(self.batch_size)):
                    batch = [items[i] for i in order[start : start + int(self.batch_size)]]
                    with acc.accumulate(net):
                        with acc.autocast():
                            parts = [module.training_step(it, rng, augment_seed=int(rng.integers(2**31))) for it in batch]
                        loss = torch.stack([p["loss"] for p in parts]).mean()
                        acc.backward(loss)
                        if acc.sync_gradients and self.clip_grad:
                            acc.clip_grad_norm_(module.trainable_parameters(), float(self.clip_grad))
                        opt.step()
                        sched.step()
                        opt.zero_grad(set_to_none=True)
                    seen += len(batch)
                    if not acc.sync_gradients:
                        continue
                    step += 1
                    if step % int(self.log_every) == 0 or step == total or step == 1:
                        row = {"step": step, "epoch": epoch, "loss": float(loss.detach()),
                               **{k: float(torch.stack([p[k] for p in parts]).mean()) for k in ("focal", "dice", "iou")},
                               "lr": float(sched.get_last_lr()[0]), "images": seen,
                               "images_per_s": seen / max(time.perf_counter() - t0, 1e-9)}
                        self.history.append(row)
                        if log_f:
                            log_f.write(json.dumps(row) + "\n")
                            log_f.flush()
                        log.debug("step %d/%d epoch %d: loss %.4f (focal %.4f dice %.4f iou %.4f) lr %.3g, %.1f images/s",
                                  step, total, epoch, row["loss"], row["focal"], row["dice"], row["iou"], row["lr"],
                                  row["images_per_s"])
                        bar.set_postfix(loss=f"{row['loss']:.4f}", refresh=False)
                        if tracker is not None and hasattr(tracker, "log_metrics"):
                            tracker.log_metrics({f"train/{k}": v for k, v in row.items() if k != "step"}, step=step)
                    bar.update(1)
                    if step >= total:
                        break
                epoch += 1
                if on_epoch_end is not None and self.eval_every_epochs and epoch % int(self.eval_every_epochs) == 0 \
                        and step < total:
                    net.eval()
                    extra = on_epoch_end(epoch, step) or {}
                    net.train()
                    if extra and tracker is not None and hasattr(tracker, "log_metrics"):
                        tracker.log_metrics({f"eval/{k}": v for k, v in extra.items()}, step=step)
        finally:
            bar.close()
            redirect.close()
            if log_f:
                log_f.close()
        net.eval()
        module.net = acc.unwrap_model(net)
        return self.history
