"""The superpixel fallback learns too (docs/finetuning.md): an Optuna (TPE) search over ``SuperpixelSegmenter``'s
merge thresholds and SLIC region size on the training episodes, scored by ``tea.finetune.metrics`` like SAM 2; the
best parameters are written as a full segmenter config (``<out>/conf/segmenter/<name>.yaml``) that the segmenter
loads through its ordinary constructor arguments.
"""

from __future__ import annotations

import logging
import warnings
from pathlib import Path
from typing import Any

from omegaconf import OmegaConf

from tea.finetune.metrics import evaluate_segmenter
from tea.segment.superpixel import SuperpixelSegmenter

# parameter -> (kind, low, high[, log]); the search space of conf/finetune/model/superpixel.yaml
DEFAULT_SPACE: dict[str, list] = {
    "merge_threshold": ["float", 4.0, 30.0],
    "texture_weight": ["float", 0.0, 2.0],
    "region_size": ["int", 8, 24],
    "min_region_frac": ["float", 0.001, 0.02, "log"],
}
OBJECTIVES = ("miou", "recall", "zone_accuracy")


def suggest(trial, space: dict[str, list]) -> dict[str, Any]:
    out = {}
    for name, spec in space.items():
        kind, lo, hi = spec[0], spec[1], spec[2]
        log = len(spec) > 3 and spec[3] == "log"
        if kind == "float":
            out[name] = trial.suggest_float(name, float(lo), float(hi), log=log)
        elif kind == "int":
            out[name] = trial.suggest_int(name, int(lo), int(hi), log=log)
        elif kind == "categorical":
            out[name] = trial.suggest_categorical(name, list(spec[1:]))
        else:
            raise ValueError(f"model.space.{name}: kind must be float, int or categorical, got {kind!r}")
    return out


def fit_superpixel(train_samples: list, base_params: dict[str, Any], space: dict[str, list] | None = None,
                   n_trials: int = 30, objective: str = "miou", seed: int = 0, tau_a: float = 0.02,
                   iou_thresh: float = 0.5, zone_params: dict | None = None, timeout_s: float | None = None):
    """Returns (best params merged over ``base_params``, the optuna study)."""
    logging.getLogger("alembic").setLevel(logging.WARNING)  # optuna's storage import logs "setup plugin" x7
    import optuna

    if objective not in OBJECTIVES:
        raise ValueError(f"model.objective must be one of {OBJECTIVES}, got {objective!r}")
    space = dict(space or DEFAULT_SPACE)
    unknown = set(space) - set(base_params)
    if unknown:
        raise ValueError(f"model.space: {sorted(unknown)} are not SuperpixelSegmenter arguments")

    def run(trial) -> float:
        params = {**base_params, **suggest(trial, space)}
        rep, _ = evaluate_segmenter(SuperpixelSegmenter(**params), train_samples, tau_a, iou_thresh, zone_params)
        for k in OBJECTIVES:
            if rep.get(k) is not None:
                trial.set_user_attr(k, rep[k])
        return float(rep[objective] or 0.0)

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(direction="maximize", sampler=optuna.samplers.TPESampler(seed=int(seed)))
    # the current defaults are the first trial: the fit can only match or beat them on the training frames
    with warnings.catch_warnings():  # enqueue_trial is stable in practice but still flagged experimental
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        study.enqueue_trial({k: base_params[k] for k in space})
    study.optimize(run, n_trials=int(n_trials), timeout=timeout_s)
    return {**base_params, **study.best_params}, study


def write_segmenter_config(path: Path | str, params: dict[str, Any], header: str) -> Path:
    """A complete segmenter config (``_target_`` + every argument) for the superpixel segmenter."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    body = {"_target_": "tea.segment.superpixel.SuperpixelSegmenter", **params}
    text = "".join(f"# {line}\n" for line in header.splitlines()) + OmegaConf.to_yaml(OmegaConf.create(body))
    path.write_text(text, encoding="utf-8")
    return path
