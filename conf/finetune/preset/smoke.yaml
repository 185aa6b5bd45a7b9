# @package _global_
# A tiny randomly initialised SAM 2 trained a few dozen steps on CPU (< 3 min): the whole path, no weights.
model:
  init: tiny_random
  path: null
data:
  root:
    scenes: [forest, mountain]   # a small split (4 episodes; 2 sparse-plant)
  max_frames_per_episode: 3
  views_per_frame: 2
trainer:
  max_steps: 30
  batch_size: 2
  lr: 3.0e-3
  device: cpu
  log_every: 5
eval:
  max_frames: 3
  examples: 2
  dtype: float32
  segmenter:                 # random weights predict IoU ~0.5: SAM's 0.8 / 0.95 filters would drop every mask
    points_per_side: 8
    pred_iou_thresh: 0.0
    stability_score_thresh: 0.0
    box_nms_thresh: 0.7
