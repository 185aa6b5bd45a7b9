"""Segmenter fine-tuning: a measured train -> evaluate -> run path for SAM 2.1 and the superpixel fallback.

Lightning-style roles: ``data`` (GT-instance frames, split by episode; augmentation), ``losses`` (prompt sampling,
focal + dice + IoU-MSE, best of three), ``module`` (``Sam2FinetuneModule``: the model, embedding cache, LoRA, the
step, the checkpoint), ``trainer`` (``Trainer``: devices, precision, accumulation, logging, via accelerate),
``metrics`` (mIoU, recall, zone upper bound), ``superpixel_fit`` (Optuna over the superpixel thresholds) and ``app``
(the Hydra app ``tea-finetune``). Importing it is light: torch, transformers, peft, optuna and pycocotools load
on use.
"""
