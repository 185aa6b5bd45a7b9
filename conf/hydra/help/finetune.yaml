# `tea-finetune --help`: the fine-tuning app's own groups only (Hydra's $APP_CONFIG_GROUPS would list run.py's too,
# since both apps share conf/); docs/finetuning.md has the whole loop.
app_name: tea-finetune
header: |
  tea-finetune: fine-tune the segmenter TEA uses (SAM 2.1 on GT instance masks; or fit the superpixel thresholds).
  tea-finetune [group=option ...] [key=value ...]     (python -m tea.finetune is the same app)
footer: |
  Common commands:
    tea-finetune preset=smoke name=smoke                 the whole path on CPU with a tiny random SAM 2 (a minute)
    tea-finetune data.ground=sparse_plant                SAM 2.1 on the synthetic sparse-plant episodes
    tea-finetune data=coco data.train.annotations=FILE data.train.images=DIR   your own COCO-format masks
    tea-finetune model=superpixel                        fit the superpixel segmenter's thresholds (Optuna)
    tea-finetune eval_only=true model.path=checkpoints/NAME    evaluate a checkpoint on the held-out split
    python run.py segmenter=sam2 segmenter.model=checkpoints/NAME   use it in a run
  Docs: docs/finetuning.md.  Hydra's own flags: --hydra-help
template: |
  ${hydra.help.header}
  == Config groups (group=option) ==
    data       synthetic (GT instance masks of the synthetic split) | coco (a COCO JSON + images)
    model      sam2 (SAM 2.1, frozen cached encoder, optional LoRA) | superpixel (Optuna over its thresholds)
    trainer    default | tea
    preset     smoke (tiny random SAM 2, a few dozen CPU steps)
    tracker    none | wandb

  == Keys (key=value) ==
    name, out_dir      the checkpoint folder (checkpoints/<name>);  seed;  progress;  eval_only
    eval.*             held-out evaluation: tau_a, iou_thresh, zone, max_frames, examples, dtype, segmenter
    trainer.*          steps, lr, batch size, precision (see conf/finetune/trainer/)

  ${hydra.help.footer}
