# An agent served by tea-serve (docs/serving.md): each decision comes over the network, so
# `python run.py mode=closed_loop agent=remote agent.url=ws://HOST:PORT/v1/policy` drives it in tea's simulator.
_target_: tea.serve.client.RemoteAgent
url: ws://127.0.0.1:8765/v1/policy
token_env: TEA_SERVE_TOKEN   # NAME of the variable holding the server's token
timeout_s: 60.0
jpeg_quality: 95
