# GPT-4.1 through the OpenAI API: the paper's planner LLM (STL). Key from $OPENAI_API_KEY.
_target_: tea.vlm.openai_backend.OpenAIChatModel
model: gpt-4.1
base_url: null
api_key_env: OPENAI_API_KEY
timeout_s: 60
max_retries: 5
backoff_s: 1.0
backoff_max_s: 30.0
image_format: png          # drawn images (overlays, the map) lossless, as the released code's PNG files
source_bytes: true         # frames as their own file bytes (A2A: the JPEG), as the released code sends them
jpeg_quality: 95
image_detail: high         # the released code sends detail "high" with every image
max_tokens_field: max_tokens
batch_concurrency: 4
original_bytes: true
max_concurrency: 16
sampling: []                 # sent sampling fields: the released planner sends none (the API defaults)
