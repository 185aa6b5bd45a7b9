# Qwen2.5-VL-32B served by Ollama's OpenAI endpoint (the AgriVLN code's open-model setting).
#   ollama pull qwen2.5vl:32b && ollama serve
_target_: tea.vlm.openai_backend.OpenAIChatModel
model: qwen2.5vl:32b
base_url: ${oc.env:OLLAMA_BASE_URL,'http://127.0.0.1:11434/v1'}
api_key_env: null
name: ollama:${.model}
timeout_s: 300             # a 32B model on one GPU is slow, and the first call loads it
max_retries: 3
backoff_s: 2.0
backoff_max_s: 30.0
image_format: png
jpeg_quality: 95
image_detail: null
max_tokens_field: max_tokens
batch_concurrency: 1       # Ollama serves one request at a time unless OLLAMA_NUM_PARALLEL is set
original_bytes: true
max_concurrency: 1         # requests in flight (raise with OLLAMA_NUM_PARALLEL)
