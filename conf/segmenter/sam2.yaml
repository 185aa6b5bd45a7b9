# SAM 2.1 (transformers Sam2Model) + our automatic mask generator. The paper's segmenter (SAM2.1-large).
# Weights: ${checkpoints_dir}/<last part of model> (e.g. checkpoints/sam2.1-hiera-large), else the HF cache.
# Sizes: facebook/sam2.1-hiera-tiny | -small | -base-plus | -large. points_per_side, pred_iou_thresh and box_nms_thresh
# are the released TEA-AgriVLN code's (SAM2/segmenter.py, config.yaml: segmenter; SAM's own: 32, 0.8, 0.7); the rest
# are SAM2's automatic-generation defaults, which the released code leaves as they are.
_target_: tea.segment.sam2.Sam2Segmenter
model: facebook/sam2.1-hiera-large
checkpoints_dir: ${oc.env:TEA_CHECKPOINTS,checkpoints}
device: auto            # cuda when available, else cpu
dtype: auto             # auto = bfloat16 on cuda, float32 on cpu; or float32 | bfloat16 | float16
allow_download: false   # true: fetch from the hub when no local weights (never silently)
points_per_side: 96      # released (SAM default 32); ~9x the decoder work of 32
points_per_batch: 64
pred_iou_thresh: 0.5      # released (SAM default 0.8)
stability_score_thresh: 0.95
stability_score_offset: 1.0
mask_threshold: 0.0
box_nms_thresh: 0.9       # released (SAM default 0.7)
crop_n_layers: 0
crop_nms_thresh: 0.7
crop_overlap_ratio: 0.3413333333333333   # 512 / 1500
crop_n_points_downscale_factor: 1
min_mask_region_area: 0
multimask_output: true
max_masks: null
encoder_batch_size: 8     # image-encoder calls of episodes segmenting at once share one batch (1: off)
encoder_max_wait_ms: 5.0  # longest a frame waits for others to join its encoder batch
