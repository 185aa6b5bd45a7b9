#!/usr/bin/env bash
# Start a vLLM OpenAI-compatible server for tea:  scripts/serve_vllm.sh MODEL [PORT] [extra vllm serve args...]
#   scripts/serve_vllm.sh Qwen/Qwen2.5-VL-7B-Instruct 8000
#   then: python run.py vlm=vllm vlm.base_url=http://HOST:8000/v1 vlm.model=Qwen/Qwen2.5-VL-7B-Instruct workers=16
#
# - prefix caching on: every request starts with a fixed system prompt (decider, classifier, planner), then the
#   episode's subtask list, then the images, so consecutive requests share their longest prefix;
# - the per-request image limit the classifier needs: 1 frame + one overlay per kept segment, plus 1 for the
#   traversability map of a rethink: TEA_MAX_SEGMENTS + 2 (default 62 segments -> 64 images). Cap the segments
#   of the run to match: segmenter.max_masks=<TEA_MAX_SEGMENTS>.
# Environment: TEA_MAX_SEGMENTS (62), TEA_MAX_MODEL_LEN (unset: the model's), VLLM_API_KEY (passed as --api-key;
# set vlm.api_key_env=VLLM_API_KEY in the run), VLLM (the vllm executable, default: vllm on PATH).
set -euo pipefail

if [ $# -lt 1 ] || [ "${1:-}" = "-h" ] || [ "${1:-}" = "--help" ]; then
  sed -n '2,13p' "$0" | sed 's/^# \{0,1\}//'
  [ $# -ge 1 ] && exit 0 || exit 2
fi
MODEL="$1"; shift
PORT="8000"
if [ $# -ge 1 ] && [[ "$1" =~ ^[0-9]+$ ]]; then PORT="$1"; shift; fi
MAX_SEGMENTS="${TEA_MAX_SEGMENTS:-62}"
if ! [[ "$MAX_SEGMENTS" =~ ^[0-9]+$ ]]; then
  echo "serve_vllm.sh: TEA_MAX_SEGMENTS must be a whole number, got '$MAX_SEGMENTS'" >&2; exit 2
fi
IMAGES=$((MAX_SEGMENTS + 2))
VLLM_BIN="${VLLM:-vllm}"
if ! command -v "$VLLM_BIN" >/dev/null 2>&1; then
  echo "serve_vllm.sh: '$VLLM_BIN' not found: pip install vllm on the GPU machine (or set VLLM=/path/to/vllm)" >&2
  exit 127
fi

args=(serve "$MODEL" --port "$PORT" --enable-prefix-caching --limit-mm-per-prompt "{\"image\": $IMAGES}")
[ -n "${TEA_MAX_MODEL_LEN:-}" ] && args+=(--max-model-len "$TEA_MAX_MODEL_LEN")
[ -n "${VLLM_API_KEY:-}" ] && args+=(--api-key "$VLLM_API_KEY")
echo "serve_vllm.sh: $VLLM_BIN serve $MODEL --port $PORT --enable-prefix-caching (image limit $IMAGES)$([ -n "${VLLM_API_KEY:-}" ] && echo ', api key from VLLM_API_KEY')" >&2
exec "$VLLM_BIN" "${args[@]}" "$@"
