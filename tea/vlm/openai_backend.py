"""OpenAI-compatible chat backend: the OpenAI API, vLLM servers, Ollama's ``/v1`` endpoint.

Transport only: messages -> HTTP request -> reply text + usage. The SDK's own retries are off (``max_retries=0``)
so every retry is ours and counted in ``.stats``; after the last one an ``InfrastructureError`` is raised.
The API key is read from the environment variable named by ``api_key_env`` when the client is first needed; it is
handed to the SDK client and never stored on this object, logged, or shown by ``repr``.
"""

from __future__ import annotations

import base64
import json
import logging
import os
import random
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from typing import Any

from tea.vlm.base import (
    BaseChatModel,
    ChatReply,
    ChatRequest,
    GenerationConfig,
    InfrastructureError,
    Message,
    encode_image,
)

log = logging.getLogger(__name__)

# Sent when a local server needs no key (api_key_env: null); the SDK insists on some value.
DUMMY_API_KEY = "EMPTY"
# Status codes worth retrying: request timeout, lock conflict, rate limit, and any server error.
RETRY_STATUS = frozenset({408, 409, 429})


class MissingAPIKeyError(RuntimeError):
    """The environment variable that should hold the API key is unset or empty (a configuration error)."""


class RequestRejected(RuntimeError):
    """The server refused the request (HTTP 4xx other than 408/409/429); the message is redacted and names the URL."""

    def __init__(self, message: str, status: int | None = None):
        super().__init__(message)
        self.status = status


class _GarbageReply(Exception):
    """The server answered 2xx but the body is not a chat completion (treated like a transient fault)."""


class OpenAIChatModel(BaseChatModel):
    """Chat completions over any OpenAI-compatible HTTP API.

    Args:
        model: model name sent in the request (``gpt-4.1-mini``, ``Qwen/Qwen2.5-VL-7B-Instruct``, ``qwen2.5vl:32b``).
        base_url: API root, e.g. ``http://127.0.0.1:8000/v1`` for vLLM; ``None`` means the OpenAI API.
        api_key_env: name of the environment variable holding the key; ``None`` for servers without auth.
        timeout_s: per-attempt HTTP timeout.
        max_retries: retries after the first attempt (so up to ``max_retries + 1`` requests per call).
        backoff_s, backoff_max_s, backoff_jitter: delay before retry n is
            ``min(backoff_max_s, backoff_s * 2**(n-1)) * (1 + U(0, backoff_jitter))``, and at least the server's
            ``Retry-After`` when that is not longer than ``backoff_max_s``.
        image_format: ``png`` (lossless, overlay colours stay exact) or ``jpeg``.
        jpeg_quality: quality for ``jpeg``.
        image_detail: optional OpenAI ``detail`` field (``low``/``high``/``auto``); omitted when ``None``.
        temperature, max_tokens: defaults used when a call passes no ``GenerationConfig``.
        max_tokens_field: request field for the token limit (``max_completion_tokens`` for models that want it).
        extra_body: extra JSON fields merged into each request (server-specific options).
        batch_concurrency: parallel requests in ``chat_batch``.
        name: result label; default ``openai:<model>``.
    """

    def __init__(
        self,
        model: str,
        base_url: str | None = None,
        api_key_env: str | None = "OPENAI_API_KEY",
        timeout_s: float = 60.0,
        max_retries: int = 5,
        backoff_s: float = 1.0,
        backoff_max_s: float = 30.0,
        backoff_jitter: float = 0.25,
        image_format: str = "png",
        jpeg_quality: int = 95,
        image_detail: str | None = None,
        temperature: float = 1e-4,
        max_tokens: int = 1024,
        max_tokens_field: str = "max_tokens",
        extra_body: dict[str, Any] | None = None,
        batch_concurrency: int = 4,
        name: str | None = None,
    ) -> None:
        fmt = image_format.lower().lstrip(".")
        if fmt not in ("png", "jpeg", "jpg"):
            raise ValueError(f"image_format must be png or jpeg, got {image_format!r}")
        if max_retries < 0:
            raise ValueError("max_retries must be >= 0")
        self.model = model
        self.base_url = base_url
        self.api_key_env = api_key_env
        self.timeout_s = float(timeout_s)
        self.max_retries = int(max_retries)
        self.backoff_s = float(backoff_s)
        self.backoff_max_s = float(backoff_max_s)
        self.backoff_jitter = float(backoff_jitter)
        self.image_format = "jpeg" if fmt == "jpg" else fmt
        self.jpeg_quality = int(jpeg_quality)
        self.image_detail = image_detail
        self.default_gen = GenerationConfig(temperature=temperature, max_tokens=max_tokens)
        self.max_tokens_field = max_tokens_field
        self.extra_body = dict(extra_body) if extra_body else None
        self.batch_concurrency = max(1, int(batch_concurrency))
        self.name = name or f"openai:{model}"
        self.stats: dict[str, int] = {
            "calls": 0,
            "retries": 0,
            "infra_errors": 0,
            "prompt_tokens": 0,
            "completion_tokens": 0,
        }
        self._client: Any = None  # the SDK client: the only holder of the key
        self._lock = threading.Lock()

    # ------------------------------------------------------------------ setup

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(model={self.model!r}, base_url={self.base_url!r}, "
            f"api_key_env={self.api_key_env!r}, timeout_s={self.timeout_s}, max_retries={self.max_retries})"
        )

    __str__ = __repr__

    def __getstate__(self) -> dict[str, Any]:
        # Pickling (e.g. to worker processes) must not carry the key: drop the client, rebuild it on first use.
        state = self.__dict__.copy()
        state["_client"] = None
        state["_lock"] = None
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._lock = threading.Lock()

    def _read_key(self) -> str:
        if self.api_key_env is None:
            return DUMMY_API_KEY
        key = os.environ.get(self.api_key_env, "").strip()
        if not key:
            raise MissingAPIKeyError(
                f"{self.name}: environment variable {self.api_key_env} is not set (it should hold the API key). "
                f"Export it, or set api_key_env: null for a local server that needs no key."
            )
        return key

    def load(self) -> "OpenAIChatModel":
        """Create the SDK client now (reads the key), so a missing key fails before any episode runs."""
        with self._lock:
            if self._client is None:
                import openai  # lazy: keeps `import tea.vlm` fast

                self._client = openai.OpenAI(
                    api_key=self._read_key(),
                    base_url=self.base_url,
                    timeout=self.timeout_s,
                    max_retries=0,  # our own loop retries, so we can count and bound them
                )
        return self

    def _redact(self, text: str) -> str:
        """Scrub the key from text we log or raise (a misbehaving server may echo credentials back)."""
        from tea.secrets import scrub

        key = getattr(self._client, "api_key", None)
        if isinstance(key, str) and key and key != DUMMY_API_KEY:
            text = text.replace(key, "***")
        return scrub(text)

    @property
    def url(self) -> str:
        """The API root requests go to (for messages)."""
        return (self.base_url or "https://api.openai.com/v1").rstrip("/")

    def cache_identity(self) -> str:
        """Every setting that changes what the server sees or answers (for the reply-cache key): the model id,
        the image encoding and detail, the token-limit field and the extra body without secret-looking keys.
        Transport settings (base_url, timeouts, retries, backoff, concurrency) are left out."""
        from tea.secrets import is_secret_key

        body = {k: v for k, v in (self.extra_body or {}).items() if not is_secret_key(k)}
        return json.dumps({
            "model": self.model, "image_format": self.image_format,
            "jpeg_quality": self.jpeg_quality if self.image_format == "jpeg" else None,
            "image_detail": self.image_detail, "max_tokens_field": self.max_tokens_field, "extra_body": body,
        }, sort_keys=True, default=str)

    # ------------------------------------------------------------------ request building

    def _image_url(self, img) -> str:
        if self.image_format == "png":
            data, mime = encode_image(img, ".png"), "image/png"
        else:
            data, mime = encode_image(img, ".jpg", self.jpeg_quality), "image/jpeg"
        return f"data:{mime};base64,{base64.b64encode(data).decode('ascii')}"

    def to_openai_messages(self, messages: list[Message]) -> list[dict[str, Any]]:
        """Our messages -> the API's. Text-only messages use a plain string (some servers accept nothing else)."""
        out: list[dict[str, Any]] = []
        for m in messages:
            if not m.images:
                out.append({"role": m.role, "content": m.joined_text()})
                continue
            parts: list[dict[str, Any]] = []
            for p in m.content:
                if isinstance(p, str):
                    parts.append({"type": "text", "text": p})
                else:
                    image_url: dict[str, Any] = {"url": self._image_url(p)}
                    if self.image_detail:
                        image_url["detail"] = self.image_detail
                    parts.append({"type": "image_url", "image_url": image_url})
            out.append({"role": m.role, "content": parts})
        return out

    def _request_kwargs(self, messages: list[Message], gen: GenerationConfig) -> dict[str, Any]:
        kw: dict[str, Any] = {
            "model": self.model,
            "messages": self.to_openai_messages(messages),
            "temperature": gen.temperature,
        }
        if gen.top_p is not None:
            kw["top_p"] = gen.top_p
        if gen.seed is not None:
            kw["seed"] = gen.seed
        body = dict(self.extra_body or {})
        if self.max_tokens_field == "max_tokens":
            kw["max_tokens"] = gen.max_tokens
        elif self.max_tokens_field == "max_completion_tokens":
            kw["max_completion_tokens"] = gen.max_tokens
        else:  # a server-specific field name goes through extra_body
            body[self.max_tokens_field] = gen.max_tokens
        if body:
            kw["extra_body"] = body
        return kw

    # ------------------------------------------------------------------ calls

    @staticmethod
    def _parse(resp: Any) -> tuple[str, int, int, str]:
        """SDK result -> (text, prompt_tokens, completion_tokens, model). Anything else is garbage."""
        choices = getattr(resp, "choices", None)
        if not isinstance(choices, list) or not choices:
            raise _GarbageReply(f"no choices in reply body ({type(resp).__name__})")
        message = getattr(choices[0], "message", None)
        if message is None:
            raise _GarbageReply("first choice has no message")
        text = getattr(message, "content", None)
        if text is None:
            text = ""  # e.g. a refusal or an empty answer: a model outcome, not a transport fault
        if not isinstance(text, str):
            raise _GarbageReply(f"message content is {type(text).__name__}, not text")
        usage = getattr(resp, "usage", None)
        pt = int(getattr(usage, "prompt_tokens", 0) or 0) if usage is not None else 0
        ct = int(getattr(usage, "completion_tokens", 0) or 0) if usage is not None else 0
        return text, pt, ct, str(getattr(resp, "model", "") or "")

    def _retryable(self, exc: BaseException) -> tuple[bool, float | None]:
        """Is this a transient service fault? Also returns a server-suggested delay (Retry-After) if any."""
        import openai

        if isinstance(exc, _GarbageReply):
            return True, None
        if isinstance(exc, openai.APIStatusError):
            status = exc.status_code
            if status in RETRY_STATUS or status >= 500:
                retry_after = None
                try:
                    retry_after = float(exc.response.headers.get("retry-after", ""))
                except (TypeError, ValueError, AttributeError):
                    pass
                return True, retry_after
            return False, None  # 400/401/403/404/422: our request or our config is wrong; retrying won't help
        if isinstance(exc, (openai.APIConnectionError, openai.APIResponseValidationError)):
            return True, None  # includes APITimeoutError and dropped connections
        if isinstance(exc, (json.JSONDecodeError, UnicodeDecodeError)):
            return True, None  # a 2xx body that is not JSON, surfacing from the SDK's parser
        return False, None

    def _delay(self, retry_index: int, retry_after: float | None) -> float:
        d = min(self.backoff_max_s, self.backoff_s * (2 ** (retry_index - 1)))
        d *= 1.0 + random.uniform(0.0, self.backoff_jitter)
        if retry_after is not None and 0 <= retry_after <= self.backoff_max_s:
            d = max(d, retry_after)
        return d

    def _bump(self, key: str, n: int = 1) -> None:
        with self._lock:
            self.stats[key] += n

    def chat(self, messages: list[Message], gen: GenerationConfig | None = None) -> ChatReply:
        gen = gen or self.default_gen
        if self._client is None:
            self.load()
        kwargs = self._request_kwargs(messages, gen)
        self._bump("calls")
        attempts = self.max_retries + 1
        t0 = time.perf_counter()
        last: BaseException | None = None
        rejected: RequestRejected | None = None
        for attempt in range(1, attempts + 1):
            try:
                resp = self._client.chat.completions.create(**kwargs)
                text, pt, ct, model = self._parse(resp)
            except Exception as exc:  # classified below; non-transient errors re-raise unchanged
                retry, retry_after = self._retryable(exc)
                if not retry:
                    import openai

                    if not isinstance(exc, openai.APIStatusError):
                        raise
                    # not retried, but still redacted: a 400/401 body may echo the Authorization header; raised
                    # after this block so the SDK error is not even kept as __context__
                    rejected = RequestRejected(
                        self._redact(f"{self.name} at {self.url}: {type(exc).__name__}: {exc}")[:500],
                        getattr(exc, "status_code", None),
                    )
                    break
                last = exc
                reason = self._redact(f"{type(exc).__name__}: {exc}")[:300]
                if attempt == attempts:
                    break
                delay = self._delay(attempt, retry_after)
                self._bump("retries")
                log.warning(
                    "%s: attempt %d/%d failed (%s); retrying in %.2fs", self.name, attempt, attempts, reason, delay
                )
                time.sleep(delay)
                continue
            self._bump("prompt_tokens", pt)
            self._bump("completion_tokens", ct)
            return ChatReply(
                text=text,
                prompt_tokens=pt,
                completion_tokens=ct,
                latency_s=time.perf_counter() - t0,
                model=model or self.model,
            )
        if rejected is not None:
            raise rejected
        self._bump("infra_errors")
        reason = self._redact(f"{type(last).__name__}: {last}")[:300]
        log.error("%s: giving up after %d attempts (%s)", self.name, attempts, reason)
        # Chain the SDK error for debugging, unless its text carries the key.
        cause = last if self._redact(str(last)) == str(last) else None
        raise InfrastructureError(
            f"{self.name} at {self.url}: service failed after {attempts} attempts; last error: {reason}"
        ) from cause

    def chat_batch(self, requests: list[ChatRequest]) -> list[ChatReply]:
        if len(requests) <= 1 or self.batch_concurrency == 1:
            return [self.chat(r.messages, r.gen) for r in requests]
        if self._client is None:
            self.load()
        # A server batches concurrent requests itself (vLLM continuous batching); order is preserved.
        with ThreadPoolExecutor(max_workers=min(self.batch_concurrency, len(requests))) as pool:
            return list(pool.map(lambda r: self.chat(r.messages, r.gen), requests))
