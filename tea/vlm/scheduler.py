"""One dynamic-batching scheduler per local model: ``chat()`` calls from every episode in flight become batched
``generate`` calls (see ``tea.core.batching.BatchScheduler`` for the flush rules).

``ScheduledChatModel(inner)`` is what the registry hands the roles of a backend that batches (``HFChatModel``:
``dynamic_batching = True``); the reply cache sits in front of it, so cached replies never enter the queue.
Requests are grouped by generation settings (one ``generate`` takes one config). A backend may split its work in
two (the ``PreparedBatching`` protocol): ``prepare(request)`` runs in the caller's thread, concurrently with other
episodes and with the running batch (tokenising, image preprocessing), and ``run_prepared(items)`` runs the batch
on the device. A backend without ``prepare`` gets ``chat_batch`` of the raw requests.
"""

from __future__ import annotations

from typing import Any, Callable, Protocol, runtime_checkable

from tea.core.batching import EPISODES, BatchScheduler
from tea.vlm.base import BaseChatModel, ChatModel, ChatReply, ChatRequest, GenerationConfig, Message


@runtime_checkable
class PreparedBatching(Protocol):
    def prepare(self, request: ChatRequest) -> Any: ...  # thread-safe; result has ``.gen``

    def run_prepared(self, items: list[Any]) -> list[ChatReply]: ...  # items share one GenerationConfig


class ScheduledChatModel(BaseChatModel):
    """Routes ``chat()`` through a ``BatchScheduler`` in front of ``inner``.

    Args:
        inner: the backend (its ``name``, ``default_gen``, ``load()``, ``stats`` ... stay reachable here).
        batch_size: most requests per batched call (default: ``inner.batch_size``, else 8).
        max_wait_ms: longest a request waits for companions (default: ``inner.max_wait_ms``, else 10).
        expected: -> callers that could submit now (default: episodes in flight in this process).

    ``chat_batch`` of a ready list skips the queue (it is a batch already). ``.scheduler.stats`` counts batches.
    """

    def __init__(
        self,
        inner: ChatModel,
        batch_size: int | None = None,
        max_wait_ms: float | None = None,
        expected: Callable[[], int] | None = EPISODES,
    ) -> None:
        self.inner = inner
        self.name = inner.name
        bs = batch_size if batch_size is not None else getattr(inner, "batch_size", 8)
        mw = max_wait_ms if max_wait_ms is not None else getattr(inner, "max_wait_ms", 10.0)
        self._prepared = isinstance(inner, PreparedBatching)
        run = inner.run_prepared if self._prepared else inner.chat_batch  # type: ignore[union-attr]
        self.scheduler: BatchScheduler = BatchScheduler(
            run, batch_size=int(bs), max_wait_ms=float(mw), key=lambda item: item.gen, expected=expected,
            name=f"{inner.name}",
        )

    def __repr__(self) -> str:
        return f"ScheduledChatModel({self.inner!r}, {self.scheduler!r})"

    def __getattr__(self, item: str) -> Any:
        # Only for attributes this wrapper lacks: the backend's (load(), loaded, stats, default_gen, ...).
        if item in ("inner", "scheduler", "__getstate__", "__setstate__") or item.startswith("__"):
            raise AttributeError(item)
        return getattr(self.inner, item)

    def chat(self, messages: list[Message], gen: GenerationConfig | None = None) -> ChatReply:
        gen = gen or getattr(self.inner, "default_gen", None) or GenerationConfig()
        req = ChatRequest(messages, gen)
        item = self.inner.prepare(req) if self._prepared else req  # type: ignore[union-attr]
        return self.scheduler(item)

    def chat_batch(self, requests: list[ChatRequest]) -> list[ChatReply]:
        return self.inner.chat_batch(requests)

    def close(self) -> None:
        self.scheduler.close()


def wants_batching(model: Any) -> bool:
    """Backends that gain from dynamic batching say so with ``dynamic_batching = True`` and a batch_size > 1."""
    return bool(getattr(model, "dynamic_batching", False)) and int(getattr(model, "batch_size", 1)) > 1
