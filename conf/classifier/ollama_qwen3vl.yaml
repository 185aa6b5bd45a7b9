# TEA's classifier on its own model: the ollama_qwen3vl VLM config (the released code's local classifier).
defaults:
  - /vlm@_here_: ollama_qwen3vl
