# Segmenter fine-tuning: tea-finetune [overrides] (or python -m tea.finetune)   (docs/finetuning.md)
# Its own config groups live in conf/finetune/ (data, model, trainer, preset); tracker is run.py's group.
defaults:
  - _self_
  - data: synthetic
  - model: sam2
  - trainer: default
  - tracker: none
  - optional preset: null      # preset=smoke: tiny random SAM 2, a few dozen CPU steps
  - override hydra/job_logging: finetune   # plain console lines; finetune.log in the checkpoint folder
  - override hydra/help: finetune         # --help lists this app's groups only

name: ${hydra:runtime.choices.model}-${hydra:runtime.choices.data}-${data.ground}
checkpoints_dir: ${oc.env:TEA_CHECKPOINTS,checkpoints}
out_dir: ${checkpoints_dir}/${name}   # the checkpoint folder (multirun: one subfolder per override set)
eval_only: false      # true: evaluate model.path on the held-out split, write eval.json, no training
seed: 0
progress: true

eval:                 # held-out evaluation with the automatic mask generator the segmenter really uses
  tau_a: 0.02         # GT instances of at least tau_a of the image are scored (TEA's area filter)
  iou_thresh: 0.5     # a GT instance is found when some mask reaches this IoU
  zone: {t_z: 0.32, b_z: 0.4, h_z: 0.1}   # the alarming zone of the zone traversability upper bound
  max_frames: null    # cap on held-out frames
  examples: 4         # example images (GT | predicted) written to examples/ and sent to the tracker
  dtype: auto         # segmenter dtype at evaluation (auto: bf16 on cuda, fp32 on cpu)
  segmenter: {}       # overrides of the sam2 segmenter's generator settings (points_per_side, pred_iou_thresh...)

hydra:
  output_subdir: null
  job:
    name: finetune
    chdir: false
    config:
      override_dirname:
        exclude_keys: [name, progress, eval_only, checkpoints_dir, out_dir, data.root_dir, eval.examples]
  run:
    dir: ${out_dir}
  sweep:
    dir: ${out_dir}
    subdir: ${hydra:job.override_dirname}
