#!/usr/bin/env bash
# The light install the README offers API users and CPU machines: a fresh venv with the core + [openai] only (no
# torch, transformers, wandb, optuna, rerun), which must run the default job and the API backends. A CI step
# (.ci/run), a few minutes: the install (~740 MB), a 1-episode default run, 1-episode runs of vlm=vllm and of
# llm=gpt41 vlm=gpt41mini against the OpenAI-compatible test server (tests/support/mock_server).
#   scripts/ci_light_venv.sh                 # a new venv in a temporary folder, removed at the end
#   LIGHT_VENV=/tmp/light scripts/ci_light_venv.sh   # that venv, made (or reused) there
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
WORK=$(mktemp -d)
SERVER=
cleanup() { if [ -n "$SERVER" ]; then kill "$SERVER" 2>/dev/null || true; fi; rm -rf "$WORK"; }
trap cleanup EXIT
VENV=${LIGHT_VENV:-$WORK/venv}
export PIP_DISABLE_PIP_VERSION_CHECK=1 TEA_CACHE="$WORK/cache" WANDB_MODE=disabled
if [ ! -x "$VENV/bin/python" ]; then
  start=$(date +%s)
  python3 -m venv "$VENV"
  "$VENV/bin/pip" install -q -c constraints.txt -e ".[openai]" 2>&1 | { grep -v "is ignored: it is neither" || true; }
  echo "light install: $(( $(date +%s) - start )) s, $(du -sm "$VENV" | cut -f1) MB"
fi
"$VENV/bin/python" - <<'PY'
import importlib.util, sys
heavy = [m for m in ("torch", "transformers", "wandb", "optuna", "rerun") if importlib.util.find_spec(m)]
sys.exit(f"the light venv holds {heavy}: the core + [openai] must not pull them in" if heavy else 0)
PY
cd "$WORK"
small=(dataset.limit=1 dataset.root.episodes_per_scene=1 "+dataset.root.scenes=[farm]" progress=false)
"$VENV/bin/python" "$ROOT/run.py" "${small[@]}" > default.log 2>&1 || { tail -20 default.log; exit 1; }
grep -q "run finished: 1 episodes scored" default.log || { tail -20 default.log; exit 1; }
echo "default job: ok ($(grep -o 'results in .*' default.log))"
PYTHONPATH="$ROOT" "$VENV/bin/python" -m tests.support.mock_server --port 0 --latency-ms 0 > server.log 2>&1 &
SERVER=$!
for _ in $(seq 100); do grep -q "^listening" server.log && break; sleep 0.1; done  # its first line: the URL
URL=$(sed -n 's/^listening //p' server.log)
[ -n "$URL" ] || { cat server.log; exit 1; }
"$VENV/bin/python" "$ROOT/run.py" "${small[@]}" vlm=vllm "vlm.base_url=$URL" vlm.model=mock > api.log 2>&1 \
  || { tail -20 api.log; exit 1; }
grep -q "run finished: 1 episodes scored" api.log || { tail -20 api.log; exit 1; }
echo "API backend (vlm=vllm against the test server): ok"
# the OpenAI API's configs (the paper's llm=gpt41 vlm=gpt41mini: their request shapes), pointed at the test server
OPENAI_API_KEY=sk-light-venv-test "$VENV/bin/python" "$ROOT/run.py" "${small[@]}" llm=gpt41 vlm=gpt41mini \
  "vlm.base_url=$URL" vlm.model=mock "llm.base_url=$URL" llm.model=mock > gpt.log 2>&1 || { tail -20 gpt.log; exit 1; }
grep -q "run finished: 1 episodes scored" gpt.log || { tail -20 gpt.log; exit 1; }
echo "API backend (llm=gpt41 vlm=gpt41mini against the test server): ok"
