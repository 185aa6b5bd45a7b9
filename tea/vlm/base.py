"""One chat protocol for every model backend.

A backend only transports: messages in, reply text out. Parsing, repair retries and fallbacks live with the role
that owns the format (planner, decision-maker, classifier). After its bounded retries a backend raises
``InfrastructureError`` for faults of the service (HTTP 429/5xx, timeouts, dropped connections, garbage bodies), so
runs can count them apart from wrong answers.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from typing import Annotated, Protocol, Union, runtime_checkable

import numpy as np

from tea.core.params import NONNEG, ONE_UP, RATIO
from tea.core.types import Frame, array_digest

# A content part is text or an image: a ``Frame`` (decoded, hashed and encoded at most once, shared by every role
# and retry of a step) or a plain BGR uint8 array (as OpenCV reads it).
Part = Union[str, np.ndarray, Frame]


def is_image(p: object) -> bool:
    return isinstance(p, (Frame, np.ndarray))


def as_array(p: "np.ndarray | Frame") -> np.ndarray:
    """The pixels of an image part (a frame decodes or draws once)."""
    return p.array if isinstance(p, Frame) else p


class InfrastructureError(RuntimeError):
    """The model service failed (after retries). Not a wrong answer: the step cannot be judged."""


def note_calls(exc: BaseException, n: int) -> None:
    """Record on ``exc`` how many model calls the work it ended had made, the failed call included (a role notes
    its calls, the episode loop adds the episode's before it): a failed episode reports the calls it made."""
    try:
        exc.tea_calls = int(n)  # type: ignore[attr-defined]
    except (AttributeError, TypeError):  # an exception type without instance attributes: nothing to report
        pass


def calls_made(exc: BaseException) -> int:
    """The model calls noted on ``exc`` by ``note_calls`` (0 when none were)."""
    n = getattr(exc, "tea_calls", 0)
    return n if isinstance(n, int) else 0


@dataclass
class Message:
    role: str  # "system" | "user" | "assistant"
    content: list[Part] = field(default_factory=list)

    @classmethod
    def text(cls, role: str, text: str) -> "Message":
        return cls(role, [text])

    @property
    def texts(self) -> list[str]:
        return [p for p in self.content if isinstance(p, str)]

    @property
    def images(self) -> list["np.ndarray | Frame"]:
        return [p for p in self.content if is_image(p)]

    def joined_text(self) -> str:
        return "\n".join(self.texts)


@dataclass(frozen=True)
class GenerationConfig:
    """Sampling settings. The paper uses temperature 1e-4 (practically greedy)."""

    temperature: Annotated[float, NONNEG] = 1e-4
    max_tokens: Annotated[int, ONE_UP] = 1024
    top_p: Annotated[float, RATIO] | None = None
    seed: int | None = None

    @property
    def deterministic(self) -> bool:
        return self.temperature <= 1e-3 or self.seed is not None


@dataclass
class ChatReply:
    text: str
    prompt_tokens: int = 0
    completion_tokens: int = 0
    latency_s: float = 0.0
    model: str = ""
    cached: bool = False


@dataclass
class ChatRequest:
    messages: list[Message]
    gen: GenerationConfig = field(default_factory=GenerationConfig)


@runtime_checkable
class ChatModel(Protocol):
    """What every backend offers. ``name`` is ``backend:model`` and is what results are labelled with."""

    name: str

    def chat(self, messages: list[Message], gen: GenerationConfig | None = None) -> ChatReply: ...

    def chat_batch(self, requests: list[ChatRequest]) -> list[ChatReply]: ...


class BaseChatModel:
    """Convenience base: ``chat_batch`` defaults to a loop over ``chat``; backends that batch override it."""

    name: str = "base"

    def chat(self, messages: list[Message], gen: GenerationConfig | None = None) -> ChatReply:
        raise NotImplementedError

    def chat_batch(self, requests: list[ChatRequest]) -> list[ChatReply]:
        return [self.chat(r.messages, r.gen) for r in requests]


def messages_digest(messages: list[Message], extra: str = "") -> str:
    """A stable key for a conversation: every role and text, each image's content digest (a frame's is computed
    once and reused by every role and retry), plus ``extra`` (model, settings, image encoding)."""
    h = hashlib.sha256(extra.encode())
    for m in messages:
        h.update(b"\x00role:" + m.role.encode())
        for p in m.content:
            if isinstance(p, str):
                h.update(b"\x00text:" + p.encode())
            else:
                h.update(b"\x00image:" + (p.digest if isinstance(p, Frame) else array_digest(p)).encode())
    return h.hexdigest()
