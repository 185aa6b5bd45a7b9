"""``tea-finetune`` (``python -m tea.finetune``): fine-tune SAM 2 (``model=sam2``) or fit the superpixel segmenter
(``model=superpixel``) on GT instance masks, evaluate before / after on held-out episodes, write the checkpoint.

Everything goes into ``${checkpoints_dir}/${name}`` (multirun: one subfolder per override set), nothing outside it:
the files are docs/finetuning.md's ("The checkpoint", "The superpixel fallback learns too"). A config mistake stops
the run before any training with one line and exit code 2.
"""

from __future__ import annotations

import logging
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import OmegaConf

from tea.core import secrets
from tea.core.errors import FatalError, require_extra
from tea.core.jsonio import atomic_write_json
from tea.core.secrets import redact
from tea.finetune.data import (
    DatasetError,
    check_samples,
    coco_samples,
    split_by_episode,
    synthetic_episodes,
    synthetic_samples,
)
from tea.finetune.metrics import evaluate_segmenter
from tea.finetune.module import Sam2FinetuneModule
from tea.finetune.superpixel_fit import fit_superpixel, write_segmenter_config
from tea.finetune.trainer import Trainer
from tea.runtime.config import printed_static_help
from tea.runtime.settings import conf_dir
from tea.segment.sam2 import (
    LoadedSam2,
    Sam2Segmenter,
    Sam2WeightsNotFound,
    load_sam2,
    resolve_device,
    resolve_dtype,
    resolve_sam2_weights,
    save_tiny_random_sam2,
)
from tea.segment.superpixel import SuperpixelSegmenter

log = logging.getLogger("tea.finetune")

METRIC_ROWS = ("miou", "recall", "zone_accuracy", "overall_accuracy", "gt_instances", "frames", "masks_per_frame",
               "seconds_per_frame")


class ConfigError(ValueError):
    """A user's configuration mistake: reported in one line, exit code 2."""


# --------------------------------------------------------------------------- data


def load_split(cfg) -> dict[str, Any]:
    """{"train": [Sample], "heldout": [Sample], "train_ids", "heldout_ids", "source"} for ``cfg.data``."""
    from hydra.utils import instantiate

    d = cfg.data
    source = str(d.source)
    fixed = None if d.heldout_ids is None else list(d.heldout_ids)
    if source == "synthetic":
        root = Path(str(d.root_dir)) if d.get("root_dir") else Path(str(instantiate(d.root)))
        eps = synthetic_episodes(root, None if d.ground in (None, "all") else d.ground)
        train_ids, held_ids = split_by_episode([p.name for p in eps], d.heldout_fraction, d.split_seed, fixed)
        by_id = {p.name: p for p in eps}
        kw = dict(classes=None if d.classes is None else list(d.classes), exclude_classes=list(d.exclude_classes or []),
                  frame_stride=d.frame_stride, max_frames_per_episode=d.max_frames_per_episode,
                  min_area_px=d.min_area_px, robot=d.robot)
        train = synthetic_samples([by_id[i] for i in train_ids], **kw)
        held = synthetic_samples([by_id[i] for i in held_ids], **kw)
        where = str(root)
    elif source == "coco":
        require_extra("tea-finetune data=coco", "finetune", "pycocotools")
        if not d.train.annotations or not d.train.images:
            raise ConfigError("data=coco needs data.train.annotations=FILE.json and data.train.images=FOLDER")
        cats = None if d.categories is None else list(d.categories)
        samples = coco_samples(d.train.annotations, d.train.images, cats, d.min_area_px)
        if d.heldout.annotations:
            held = coco_samples(d.heldout.annotations, d.heldout.images or d.train.images, cats, d.min_area_px)
            train = samples
            train_ids = sorted({s.episode_id for s in train})
            held_ids = sorted({s.episode_id for s in held})
        else:
            train_ids, held_ids = split_by_episode([s.episode_id for s in samples], d.heldout_fraction, d.split_seed,
                                                   fixed)
            train = [s for s in samples if s.episode_id in set(train_ids)]
            held = [s for s in samples if s.episode_id in set(held_ids)]
        where = str(d.train.annotations)
    else:
        raise ConfigError(f"data.source must be synthetic or coco, got {source!r}")
    if set(train_ids) & set(held_ids):
        raise DatasetError(f"{where}: episodes {sorted(set(train_ids) & set(held_ids))} are in both splits")
    check_samples(train, "training", where)
    check_samples(held, "held-out", where)
    if cfg.eval.max_frames is not None:
        held = held[: int(cfg.eval.max_frames)]
    return {"train": train, "heldout": held, "train_ids": train_ids, "heldout_ids": held_ids, "source": where}


# --------------------------------------------------------------------------- reporting


def metrics_table(cols: dict[str, dict[str, Any]]) -> str:
    def cell(v) -> str:
        return f"{'-':>12}" if v is None else (f"{v:>12d}" if isinstance(v, int) else f"{v:>12.4f}")

    lines = [f"{'metric':<20}" + "".join(f"{n:>12}" for n in cols)]
    lines += [f"{k:<20}" + "".join(cell(c.get(k)) for c in cols.values()) for k in METRIC_ROWS]
    return "\n".join(lines)


def example_image(sample, pred: np.ndarray, max_masks: int = 64) -> np.ndarray:
    """GT instances | predicted masks, each in random colours over the dimmed frame (BGR)."""
    rng = np.random.default_rng(0)

    def paint(masks):
        out = (sample.image.astype(np.float32) * 0.4)
        for m in masks[:max_masks]:
            out[m] = out[m] * 0.3 + rng.integers(60, 255, 3) * 0.7
        return out.astype(np.uint8)

    return np.concatenate([paint(sample.masks), np.full((sample.shape[0], 4, 3), 255, np.uint8), paint(pred)], 1)


def save_examples(folder: Path, tag: str, kept: list, tracker: Any, step: int | None = None) -> None:
    import cv2

    folder.mkdir(parents=True, exist_ok=True)
    images = {}
    for s, pred in kept:
        img = example_image(s, pred)
        name = f"{tag}_{s.episode_id}_{Path(s.frame).stem}".replace("'", "_")
        cv2.imwrite(str(folder / f"{name}.png"), img)
        images[f"examples/{name}"] = img
    if images and tracker is not None and hasattr(tracker, "log_images"):
        tracker.log_images(images, step=step)


def split_info(split: dict[str, Any]) -> dict[str, Any]:
    """The split as metrics.json records it: episode ids and frame counts of each side."""
    return {"train": split["train_ids"], "heldout": split["heldout_ids"], "train_frames": len(split["train"]),
            "heldout_frames": len(split["heldout"])}


def redacted(cfg) -> dict:
    return redact(OmegaConf.to_container(cfg, resolve=True))


# --------------------------------------------------------------------------- sam2


def _sam2_segmenter(cfg, model_path: str, loaded=None):
    seg = Sam2Segmenter(model=model_path, checkpoints_dir=cfg.model.checkpoints_dir,
                        device=cfg.trainer.device, dtype=cfg.eval.dtype, **dict(cfg.eval.segmenter or {}))
    if loaded is not None:
        seg._loaded = loaded  # evaluate the in-memory model (per-epoch evaluation)
    return seg


def _evaluate(cfg, seg, samples, examples: int = 0):
    zone = {k: float(v) for k, v in cfg.eval.zone.items()}
    return evaluate_segmenter(seg, samples, cfg.eval.tau_a, cfg.eval.iou_thresh, zone, keep_masks=examples)


def _initial_model(cfg, tmp: Path) -> str:
    """The model to start from: a hub id / folder, or (``model.init=tiny_random``) a tiny random SAM 2 in ``tmp``."""
    if str(cfg.model.init) == "tiny_random":
        return str(save_tiny_random_sam2(tmp / "tiny-random-sam2", int(cfg.model.tiny_image_size), int(cfg.seed)))
    if str(cfg.model.init) == "random_arch":
        return str(save_random_arch_sam2(tmp / f"random-{cfg.model.arch}", str(cfg.model.arch), int(cfg.seed)))
    return str(cfg.model.path)


# SAM 2.1 image-encoder architectures (Hiera), for speed measurements with random weights (nothing downloaded)
ARCHS = {
    "tiny": dict(hidden_size=96, num_attention_heads=1, blocks_per_stage=[1, 2, 7, 2],
                 embed_dim_per_stage=[96, 192, 384, 768], num_attention_heads_per_stage=[1, 2, 4, 8],
                 window_size_per_stage=[8, 4, 14, 7], global_attention_blocks=[5, 7, 9]),
    "large": dict(hidden_size=144, num_attention_heads=2, blocks_per_stage=[2, 6, 36, 4],
                  embed_dim_per_stage=[144, 288, 576, 1152], num_attention_heads_per_stage=[2, 4, 8, 16],
                  window_size_per_stage=[8, 4, 16, 8], global_attention_blocks=[23, 33, 43]),
}


def save_random_arch_sam2(folder: Path, arch: str, seed: int = 0) -> Path:
    """A randomly initialised SAM 2.1 with the real hiera-``arch`` architecture (1024 px), saved in transformers
    layout: the speed of training / evaluation without weights. Its masks are meaningless."""
    import torch
    from transformers import Sam2Config, Sam2ImageProcessor, Sam2Model, Sam2Processor

    bb = ARCHS[arch]
    cfg = Sam2Config(vision_config=dict(model_type="sam2_vision_model",
                                        backbone_config=dict(model_type="sam2_hiera_det_model", **bb),
                                        backbone_channel_list=list(reversed(bb["embed_dim_per_stage"]))))
    torch.manual_seed(seed)
    Sam2Model(cfg).eval().save_pretrained(folder)
    Sam2Processor(image_processor=Sam2ImageProcessor()).save_pretrained(folder)
    return folder


def run_sam2(cfg, out: Path, tracker) -> dict[str, Any]:
    require_extra("tea-finetune model=sam2", "finetune", "torch", "transformers", "accelerate",
                  *(["peft"] if int((cfg.model.get("lora") or {}).get("r") or 0) > 0 else []))
    import torch

    init = str(cfg.model.init)
    if init not in ("pretrained", "tiny_random", "random_arch"):
        raise ConfigError(f"model.init must be pretrained, tiny_random or random_arch, got {init!r}")
    if init == "random_arch" and str(cfg.model.arch) not in ARCHS:
        raise ConfigError(f"model.arch must be one of {sorted(ARCHS)}, got {cfg.model.arch!r}")
    if init == "pretrained":
        if not cfg.model.path:
            raise ConfigError("model.path is empty: name a SAM 2.1 model (facebook/sam2.1-hiera-large) or a folder")
        resolve_sam2_weights(str(cfg.model.path), cfg.model.checkpoints_dir)  # missing weights stop the run here
    split = load_split(cfg)
    with tempfile.TemporaryDirectory(prefix="tea-ft-") as tmpd:
        start_model = _initial_model(cfg, Path(tmpd))
        log.info(f"data: {split['source']}: train episodes {split['train_ids']} ({len(split['train'])} frames), "
              f"held-out {split['heldout_ids']} ({len(split['heldout'])} frames)")
        n_ex = int(cfg.eval.examples)
        seg_before = _sam2_segmenter(cfg, start_model)
        before, kept = _evaluate(cfg, seg_before, split["heldout"], n_ex)
        save_examples(out / "examples", "before" if not cfg.eval_only else "eval", kept, tracker)
        result: dict[str, Any] = {"model": str(cfg.model.path) if init == "pretrained" else
                                  ("tiny_random" if init == "tiny_random" else f"random {cfg.model.arch}"),
                                  "split": split_info(split)}
        if cfg.eval_only:
            result["eval"] = before
            log.info("%s", metrics_table({"eval": before}))
            return result
        del seg_before

        device = resolve_device(cfg.trainer.device)
        loaded = load_sam2(start_model, cfg.model.checkpoints_dir, device, cfg.model.dtype,
                           bool(cfg.model.allow_download))
        m = cfg.model
        aug = dict(cfg.data.augment) if cfg.data.augment else None
        if aug and "scale" in aug:
            aug["scale"] = tuple(aug["scale"])
        module = Sam2FinetuneModule(loaded, freeze_encoder=m.freeze_encoder, train_modules=list(m.train_modules),
                                    lora=dict(m.lora), prompts=dict(m.prompts), loss=dict(m.loss),
                                    multimask_output=m.multimask_output,
                                    cache_dtype=resolve_dtype(m.cache_dtype, device), views_per_frame=cfg.data.views_per_frame,
                                    augment=aug, cache_embeddings=m.cache_embeddings)
        trainer = Trainer(**dict(cfg.trainer))
        trainer.setup(module)
        t0 = time.perf_counter()
        items = module.build_items(split["train"], seed=int(cfg.seed), autocast=trainer.accelerator.autocast,
                                   progress=bool(cfg.progress))
        cache_s = time.perf_counter() - t0
        counts = module.parameter_counts()
        log.info(f"model: {counts['trainable']:,} of {counts['total']:,} parameters trained; "
              f"{len(items)} training views ({'cached embeddings' if module.uses_cache else 'encoder in the loop'}, "
              f"{cache_s:.1f}s to cache); {trainer.total_steps(len(items))} steps on {trainer.device} "
              f"(precision {trainer.precision})")

        def on_epoch_end(epoch: int, step: int) -> dict:
            lm = LoadedSam2(module.merged_model(), module.processor, Path(start_model), device,
                            resolve_dtype(cfg.model.dtype, device))
            rep, _ = _evaluate(cfg, _sam2_segmenter(cfg, start_model, lm), split["heldout"], 0)
            log.info(f"epoch {epoch} step {step}: held-out miou {rep['miou']}, recall {rep['recall']}")
            return {k: v for k, v in rep.items() if isinstance(v, (int, float))} | {"epoch": epoch}

        t1 = time.perf_counter()
        history = trainer.fit(module, items, tracker, out / "train_log.jsonl", on_epoch_end, progress=bool(cfg.progress))
        train_s = time.perf_counter() - t1
        module.save(out)
        module.net = module.loaded = loaded = None  # free the training copy before the checkpoint is loaded back
        if device.startswith("cuda"):
            torch.cuda.empty_cache()
        after, kept = _evaluate(cfg, _sam2_segmenter(cfg, str(out.resolve())), split["heldout"], n_ex)
        save_examples(out / "examples", "after", kept, tracker, step=history[-1]["step"] if history else None)
        result.update({
            "before": before, "after": after,
            "loss": {"first": history[0]["loss"], "last": history[-1]["loss"], "first_step": history[0]["step"],
                     "last_step": history[-1]["step"]},
            "train": {"steps": history[-1]["step"], "views": len(items), "seconds": train_s, "cache_seconds": cache_s,
                      "images_per_s": history[-1]["images"] / max(train_s, 1e-9), "device": trainer.device,
                      "precision": trainer.precision, "cached_encoder": items[0].embeddings is not None,
                      "parameters": counts},
        })
        log.info("%s", metrics_table({"before": before, "after": after}))
        log.info(f"loss: first {result['loss']['first']:.4f} -> last {result['loss']['last']:.4f} "
              f"({result['train']['steps']} steps, {train_s:.1f}s)")
        return result


# --------------------------------------------------------------------------- superpixel


def run_superpixel(cfg, out: Path, tracker) -> dict[str, Any]:
    require_extra("tea-finetune model=superpixel", "finetune", "optuna")
    m = cfg.model
    base_path = Path(str(m.base_config))
    if not base_path.is_file() and not base_path.is_absolute() and base_path.parts[:1] == ("conf",):
        base_path = conf_dir().joinpath(*base_path.parts[1:])  # run.py's configs, from any folder
    if not base_path.is_file():
        raise ConfigError(f"model.base_config: {base_path} not found (the superpixel segmenter config to start from)")
    base = OmegaConf.to_container(OmegaConf.load(base_path), resolve=True)
    base.pop("_target_", None)
    option = Path(str(cfg.name)).name
    if option in ("sam2", "superpixel", "zone"):  # the built-in config would win over the fitted one
        raise ConfigError(f"name={option} is a built-in segmenter's name; give the fitted segmenter another name")
    split = load_split(cfg)
    log.info(f"data: {split['source']}: fit on {split['train_ids']} ({len(split['train'])} frames), "
          f"score on {split['heldout_ids']} ({len(split['heldout'])} frames)")
    n_ex = int(cfg.eval.examples)
    before, kept = _evaluate(cfg, SuperpixelSegmenter(**base), split["heldout"], n_ex)
    save_examples(out / "examples", "before", kept, tracker)
    if cfg.eval_only:
        log.info("%s", metrics_table({"eval": before}))
        return {"model": str(base_path), "eval": before}
    zone = {k: float(v) for k, v in cfg.eval.zone.items()}
    t0 = time.perf_counter()
    best, study = fit_superpixel(split["train"], base, OmegaConf.to_container(m.space, resolve=True), m.n_trials,
                                 m.objective, int(cfg.seed), cfg.eval.tau_a, cfg.eval.iou_thresh, zone, m.timeout_s)
    fit_s = time.perf_counter() - t0
    for t in study.trials:
        if tracker is not None and hasattr(tracker, "log_metrics") and t.value is not None:
            tracker.log_metrics({"fit/objective": t.value, **{f"fit/{k}": v for k, v in t.params.items()}}, step=t.number)
    after, kept = _evaluate(cfg, SuperpixelSegmenter(**best), split["heldout"], n_ex)
    save_examples(out / "examples", "after", kept, tracker)
    header = (f"Superpixel segmenter fitted by tea-finetune model=superpixel name={cfg.name}\n"
              f"objective {m.objective} on {split['train_ids']}: {study.best_value:.4f} ({len(study.trials)} trials); "
              f"held-out {m.objective}: {before.get(m.objective)} -> {after.get(m.objective)}")
    write_segmenter_config(out / "segmenter.yaml", best, header)
    written = str(write_segmenter_config(out / "conf" / "segmenter" / f"{option}.yaml", best, header))
    log.info(f"fitted segmenter config: {written}")
    log.info(f"use it: {use_command(out, option)}")
    log.info("%s", metrics_table({"before": before, "after": after}))
    return {"model": "superpixel", "before": before, "after": after,
            "fit": {"objective": str(m.objective), "best_train": study.best_value, "trials": len(study.trials),
                    "seconds": fit_s, "params": {k: best[k] for k in m.space}, "segmenter_config": written},
            "split": split_info(split)}


# --------------------------------------------------------------------------- entry point


def _shown(path: Path) -> str:
    rel = os.path.relpath(path)
    return rel if not rel.startswith("..") else str(path.resolve())


def use_command(out: Path, option: str) -> str:
    """The run.py command that uses a fitted superpixel segmenter: its folder's conf/ joins Hydra's search path, so
    ``segmenter=<option>`` is found there (the checkout's conf/ is never written)."""
    conf = Path(_shown(out / "conf"))
    return f"python run.py 'hydra.searchpath=[file://{conf.as_posix()}]' segmenter={option}"


def output_dir(cfg) -> Path:
    try:
        from hydra.core.hydra_config import HydraConfig

        return Path(HydraConfig.get().runtime.output_dir)
    except ValueError:  # called without Hydra (tests)
        return Path(str(cfg.out_dir))


def main(cfg) -> dict[str, Any]:
    """Run the configured job; returns the metrics dict (also written to metrics.json / eval.json)."""
    from hydra.utils import instantiate

    try:  # transformers' per-shard progress bars would bury the report
        from transformers.utils import logging as hf_logging

        hf_logging.disable_progress_bar()
    except ImportError:  # the hf extra is not installed (model=superpixel)
        pass
    out = output_dir(cfg)
    out.mkdir(parents=True, exist_ok=True)
    kind = str(cfg.model.kind)
    if kind not in ("sam2", "superpixel"):
        raise ConfigError(f"model.kind must be sam2 or superpixel, got {kind!r}")
    (out / "finetune_config.yaml").write_text(OmegaConf.to_yaml(OmegaConf.create(redacted(cfg))), encoding="utf-8")
    tracker = instantiate(cfg.tracker)
    tracker.start(str(cfg.name), redacted(cfg))
    try:
        result = (run_sam2 if kind == "sam2" else run_superpixel)(cfg, out, tracker)
        if hasattr(tracker, "log_metrics"):
            tracker.log_metrics({f"{part}/{k}": v for part in ("before", "after", "eval")
                                 for k, v in (result.get(part) or {}).items() if isinstance(v, (int, float))})
    finally:
        tracker.finish()
    result["name"] = str(cfg.name)
    atomic_write_json(out / ("eval.json" if cfg.eval_only else "metrics.json"), result)
    log.info(f"wrote {out / ('eval.json' if cfg.eval_only else 'metrics.json')}")
    if kind == "sam2" and not cfg.eval_only:
        held = result["split"]["heldout"]
        log.info(f"use it: python run.py segmenter=sam2 segmenter.model={_shown(out)} dataset.ids='[{','.join(held)}]'")
    return result


def cli() -> None:
    """Console script ``tea-finetune`` (also ``python -m tea.finetune``): the Hydra app of ``conf/finetune.yaml``."""
    import hydra

    secrets.install()
    conf = conf_dir()  # run.py's (finetune.yaml, conf/finetune/ and the shared groups)
    if printed_static_help(str(conf), "finetune"):
        return
    # the app's own groups (data, model, trainer, preset) live in conf/finetune/, out of run.py's composition
    sys.argv[1:1] = ["--config-dir", str(conf / "finetune")]
    hydra.main(version_base=None, config_path=str(conf), config_name="finetune")(hydra_main)()


def hydra_main(cfg) -> float | None:
    """Hydra wrapper: config and data mistakes exit 2 with one line; returns the after-miou (for sweepers)."""
    try:
        res = main(cfg)
    except (ConfigError, DatasetError, Sam2WeightsNotFound, FatalError) as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
    part = res.get("after") or res.get("eval") or {}
    return part.get("miou")
