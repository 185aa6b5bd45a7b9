# Any OpenAI-compatible vLLM server, e.g.
#   vllm serve Qwen/Qwen2.5-VL-7B-Instruct --port 8000 --limit-mm-per-prompt '{"image": 64}'
# Point elsewhere with VLLM_BASE_URL / VLLM_MODEL or vlm.base_url=... vlm.model=...
_target_: tea.vlm.openai_backend.OpenAIChatModel
model: ${oc.env:VLLM_MODEL,Qwen/Qwen2.5-VL-7B-Instruct}
base_url: ${oc.env:VLLM_BASE_URL,'http://127.0.0.1:8000/v1'}
api_key_env: null          # a server started with --api-key: set this to the variable that holds it
name: vllm:${.model}
timeout_s: 120
max_retries: 5
backoff_s: 1.0
backoff_max_s: 30.0
image_format: png
jpeg_quality: 95
image_detail: null
max_tokens_field: max_tokens
batch_concurrency: 8       # the server batches concurrent requests itself
original_bytes: true       # an unmodified A2A frame goes as its own JPEG bytes when image_format is jpeg
max_concurrency: 64        # requests in flight to this server, shared by every role and episode
