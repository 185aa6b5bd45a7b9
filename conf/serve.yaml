# tea-serve: the TEA-AgriVLN agent as a service (docs/serving.md). The same groups and keys as run.py
# (experiment=, vlm=, segmenter=, ...), plus `serve:`, the server's own settings (none of them changes a result).
defaults:
  - config
  - _self_

# the recorded sessions go to results/<name>/ (one episode folder per served episode, as run.py writes them)
name: serve-${hydra:runtime.choices.experiment}-${hydra:runtime.choices.vlm}-${hydra:runtime.choices.segmenter}

serve:
  host: 127.0.0.1           # without a token only a loopback address is allowed
  port: 8765                # 0: any free port (printed, and written to <run>/serve.json)
  token_env: TEA_SERVE_TOKEN   # NAME of the variable holding the bearer token (never the token itself)
  max_message_bytes: 8388608   # 8 MiB: a larger message gets a too_large error, the session goes on
  max_frame_pixels: 16000000   # decoded frame size limit, as for datasets
  step_timeout_s: 30.0      # a step not answered by then gets a timeout error and ends its episode
  idle_s: 300.0             # a session without a message for this long is closed (its episode recorded)
  max_sessions: 32          # more at once get a busy error
  drain_s: 10.0             # Ctrl-C / SIGTERM: in-flight steps get this long to finish, then sessions close
  labels: false             # true: episodes whose id is in `dataset` are scored (evaluate.json, summary.json)
