"""A scripted chat model for tests: replies come from a list or a function, and every call is recorded."""

from __future__ import annotations

import threading
from typing import Callable, Sequence

from tea.vlm.base import BaseChatModel, ChatReply, ChatRequest, GenerationConfig, Message

ReplyFn = Callable[[list[Message]], str]


class ScriptExhaustedError(RuntimeError):
    """A scripted model was called more often than it has replies (a test bug: fail loudly)."""


class ScriptedChatModel(BaseChatModel):
    """Replies in order from ``replies``, or ``fn(messages)`` for each call.

    Args:
        replies: reply texts, consumed one per call. An ``Exception`` instance in the list is raised instead
            (to inject e.g. an ``InfrastructureError``).
        fn: ``callable(messages) -> str`` (or a dotted path to one); used when ``replies`` is not given.
        cycle: start the list again when it runs out instead of raising ``ScriptExhaustedError``.
        name: result label, default ``scripted``.

    ``.calls`` holds a ``ChatRequest`` (messages, gen) per call, in call order.
    """

    def __init__(
        self,
        replies: Sequence[str | BaseException] | None = None,
        fn: ReplyFn | str | None = None,
        cycle: bool = False,
        name: str = "scripted",
    ) -> None:
        if replies is not None and fn is not None:
            raise ValueError("give either replies or fn, not both")
        self.replies = None if fn is not None else list(replies or [])
        if isinstance(fn, str):  # a dotted path from YAML ("pkg.module.function"): a config names a reply function
            from hydra.utils import get_method

            fn = get_method(fn)
        self.fn = fn
        self.cycle = bool(cycle)
        self.name = name
        self.calls: list[ChatRequest] = []
        self._next = 0
        self._lock = threading.Lock()

    def __repr__(self) -> str:
        src = f"fn={getattr(self.fn, '__name__', self.fn)!r}" if self.fn else f"replies={len(self.replies or [])}"
        return f"ScriptedChatModel(name={self.name!r}, {src}, calls={len(self.calls)})"

    @property
    def remaining(self) -> int | None:
        """Replies left in the list (None for a function or a cycling list)."""
        if self.fn is not None or self.cycle:
            return None
        return len(self.replies or []) - self._next

    def _take(self) -> str | BaseException:
        assert self.replies is not None
        if self._next >= len(self.replies):
            if not self.cycle or not self.replies:
                raise ScriptExhaustedError(
                    f"scripted model {self.name!r} ran out of replies: it had {len(self.replies)} and this is "
                    f"call {len(self.calls)}; add replies or pass cycle=True"
                )
            self._next = 0
        item = self.replies[self._next]
        self._next += 1
        return item

    def chat(self, messages: list[Message], gen: GenerationConfig | None = None) -> ChatReply:
        gen = gen or GenerationConfig()
        with self._lock:
            self.calls.append(ChatRequest(list(messages), gen))
            item = self._take() if self.fn is None else None
        if self.fn is not None:
            item = self.fn(messages)
        if isinstance(item, BaseException):
            raise item
        text = str(item)
        prompt_words = sum(len(t.split()) for m in messages for t in m.texts)  # crude, but non-zero for accounting
        return ChatReply(text, prompt_words, len(text.split()), 0.0, model=self.name)
