# DeepSeek-R1-32B served by Ollama's OpenAI endpoint (the local planner of the AgriVLN and the released TEA-AgriVLN code,
# config.yaml: subtask_list.llm_local; the released code sends it no sampling fields).
#   ollama pull deepseek-r1:32b && ollama serve
# R1 thinks aloud before answering: give it room (generation.max_tokens) and a generous timeout.
_target_: tea.vlm.openai_backend.OpenAIChatModel
model: deepseek-r1:32b
base_url: ${oc.env:OLLAMA_BASE_URL,'http://127.0.0.1:11434/v1'}
api_key_env: null
name: ollama:${.model}
timeout_s: 600
max_retries: 3
backoff_s: 2.0
backoff_max_s: 30.0
image_format: png
jpeg_quality: 95
image_detail: null
max_tokens_field: max_tokens
batch_concurrency: 1
original_bytes: true
max_concurrency: 1
