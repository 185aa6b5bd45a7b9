# A local Hugging Face model through transformers. Default Qwen2.5-VL-7B-Instruct; any size by vlm.model=...
# Weights: checkpoints/<last part of model>/ first (e.g. checkpoints/Qwen2.5-VL-7B-Instruct), then the HF cache,
# then the hub only with allow_download: true (never with HF_HUB_OFFLINE=1). Loaded in pre-flight, once for all roles.
_target_: tea.vlm.hf.HFChatModel
model: Qwen/Qwen2.5-VL-7B-Instruct
checkpoints_dir: ${oc.env:TEA_CHECKPOINTS,checkpoints}
dtype: auto                # the checkpoint's (bfloat16 for Qwen2.5-VL); or bfloat16 | float16 | float32
device_map: auto           # accelerate placement over the visible GPUs (CPU if none)
attn_implementation: sdpa  # or flash_attention_2 when installed
batch_size: 8              # most requests per generate() call: the scheduler batches all episodes' calls up to it
max_wait_ms: 50            # longest a partial batch is held back for more episodes' requests (docs/scaling.md)
batching: null             # null: on for this local backend; false: off (each call generates alone)
min_pixels: null           # null keeps the processor's
max_pixels: 401408         # 512 * 28 * 28: a 640x360 frame keeps its resolution (~300 visual tokens)
trust_remote_code: false
allow_download: false      # true: fetch from the hub when no local weights (never silently)
revision: null             # hub branch / tag / commit (part of the reply-cache key)
