# SAM 2.1 (transformers Sam2Model), loaded by tea.segment.sam2.load_sam2 as segmenter=sam2 loads it.
kind: sam2
path: facebook/sam2.1-hiera-large   # hub id (looked up in ${checkpoints_dir}/<last part>) or a folder
checkpoints_dir: ${checkpoints_dir}
init: pretrained            # pretrained | tiny_random (tiny random SAM 2: smoke run) | random_arch (speed checks)
tiny_image_size: 256
arch: tiny                  # random_arch: the real hiera-tiny | large architecture with random weights
allow_download: false
dtype: float32              # weights while training (bf16 autocast on GPU via trainer.precision)
freeze_encoder: true        # frozen image encoder: embeddings computed once per view, cached for every epoch
train_modules: [mask_decoder, prompt_encoder]
cache_embeddings: true      # false: the frozen encoder runs every step (only to measure what the cache saves)
cache_dtype: auto           # auto: bfloat16 on cuda, float32 on cpu
lora:                       # r > 0: peft LoRA adapters on the image encoder (merged into the weights on save)
  r: 0
  alpha: 16
  dropout: 0.0
  target_modules: [qkv]     # Hiera attention projections
prompts:                    # sampled from GT masks, several per image per step
  per_image: 8
  points_per_prompt: 1
  box_prob: 0.5             # probability that an image's prompts also carry the GT box
  box_jitter: 0.1           # box sides moved by up to this fraction of the box size
  point_jitter_px: 0.0
multimask_output: true      # three masks per prompt, the best of three supervised (as SAM)
loss:                       # SAM: focal 20 : dice 1, plus MSE on the predicted IoU
  focal: 20.0
  dice: 1.0
  iou: 1.0
  focal_alpha: 0.25
  focal_gamma: 2.0
  supervise_all_iou: false
