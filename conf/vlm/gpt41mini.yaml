# GPT-4.1-mini through the OpenAI API: the paper's VLM (decision-maker and TEA classifier).
# The key is read from the environment variable named here; it is never written in a config.
_target_: tea.vlm.openai_backend.OpenAIChatModel
model: gpt-4.1-mini
base_url: null             # null = https://api.openai.com/v1
api_key_env: OPENAI_API_KEY
timeout_s: 60
max_retries: 5             # then InfrastructureError (counted apart from wrong answers)
backoff_s: 1.0             # retry n waits min(backoff_max_s, backoff_s * 2^(n-1)), plus jitter
backoff_max_s: 30.0
image_format: png          # drawn images (overlays, the map) lossless, as the released code's PNG files
source_bytes: true         # frames as their own file bytes (A2A: the JPEG), as the released code sends them
jpeg_quality: 95
image_detail: high         # the released code sends detail "high" with every image
max_tokens_field: max_tokens
batch_concurrency: 4       # parallel requests inside one chat_batch
original_bytes: true       # an unmodified A2A frame goes as its own JPEG bytes when image_format is jpeg
max_concurrency: 16        # requests in flight, shared by every role and episode; 429/503 slow the whole pool
sampling: [temperature]    # sent sampling fields: the released code sends temperature (1e-4) only, no max_tokens
