"""OpenAI-compatible chat backend: the OpenAI API, vLLM servers, Ollama's ``/v1`` endpoint.

Messages -> ``POST <base_url>/chat/completions`` -> reply text + usage: one keep-alive urllib3 pool per backend
(``tea.vlm.http_client``: redirects, TLS, proxies, the deadline) and tenacity's retry loop.

**A reply is whole or it is a fault.** A ``finish_reason`` outside ``finish_reasons`` (``IncompleteReply``), a 200
body that is not a whole chat completion (``tea.vlm.reply``), a 408 / 409 / 429 / 5xx, a timeout, a dropped
connection: each is a ``ServiceFault``, retried ``max_retries`` times, then an ``InfrastructureError`` (never
cached, never scored: the episode is left for the rerun). Other 4xx are ``RequestRejected`` at once. Retry n waits
``min(backoff_max_s, backoff_s * 2**(n-1)) * (1 + U(0, backoff_jitter))``, and at least the server's
``Retry-After`` (up to ``retry_after_max_s``). A reply in another model's name than ``model`` (a dated snapshot is
the same model) is used, counted, warned about once and cached under the model that answered.

**Limits.** Every role talking to one server shares its window (``tea.vlm.gate``); 429 / 503 pause the whole pool.
``cancel()`` stops new requests, retries and waits at once and shuts the sockets of the requests in flight
(``RequestCancelled``). The API key is read from ``api_key_env`` when the client is first needed and lives only in
the client's headers: never pickled, logged or shown by ``repr``.
"""

from __future__ import annotations

import json
import logging
import os
import random
import re
import threading
import time
import urllib.parse
from concurrent.futures import ThreadPoolExecutor
from typing import Annotated, Any, Literal

from tea.core.errors import require_extra
from tea.core.params import KEYED_WHEN_SET, NEUTRAL, NONNEG, ONE_UP, PERCENT, POS, UNKEYED, cache_key
from tea.core.secrets import is_secret_key, scrub
from tea.core.types import DataURL, Frame, encode_array, make_data_url
from tea.vlm.base import BaseChatModel, ChatReply, ChatRequest, GenerationConfig, InfrastructureError, Message, is_image
from tea.vlm.reply import IncompleteReply, ServiceFault, parse_reply, retry_after_seconds
from tea.vlm.gate import RoleShare, ServerGate, server_gate
from tea.vlm.http_client import Client

log = logging.getLogger(__name__)

DUMMY_API_KEY = "EMPTY"  # sent when a local server needs no key (api_key_env: null)
RETRY_STATUS = frozenset({408, 409, 429})  # and every 5xx
PUSHBACK_STATUS = frozenset({429, 503})  # the server is overloaded: slow the whole pool down
OPENAI_URL = "https://api.openai.com/v1"
SAMPLING_FIELDS = ("temperature", "max_tokens", "top_p", "seed")


class MissingAPIKeyError(RuntimeError):
    """The environment variable that should hold the API key is unset or empty (a configuration error)."""


class RequestRejected(RuntimeError):
    """The server refused the request (HTTP 4xx other than 408/409/429); the message is redacted and names the URL."""

    def __init__(self, message: str, status: int | None = None):
        super().__init__(message)
        self.status = status


class RequestCancelled(InfrastructureError):
    """``cancel()`` or ``close()`` stopped this request (or its retries): the step is not judged."""


class ServiceUnreachable(ConnectionError):
    """``get()`` got no HTTP answer (refused, reset, timed out: ``timed_out``)."""

    def __init__(self, message: str, timed_out: bool = False):
        super().__init__(message)
        self.timed_out = timed_out


_JSON = json.JSONEncoder(ensure_ascii=False, separators=(",", ":")).encode


def dumps_body(o: Any) -> bytes:
    """``json.dumps(o, ensure_ascii=False, separators=(",", ":"))`` as UTF-8, with each ``DataURL`` (base64 after a
    fixed prefix: nothing to escape) copied rather than scanned by the encoder (~0.5 ms of CPU per 100 kB)."""
    out: list[bytes] = []
    _dump(o, out)
    return b"".join(out)


def _dump(o: Any, out: list[bytes]) -> None:
    if isinstance(o, DataURL):
        out += (b'"', o.as_bytes(), b'"')
    elif isinstance(o, dict) and all(isinstance(k, str) for k in o):
        out.append(b"{")
        for i, (k, v) in enumerate(o.items()):
            out.append((b"," if i else b"") + _JSON(k).encode("utf-8") + b":")
            _dump(v, out)
        out.append(b"}")
    elif isinstance(o, list):
        out.append(b"[")
        for i, v in enumerate(o):
            out.append(b"," if i else b"")
            _dump(v, out)
        out.append(b"]")
    else:
        out.append(_JSON(o).encode("utf-8"))


class OpenAIChatModel(BaseChatModel):
    """Chat completions over any OpenAI-compatible HTTP API.

    Args:
        model: model name sent in the request (``gpt-4.1-mini``, ``Qwen/Qwen2.5-VL-7B-Instruct``, ``qwen2.5vl:32b``).
        base_url: API root (``http://127.0.0.1:8000/v1`` for vLLM); ``None``: the OpenAI API. No query or fragment.
        api_key_env: name of the environment variable holding the key; ``None`` for servers without auth.
        timeout_s: one attempt, from send to the reply's last byte; max_reply_bytes: its body (decoded) at most.
        max_retries, backoff_s, backoff_max_s, backoff_jitter, retry_after_max_s: the retries above.
        finish_reasons: the ``finish_reason`` values of a whole reply (default ``[stop]``); a reply without one is whole.
        image_format: ``png`` (lossless: overlay colours exact) or ``jpeg``; jpeg_quality: its quality.
        original_bytes: send an unmodified frame's file bytes when they are in ``image_format`` (an A2A JPEG).
        source_bytes: send every frame with file bytes as those bytes in their own format, drawn images in
            ``image_format`` (what the released code sends).
        max_concurrency: this role's requests in flight (its server's window: the largest cap of its roles).
        image_detail: optional OpenAI ``detail`` (``low`` / ``high`` / ``auto``).
        temperature, max_tokens: defaults when a call passes no ``GenerationConfig``.
        max_tokens_field: the token limit's request field (``max_completion_tokens`` for models that want it).
        extra_body: extra JSON fields merged into each request (server-specific options).
        sampling: the sampling fields sent (of ``SAMPLING_FIELDS``; ``top_p`` / ``seed`` only when set); ``None``: all.
        batch_concurrency: parallel requests in ``chat_batch``. name: result label (``openai:<model>``).
        transport: deprecated, ignored (there is one client; kept so older configs and resumes stay valid).

    The reply cache's key (``cache_identity``) is read from these annotations (``CacheKey``).
    """

    def __init__(
        self, model: str,
        # how requests travel, never what they say or what comes back: neutral
        base_url: Annotated[str, NEUTRAL] | None = None,
        api_key_env: Annotated[str, NEUTRAL] | None = "OPENAI_API_KEY",
        timeout_s: Annotated[float, POS, NEUTRAL] = 60.0,
        max_retries: Annotated[int, NONNEG, NEUTRAL] = 5,
        backoff_s: Annotated[float, NONNEG, NEUTRAL] = 1.0,
        backoff_max_s: Annotated[float, NONNEG, NEUTRAL] = 30.0,
        backoff_jitter: Annotated[float, NONNEG, NEUTRAL] = 0.25,
        image_format: Literal["png", "jpeg", "jpg"] = "png",
        jpeg_quality: Annotated[int, PERCENT] = 95,
        image_detail: Literal["low", "high", "auto"] | None = None,
        temperature: Annotated[float, NONNEG, UNKEYED] = 1e-4,
        max_tokens: Annotated[int, ONE_UP, UNKEYED] = 1024,
        max_tokens_field: str = "max_tokens",
        extra_body: dict[str, Any] | None = None,
        batch_concurrency: Annotated[int, ONE_UP, NEUTRAL] = 4,
        name: Annotated[str, UNKEYED] | None = None,
        original_bytes: bool = True,
        max_concurrency: Annotated[int, ONE_UP, NEUTRAL] = 16,
        transport: Annotated[Literal["sdk", "http"], NEUTRAL] | None = None,
        retry_after_max_s: Annotated[float, NONNEG, NEUTRAL] = 60.0,
        max_reply_bytes: Annotated[int, ONE_UP, NEUTRAL] = 32 * 2**20,
        sampling: Annotated[list[Literal["temperature", "max_tokens", "top_p", "seed"]], KEYED_WHEN_SET] | None = None,
        source_bytes: Annotated[bool, KEYED_WHEN_SET] = False,
        finish_reasons: Annotated[list[str], UNKEYED] | None = None,
    ) -> None:
        require_extra(f"the OpenAI-compatible backend ({model})", "openai", "urllib3", "tenacity")
        if base_url is not None:
            u = urllib.parse.urlsplit(base_url)
            if u.scheme not in ("http", "https") or not u.hostname:
                raise ValueError(f"base_url must be http(s)://host[:port]/path, got {u.scheme}://{u.hostname}...")
            if u.query or u.fragment or base_url.rstrip().endswith(("?", "#")):
                raise ValueError("base_url must not have a query string or fragment (?... / #...): "
                                 f"{u.scheme}://{u.hostname}{u.path} is the API root the endpoint path is added to")
        if transport is not None:
            log.warning("vlm.transport is deprecated and ignored (one client): remove it from the config")
        self.model, self.base_url, self.api_key_env = model, base_url, api_key_env
        self.timeout_s, self.max_retries = float(timeout_s), int(max_retries)
        self.backoff_s, self.backoff_max_s, self.backoff_jitter = float(backoff_s), float(backoff_max_s), float(backoff_jitter)
        self.retry_after_max_s, self.max_reply_bytes = float(retry_after_max_s), int(max_reply_bytes)
        self.finish_reasons = tuple(str(r) for r in (["stop"] if finish_reasons is None else finish_reasons))
        if not self.finish_reasons:
            raise ValueError("finish_reasons must name at least one finish_reason (e.g. [stop])")
        self.image_format = "jpeg" if image_format.lower().lstrip(".") in ("jpg", "jpeg") else "png"
        self.jpeg_quality, self.image_detail = int(jpeg_quality), image_detail
        self.original_bytes, self.source_bytes = bool(original_bytes), bool(source_bytes)
        self.default_gen = GenerationConfig(temperature=temperature, max_tokens=max_tokens)
        self.max_tokens_field, self.extra_body = max_tokens_field, dict(extra_body) if extra_body else None
        self.sampling = None if sampling is None else tuple(sampling)
        self.batch_concurrency, self.max_concurrency = max(1, int(batch_concurrency)), int(max_concurrency)
        self.name = name or f"openai:{model}"
        self.stats: dict[str, int] = dict.fromkeys(  # incomplete: finish_reason not whole; other_model: see above
            ("calls", "retries", "infra_errors", "prompt_tokens", "completion_tokens", "incomplete", "other_model"), 0)
        self._client: Client | None = None
        self._lock = threading.Lock()
        self._cancel = threading.Event()
        self._reported: dict[tuple[str, str | None], int] = {}  # (model, system_fingerprint) -> replies
        self._share: RoleShare | None = None
        self._models_seen: set[str] = set()  # other models that answered (one warning each)

    @property
    def url(self) -> str:
        """The API root requests go to."""
        return (self.base_url or OPENAI_URL).rstrip("/")

    @property
    def share(self) -> RoleShare:
        """This role's share of its server's gate, joined on first use (and again after ``reset_gates``)."""
        gate = server_gate(self.url)
        s = self.__dict__.get("_share")
        if s is None or s.gate is not gate:
            s = self._share = gate.share(self.max_concurrency)
        return s

    @property
    def gate(self) -> ServerGate:
        return self.share.gate

    @property
    def image_encoding(self) -> tuple[str, int]:
        """(format, quality) of the images this backend sends: TEA may have overlays encoded so elsewhere."""
        return self.image_format, self.jpeg_quality

    def __repr__(self) -> str:
        return (f"{type(self).__name__}(model={self.model!r}, base_url={self.base_url!r}, "
                f"api_key_env={self.api_key_env!r}, timeout_s={self.timeout_s}, max_retries={self.max_retries})")

    def __getstate__(self) -> dict[str, Any]:  # never the key: the client is rebuilt on first use
        return {**self.__dict__, "_client": None, "_lock": None, "_cancel": None, "_share": None, "_models_seen": None}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state, _lock=threading.Lock(), _cancel=threading.Event(), _models_seen=set())

    def _read_key(self) -> str:
        """The key from ``api_key_env`` (pre-flight asks for it too); ``MissingAPIKeyError`` when it is unset."""
        key = DUMMY_API_KEY if self.api_key_env is None else os.environ.get(self.api_key_env, "").strip()
        if not key:
            raise MissingAPIKeyError(
                f"{self.name}: environment variable {self.api_key_env} is not set (it should hold the API key). "
                "Export it, or set api_key_env: null for a local server that needs no key.")
        return key

    def load(self) -> "OpenAIChatModel":
        """Create the client now (reads the key), so a missing key fails before any episode runs."""
        with self._lock:
            if self._client is None:
                self._client = Client(self.url, self._read_key(), self.max_concurrency)
        return self

    def cancel(self) -> None:
        """Stop for good: no new request or retry, waits end, requests in flight are cut (``RequestCancelled``)."""
        self._cancel.set()
        self.gate.wake()
        if self._client is not None:
            self._client.abort()

    def _redact(self, text: str) -> str:
        """Scrub the key from text we log or raise (a misbehaving server may echo credentials back)."""
        key = getattr(self._client, "api_key", None)
        return scrub(text.replace(key, "***") if key and key != DUMMY_API_KEY else text)

    def cache_identity(self, model: str | None = None) -> str:
        """The reply cache's key part: what changes what the server sees or answers (see ``CacheKey``), never how
        requests travel; the JPEG quality only for JPEG, the extra body without secret-looking keys. ``model``: as
        if that model were configured (where another model's reply is kept)."""
        value = {"model": model or self.model, "jpeg_quality": self.jpeg_quality if self.image_format == "jpeg" else None,
                 "extra_body": {k: v for k, v in (self.extra_body or {}).items() if not is_secret_key(k)}}
        return json.dumps(cache_key(self, **value), sort_keys=True, default=str)

    # ------------------------------------------------------------------ the request

    def _image_url(self, img) -> DataURL:
        """A data URL; a ``Frame``'s is made once per (format, quality, original) and kept on the frame, so the
        decider, the classifier, a rethink and every retry reuse it."""
        fmt, q, orig = self.image_format, self.jpeg_quality, self.original_bytes
        if self.source_bytes and isinstance(img, Frame) and img.source is not None and img.source_format:
            fmt, orig = img.source_format, True
        return img.data_url(fmt, q, orig) if isinstance(img, Frame) else make_data_url(encode_array(img, fmt, q), fmt)

    def to_openai_messages(self, messages: list[Message]) -> list[dict[str, Any]]:
        """Our messages -> the API's; a text-only message is a plain string (some servers accept nothing else)."""
        out: list[dict[str, Any]] = []
        for m in messages:
            if not m.images:
                out.append({"role": m.role, "content": m.joined_text()})
                continue
            parts: list[dict[str, Any]] = []
            for p in m.content:
                if isinstance(p, str):
                    parts.append({"type": "text", "text": p})
                elif is_image(p):
                    url: dict[str, Any] = {"url": self._image_url(p)}
                    if self.image_detail:
                        url["detail"] = self.image_detail
                    parts.append({"type": "image_url", "image_url": url})
            out.append({"role": m.role, "content": parts})
        return out

    def request_body(self, messages: list[Message], gen: GenerationConfig) -> bytes:
        """The JSON body of ``POST /chat/completions``, as sent."""
        sent = SAMPLING_FIELDS if self.sampling is None else self.sampling
        body: dict[str, Any] = {"model": self.model, "messages": self.to_openai_messages(messages)}
        for f in ("temperature", "top_p", "seed"):  # top_p, seed: only when set
            if f in sent and (f == "temperature" or getattr(gen, f) is not None):
                body[f] = getattr(gen, f)
        known = self.max_tokens_field in ("max_tokens", "max_completion_tokens")
        if "max_tokens" in sent and known:
            body[self.max_tokens_field] = gen.max_tokens
        body.update(self.extra_body or {})
        if "max_tokens" in sent and not known:
            body[self.max_tokens_field] = gen.max_tokens  # a server-specific field name, after the extra body
        return dumps_body(body)

    # ------------------------------------------------------------------ one attempt

    def _send(self, method: str, path: str, body: bytes | None, timeout_s: float) -> tuple[int, Any, bytes]:
        """One attempt (``tea.vlm.http_client``): ``RequestCancelled`` instead of its fault once ``cancel()`` ran."""
        try:
            return (self._client or self.load()._client).send(method, path, body, timeout_s, self.max_reply_bytes)
        except ServiceFault:
            if self._cancel.is_set():
                raise RequestCancelled(f"{self.name}: cancelled") from None
            raise

    def _attempt(self, body: bytes) -> tuple[str, int, int, str]:
        share = self.share
        if self._cancel.is_set() or not share.gate.acquire(share, self._cancel):
            raise RequestCancelled(f"{self.name}: cancelled")
        ok = False
        try:
            status, headers, raw = self._send("POST", "/chat/completions", body, self.timeout_s)
            if status >= 300:
                text = raw[:300].decode("utf-8", "replace")
                if status in RETRY_STATUS or status >= 500:
                    raise ServiceFault(f"HTTP {status}: {text}", status, retry_after_seconds(headers.get("retry-after")))
                raise RequestRejected(self._redact(f"{self.name} at {self.url}: HTTP {status}: {text}")[:500], status)
            try:
                *result, fingerprint = parse_reply(raw, self.finish_reasons)
            except IncompleteReply:
                self._bump("incomplete")
                raise
            with self._lock:
                self._reported[(result[3], fingerprint)] = self._reported.get((result[3], fingerprint), 0) + 1
            ok = True
            return tuple(result)
        finally:
            share.gate.release(share, ok=ok)  # the slot is free before any backoff sleep

    # ------------------------------------------------------------------ retries

    def _wait(self, state) -> float:
        """tenacity's wait: the delay above. A push-back (429/503) pauses the whole pool instead: this request waits
        in the gate."""
        exc, n = state.outcome.exception(), state.attempt_number
        exc.delay = min(self.backoff_max_s, self.backoff_s * 2 ** (n - 1)) * (1 + random.uniform(0, self.backoff_jitter))
        if exc.retry_after is not None:
            exc.delay = max(exc.delay, min(exc.retry_after, self.retry_after_max_s))
        if exc.status in PUSHBACK_STATUS:
            self.gate.push_back(exc.delay)
            return 0.0
        return exc.delay

    def _before_sleep(self, state) -> None:
        exc = state.outcome.exception()
        self._bump("retries")
        log.warning("%s: attempt %d/%d failed (%s); retrying in %.2fs", self.name, state.attempt_number,
                    self.max_retries + 1, self._redact(str(exc))[:300], exc.delay)

    def _bump(self, key: str, n: int = 1) -> None:
        with self._lock:
            self.stats[key] += n

    def chat(self, messages: list[Message], gen: GenerationConfig | None = None) -> ChatReply:
        import tenacity

        self._client or self.load()
        body = self.request_body(messages, gen or self.default_gen)
        self._bump("calls")
        attempts, t0 = self.max_retries + 1, time.perf_counter()
        retrying = tenacity.Retrying(
            stop=tenacity.stop_after_attempt(attempts), wait=self._wait, before_sleep=self._before_sleep,
            retry=tenacity.retry_if_exception_type(ServiceFault), reraise=True,
            sleep=self._cancel.wait)  # a backoff ends at once on cancel(); the next attempt then stops
        try:
            text, pt, ct, model = retrying(self._attempt, body)
        except ServiceFault as last:
            self._bump("infra_errors")
            reason = self._redact(str(last))[:300]
            log.error("%s: giving up after %d attempts (%s)", self.name, attempts, reason)
            raise InfrastructureError(
                f"{self.name} at {self.url}: service failed after {attempts} attempts; last error: {reason}") from None
        self._bump("prompt_tokens", pt)
        self._bump("completion_tokens", ct)
        if model and not self.same_model(model):  # used, counted, warned about once
            self._bump("other_model")
            with self._lock:
                first = model not in self._models_seen
                self._models_seen.add(model)
            if first:
                name = ascii(model)[1:-1][:120]
                log.warning("%s at %s: the reply came from model %s, not %s (kept in the reply cache under %s)",
                            self.name, self.url, name, self.model, name)
        return ChatReply(text=text, prompt_tokens=pt, completion_tokens=ct, latency_s=time.perf_counter() - t0,
                         model=model or self.model)

    def chat_batch(self, requests: list[ChatRequest]) -> list[ChatReply]:
        """In order; ``batch_concurrency`` at once (a server batches concurrent requests; the gate bounds them)."""
        if len(requests) <= 1 or self.batch_concurrency == 1:
            return [self.chat(r.messages, r.gen) for r in requests]
        with ThreadPoolExecutor(max_workers=min(self.batch_concurrency, len(requests))) as pool:
            return list(pool.map(lambda r: self.chat(r.messages, r.gen), requests))

    def get(self, path: str, timeout_s: float) -> tuple[int, bytes]:
        """``GET <url>/<path>`` (pre-flight): (status, body); ``ServiceUnreachable`` when no HTTP answer came."""
        try:
            status, _, raw = self._send("GET", "/" + path.lstrip("/"), None, timeout_s)
        except ServiceFault as e:
            raise ServiceUnreachable(self._redact(str(e)), timed_out=e.timed_out) from None
        return status, raw

    # ------------------------------------------------------------------ who answered

    def identity(self) -> dict[str, Any]:
        """The configured model and each (model, system_fingerprint) the server's replies carried, with counts."""
        with self._lock:
            seen = sorted(self._reported.items(), key=lambda kv: (kv[0][0], kv[0][1] or ""))
        return {"model": self.model, "base_url": self.base_url,
                "reported": [{"model": m, "system_fingerprint": f, "replies": n} for (m, f), n in seen]}

    def same_model(self, answered: str) -> bool:
        """``answered`` is the configured ``model``, or that name with a dated snapshot (``gpt-4.1-mini-2025-04-14``)."""
        return answered == self.model or re.fullmatch(re.escape(self.model) + r"-\d{4}-\d{2}-\d{2}", answered) is not None

    def answered_identity(self, reply: ChatReply) -> str | None:
        """The reply cache's identity for ``reply`` when another model answered, else ``None`` (the configured one)."""
        if not reply.model or self.same_model(reply.model):
            return None
        return self.cache_identity(model=reply.model)
