"""The policy server: the TEA-AgriVLN agent as a service over a websocket (``tea-serve``), and its small client.

``protocol`` holds the messages of ``tea-policy/1`` and their checks (no torch, no model), ``client`` a synchronous
client and an ``Agent`` that drives a remote policy, ``policy`` the sessions over the same build and agent as
``run.py``, ``server`` the websocket shell (limits, auth, drain), ``app`` the Hydra app. docs/serving.md has the
message table.
"""
