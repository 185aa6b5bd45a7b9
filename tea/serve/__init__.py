"""The policy server: the TEA-AgriVLN agent as a service over a websocket (``tea-serve``), and its small client
(docs/serving.md; its modules: docs/architecture.md)."""
