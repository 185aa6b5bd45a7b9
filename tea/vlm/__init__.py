"""Chat models: one protocol (``tea.vlm.base``) and its backends, each chosen by a ``conf/vlm`` file.

Backends load lazily: names below are imported on first access, so ``import tea.vlm`` stays cheap
(no torch, transformers or openai until a backend is used).
"""

from __future__ import annotations

import importlib
from typing import Any

from tea.vlm.base import (BaseChatModel, ChatModel, ChatReply, ChatRequest, GenerationConfig, InfrastructureError,
                           Message, messages_digest)

_LAZY = {
    "OpenAIChatModel": "tea.vlm.openai_backend",
    "MissingAPIKeyError": "tea.vlm.openai_backend",
    "HFChatModel": "tea.vlm.hf",
    "MissingWeightsError": "tea.vlm.hf",
    "ScriptedChatModel": "tea.vlm.standins.scripted",
    "ScriptExhaustedError": "tea.vlm.standins.scripted",
    "CachedChatModel": "tea.vlm.cache",
    "build_models": "tea.vlm.registry",
}

__all__ = ["BaseChatModel", "ChatModel", "ChatReply", "ChatRequest", "GenerationConfig", "InfrastructureError",
           "Message", "messages_digest", *_LAZY]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'tea.vlm' has no attribute {name!r}")
