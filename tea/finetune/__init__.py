"""Segmenter fine-tuning: a measured train -> evaluate -> run path for SAM 2.1 and the superpixel fallback.

Lightning-style split of roles:

- ``data``: frames with ground-truth instance masks (the synthetic generator's ``{ep}/gt/instances`` filtered by
  ground category and class, split by episode; or COCO instance JSON), aligned augmentations;
- ``prompts`` / ``losses``: prompt sampling from GT masks; focal + dice + IoU-MSE with best-of-three supervision;
- ``module``: ``Sam2FinetuneModule`` owns the model (loaded by ``tea.segment.sam2.load_sam2``), the frozen-encoder
  embedding cache, optional LoRA, the losses and the training step, and saves a transformers-layout checkpoint;
- ``trainer``: ``Trainer`` owns devices, precision, gradient accumulation, seeding, logging (through accelerate);
- ``metrics``: mIoU vs matched GT, object recall, zone traversability upper bound (pure numpy);
- ``superpixel_fit``: an Optuna search over the superpixel segmenter's thresholds against the same GT;
- ``app``: the Hydra app, console script ``tea-finetune`` (``python -m tea.finetune``).

Importing this package is light: torch, transformers, peft, optuna and pycocotools load on use.
"""
