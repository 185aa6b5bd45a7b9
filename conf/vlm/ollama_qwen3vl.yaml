# Qwen3-VL-8B served by Ollama's OpenAI endpoint: the released TEA-AgriVLN code's local VLM (decider and classifier,
# config.yaml: decide.vlm_local / classifier.vlm_local).   ollama pull qwen3-vl:8b && ollama serve
# The released code calls Ollama's own chat API with the image files, think=False and temperature 1e-4 for the
# decider (the classifier with Ollama's default sampling); here the same model through the OpenAI endpoint.
_target_: tea.vlm.openai_backend.OpenAIChatModel
model: qwen3-vl:8b
base_url: ${oc.env:OLLAMA_BASE_URL,'http://127.0.0.1:11434/v1'}
api_key_env: null
name: ollama:${.model}
timeout_s: 300             # the first call loads the model
max_retries: 3
backoff_s: 2.0
backoff_max_s: 30.0
image_format: png          # drawn images lossless, as the released code's PNG files
source_bytes: true         # frames as their own file bytes (A2A: the JPEG)
jpeg_quality: 95
image_detail: null
max_tokens_field: max_tokens
batch_concurrency: 1       # Ollama serves one request at a time unless OLLAMA_NUM_PARALLEL is set
original_bytes: true
max_concurrency: 1
sampling: [temperature]    # the released decider sends temperature only
