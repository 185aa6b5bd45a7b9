# accelerate: device placement, mixed precision, gradient accumulation; seeded.
epochs: 10
max_steps: null             # optimizer steps (null: epochs x views / (batch_size x grad_accum))
batch_size: 4               # images per micro-step
grad_accum: 1
lr: 1.0e-4
weight_decay: 0.01
warmup_steps: 0
schedule: cosine            # cosine | constant
clip_grad: 1.0
precision: auto             # auto: bf16 on cuda, fp32 on cpu | no | bf16 | fp16
device: auto                # auto: cuda when available
seed: ${seed}
log_every: 1
eval_every_epochs: 0        # > 0: held-out evaluation every N epochs (tracked); 0: before and after only
