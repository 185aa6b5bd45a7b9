"""OpenAI-compatible chat backend: the OpenAI API, vLLM servers, Ollama's ``/v1`` endpoint.

Transport only: messages -> HTTP request -> reply text + usage. The SDK's own retries are off (``max_retries=0``)
so every retry is ours and counted in ``.stats``; after the last one an ``InfrastructureError`` is raised.
The API key is read from the environment variable named by ``api_key_env`` when the client is first needed; it is
handed to the SDK client and never stored on this object, logged, or shown by ``repr``.

Many episodes in flight share one server: every backend instance (every role) talking to the same
``(base_url, model)`` goes through one ``ServerGate``, which bounds the requests in flight (``max_concurrency``)
and, when the server pushes back (429, 503), pauses the whole pool and halves its window (then widens it by one
per window of successes: additive increase, multiplicative decrease), instead of letting the other requests keep
hammering it. Images are encoded once per frame and format (``Frame.encoded``); an unmodified A2A frame is sent as
its original JPEG bytes when ``original_bytes`` is on and the format is ``jpeg``.
"""

from __future__ import annotations

import json
import logging
import os
import random
import secrets as _secrets  # the standard library's (not tea.secrets)
import socket
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from typing import Any

from tea.types import DataURL, Frame, data_url_ascii, encode_array, make_data_url
from tea.vlm.base import (
    BaseChatModel,
    ChatReply,
    ChatRequest,
    GenerationConfig,
    InfrastructureError,
    Message,
    is_image,
)

log = logging.getLogger(__name__)

# Sent when a local server needs no key (api_key_env: null); the SDK insists on some value.
DUMMY_API_KEY = "EMPTY"
# Status codes worth retrying: request timeout, lock conflict, rate limit, and any server error.
RETRY_STATUS = frozenset({408, 409, 429})


# Status codes that mean "the server is overloaded": they slow the whole pool down, not only the one request.
PUSHBACK_STATUS = frozenset({429, 503})


class ServerGate:
    """The requests in flight to one server/model, shared by every role and thread that uses it.

    ``acquire`` blocks while ``window`` requests are in flight or while the pool is paused. ``push_back(delay)``
    (a 429/503) pauses everyone for ``delay`` and halves the window; every ``window`` successes widen it by one,
    up to ``limit``. ``max_in_flight`` records the most requests ever in flight at once (for tests and benchmarks).
    """

    def __init__(self, limit: int):
        self.limit = max(1, int(limit))
        self.window = self.limit
        self.in_flight = 0
        self.max_in_flight = 0
        self.pushbacks = 0
        self.paused_until = 0.0
        self._ok = 0
        self._cond = threading.Condition()

    def acquire(self) -> None:
        with self._cond:
            while True:
                wait = self.paused_until - time.monotonic()
                if wait > 0:
                    self._cond.wait(wait)
                    continue
                if self.in_flight < self.window:
                    self.in_flight += 1
                    self.max_in_flight = max(self.max_in_flight, self.in_flight)
                    if self.in_flight < self.window:
                        self._cond.notify()  # a slot is still free: pass the wake-up on (one waiter, not all)
                    return
                self._cond.wait()

    def release(self, ok: bool = True) -> None:
        with self._cond:
            self.in_flight -= 1
            if ok and self.window < self.limit:
                self._ok += 1
                if self._ok >= self.window:
                    self.window += 1
                    self._ok = 0
            # one waiter per freed slot (each that gets one wakes the next while slots stay free): with 32 threads
            # behind a window of 16, notify_all woke every one of them for each reply
            self._cond.notify()

    def push_back(self, delay: float) -> None:
        with self._cond:
            self.pushbacks += 1
            self.paused_until = max(self.paused_until, time.monotonic() + max(0.0, delay))
            self.window = max(1, self.window // 2)
            self._ok = 0
            self._cond.notify_all()

    def stats(self) -> dict[str, int]:
        with self._cond:
            return {"limit": self.limit, "window": self.window, "in_flight": self.in_flight,
                    "max_in_flight": self.max_in_flight, "pushbacks": self.pushbacks}


_GATES: dict[tuple[str, str], ServerGate] = {}
_GATES_LOCK = threading.Lock()


def server_gate(base_url: str | None, model: str, limit: int) -> ServerGate:
    """The one gate of ``(base_url, model)``; the smallest ``limit`` asked for wins."""
    key = ((base_url or "https://api.openai.com/v1").rstrip("/"), model)
    with _GATES_LOCK:
        g = _GATES.get(key)
        if g is None:
            g = _GATES[key] = ServerGate(limit)
        elif limit < g.limit:
            with g._cond:
                g.limit = int(limit)
                g.window = min(g.window, g.limit)
        return g


def reset_gates() -> None:
    """Forget every gate (tests, benchmarks that start a fresh server on a reused port)."""
    with _GATES_LOCK:
        _GATES.clear()


class HTTPStatusFault(Exception):
    """A non-2xx answer on the plain HTTP transport (mirrors the SDK's ``APIStatusError`` fields we use)."""

    def __init__(self, status_code: int, body: bytes, headers: dict[str, str]):
        super().__init__(f"HTTP {status_code}: {body[:200].decode('utf-8', 'replace')}")
        self.status_code = int(status_code)
        self.headers = headers


class ConnectionFault(Exception):
    """The plain HTTP transport could not send or receive (refused, reset, timed out)."""


class _NoResponse(Exception):
    """The connection ended before any byte of a response (a server that closed an idle keep-alive connection)."""


class _ProtocolError(Exception):
    """The bytes that came back are not an HTTP/1.x response."""


MAX_HEADER_BYTES = 65536
# Below malloc's mmap threshold: a larger recv buffer is mapped and unmapped (page faults) on every read.
RECV_BYTES = 65536


class _Conn:
    """One socket and the bytes read from it but not consumed yet."""

    __slots__ = ("sock", "buf")

    def __init__(self, sock):
        self.sock = sock
        self.buf = bytearray()

    def more(self, got_any: bool) -> None:
        try:
            chunk = self.sock.recv(RECV_BYTES)
        except ConnectionResetError:  # a reset before any byte of the response: as good as a close
            if got_any or self.buf:
                raise
            raise _NoResponse() from None
        if not chunk:
            if got_any or self.buf:
                raise _ProtocolError("connection closed in the middle of a response")
            raise _NoResponse()
        self.buf += chunk

    def line(self) -> bytes:
        while True:
            i = self.buf.find(b"\r\n")
            if i >= 0:
                out = bytes(self.buf[:i])
                del self.buf[: i + 2]
                return out
            if len(self.buf) > MAX_HEADER_BYTES:
                raise _ProtocolError("a line longer than 64 kB")
            self.more(True)

    def take(self, n: int) -> bytes:
        while len(self.buf) < n:
            self.more(True)
        out = bytes(self.buf[:n])
        del self.buf[:n]
        return out

    def rest(self) -> bytes:
        """Everything until the server closes (a response without length or chunking)."""
        while True:
            chunk = self.sock.recv(RECV_BYTES)
            if not chunk:
                out = bytes(self.buf)
                self.buf.clear()
                return out
            self.buf += chunk


def read_response(conn: _Conn) -> tuple[int, dict[str, str], bytes, bool]:
    """One HTTP/1.x response from ``conn`` -> (status, lower-cased headers, body, keep the connection). Handles
    Content-Length, chunked bodies, bodies that end at EOF and interim 1xx responses."""
    while True:
        while b"\r\n\r\n" not in conn.buf:
            if len(conn.buf) > MAX_HEADER_BYTES:
                raise _ProtocolError("response headers longer than 64 kB")
            conn.more(False)
        end = conn.buf.index(b"\r\n\r\n")
        head = bytes(conn.buf[:end]).decode("latin-1")
        del conn.buf[: end + 4]
        lines = head.split("\r\n")
        parts = lines[0].split(None, 2)
        if len(parts) < 2 or not parts[0].startswith("HTTP/1.") or not parts[1].isdigit():
            raise _ProtocolError(f"not an HTTP/1.x status line: {lines[0][:80]!r}")
        version, status = parts[0], int(parts[1])
        headers: dict[str, str] = {}
        for ln in lines[1:]:
            k, sep, v = ln.partition(":")
            if not sep:
                raise _ProtocolError(f"malformed header line: {ln[:80]!r}")
            k, v = k.strip().lower(), v.strip()
            headers[k] = f"{headers[k]}, {v}" if k in headers else v
        if 100 <= status < 200:  # 100 Continue and friends: the real response follows
            continue
        break
    tokens = {t.strip().lower() for t in headers.get("connection", "").split(",")}
    keep = "close" not in tokens if version == "HTTP/1.1" else "keep-alive" in tokens
    if status in (204, 304):
        return status, headers, b"", keep
    if "chunked" in headers.get("transfer-encoding", "").lower():
        pieces = []
        while True:
            size_line = conn.line().split(b";", 1)[0].strip()
            try:
                size = int(size_line, 16)
            except ValueError:
                raise _ProtocolError(f"bad chunk size {size_line[:20]!r}") from None
            if size == 0:
                while conn.line():  # trailers, up to the empty line
                    pass
                return status, headers, b"".join(pieces), keep
            pieces.append(conn.take(size))
            if conn.take(2) != b"\r\n":
                raise _ProtocolError("chunk not followed by CRLF")
    if "content-length" in headers:
        try:
            n = int(headers["content-length"].split(",")[0])
        except ValueError:
            raise _ProtocolError(f"bad Content-Length {headers['content-length'][:20]!r}") from None
        return status, headers, conn.take(n), keep
    return status, headers, conn.rest(), False


class _HTTPTransport:
    """POST /chat/completions over plain keep-alive HTTP/1.1 sockets, one per thread: the request (a fixed header
    block made once, the length, the JSON body) goes out in one ``sendall``; the response is parsed here
    (Content-Length, chunked, EOF-terminated, 1xx), without ``http.client``'s per-request header objects and
    ``email`` parsing. A reused connection that the server closed while idle is reconnected once.

    The CPU-light path for local servers (vLLM, Ollama, the benchmark's): a fraction of the SDK's per-request CPU
    (request transform, httpx, response models). https works (``ssl``, the system's CA store); no proxy support:
    use ``transport: sdk`` behind a proxy.
    """

    def __init__(self, base_url: str, api_key: str, timeout_s: float):
        import urllib.parse

        u = urllib.parse.urlsplit(base_url)
        if u.scheme not in ("http", "https") or not u.hostname:
            raise ValueError(f"base_url must be http(s)://host[:port]/path, got {base_url!r}")
        self.https = u.scheme == "https"
        self.host = u.hostname
        self.port = u.port or (443 if self.https else 80)
        self.path = (u.path.rstrip("/") or "") + "/chat/completions"
        self.api_key = api_key  # read by _redact; never logged
        self.timeout_s = timeout_s
        host = f"[{self.host}]" if ":" in self.host else self.host
        if u.port is not None:
            host += f":{u.port}"
        try:
            self._head = (f"POST {self.path} HTTP/1.1\r\nHost: {host}\r\nContent-Type: application/json\r\n"
                          f"Accept: application/json\r\nAuthorization: Bearer {api_key}\r\n"
                          f"Content-Length: ").encode("latin-1")
        except UnicodeEncodeError:
            raise ValueError("the API key or base_url has characters an HTTP header cannot carry") from None
        self._ssl = None
        self._local = threading.local()

    def _connect(self) -> _Conn:

        sock = socket.create_connection((self.host, self.port), timeout=self.timeout_s)
        try:
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)  # one write per request: no Nagle wait
            if self.https:
                if self._ssl is None:
                    import ssl

                    self._ssl = ssl.create_default_context()
                sock = self._ssl.wrap_socket(sock, server_hostname=self.host)
        except BaseException:
            sock.close()
            raise
        return _Conn(sock)

    def _drop(self) -> None:
        c = getattr(self._local, "conn", None)
        self._local.conn = None
        if c is not None:
            try:
                c.sock.close()
            except OSError:
                pass

    def post(self, body: dict[str, Any], blobs: list | None = None) -> dict[str, Any]:
        """POST ``body`` (``blobs``: data URLs marked in it by ``BLOB_MARK``, see ``dumps_body_parts``)."""
        parts = dumps_body_parts(body, blobs)
        size = sum(map(len, parts))
        msg = [b"".join((self._head, str(size).encode("ascii"), b"\r\n\r\n", parts[0])), *parts[1:]]
        for fresh in (False, True):
            c = getattr(self._local, "conn", None)
            reused = c is not None
            try:
                if c is None:
                    c = self._local.conn = self._connect()
                try:
                    send_parts(c.sock, msg)
                except (BrokenPipeError, ConnectionResetError):
                    raise _NoResponse() from None  # closed before it read anything of ours
                status, headers, raw, keep = read_response(c)
                break
            except _NoResponse:
                self._drop()
                if reused and not fresh:  # the server closed an idle keep-alive connection: reconnect once
                    continue
                raise ConnectionFault("the server closed the connection without a response") from None
            except (OSError, _ProtocolError) as e:  # refused, reset, timed out, protocol garbage
                self._drop()
                raise ConnectionFault(f"{type(e).__name__}: {e}") from None
        if not keep:
            self._drop()
        if status >= 300:
            raise HTTPStatusFault(status, raw, headers)
        try:
            obj = json.loads(raw)
        except (ValueError, UnicodeDecodeError):
            raise _GarbageReply(f"reply body is not JSON ({len(raw)} bytes)") from None
        if not isinstance(obj, dict):
            raise _GarbageReply(f"reply body is {type(obj).__name__}, not an object")
        return obj


def send_parts(sock, parts: list[bytes]) -> None:
    """``sock.sendall(b"".join(parts))`` without the join: one ``sendmsg`` (gather) per try, resumed after a
    partial send."""
    if type(sock) is not socket.socket:  # an ssl socket has no sendmsg
        sock.sendall(b"".join(parts))
        return
    views = [memoryview(p) for p in parts if p]
    while views:
        n = sock.sendmsg(views)
        while views and n >= len(views[0]):
            n -= len(views[0])
            views.pop(0)
        if n:
            views[0] = views[0][n:]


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
        image_format: ``png`` (lossless, overlay colours stay exact) or ``jpeg`` (overlays and the map as JPEG).
        jpeg_quality: quality for ``jpeg``.
        original_bytes: send an unmodified frame's file bytes unchanged when they are already in ``image_format``
            (an A2A JPEG with ``jpeg``): no decode, no re-encode, and the model sees the benchmark's exact bytes.
        max_concurrency: requests in flight to this server/model, shared by every role and episode using it.
        transport: ``sdk`` (the ``openai`` client: proxies, the OpenAI API's extras) or ``http`` (plain HTTP/1.1
            keep-alive connections: a fraction of the SDK's CPU per request; for local servers).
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
        original_bytes: bool = True,
        max_concurrency: int = 16,
        transport: str = "sdk",
    ) -> None:
        if transport not in ("sdk", "http"):
            raise ValueError(f"transport must be sdk or http, got {transport!r}")
        if transport == "http" and base_url is None:
            raise ValueError("transport http needs a base_url (use transport sdk for the OpenAI API)")
        self.transport = transport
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
        self.original_bytes = bool(original_bytes)
        if int(max_concurrency) < 1:
            raise ValueError("max_concurrency must be >= 1")
        self.max_concurrency = int(max_concurrency)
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

    @property
    def gate(self) -> ServerGate:
        return server_gate(self.base_url, self.model, self.max_concurrency)

    @property
    def image_encoding(self) -> tuple[str, int]:
        """(format, quality) of the images this backend sends: TEA may have overlays encoded so elsewhere."""
        return self.image_format, self.jpeg_quality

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
            if self._client is None and self.transport == "http":
                self._client = _HTTPTransport(self.base_url, self._read_key(), self.timeout_s)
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
        Transport settings (base_url, timeouts, retries, backoff, concurrency) are left out. Made once per set of
        values (it is part of every call's key)."""
        from tea.secrets import is_secret_key

        settings = (self.model, self.image_format, self.jpeg_quality, self.original_bytes, self.image_detail,
                    self.max_tokens_field, repr(self.extra_body))
        memo = self.__dict__.get("_identity_memo")
        if memo is not None and memo[0] == settings:
            return memo[1]
        body = {k: v for k, v in (self.extra_body or {}).items() if not is_secret_key(k)}
        ident = json.dumps({
            "model": self.model, "image_format": self.image_format,
            "jpeg_quality": self.jpeg_quality if self.image_format == "jpeg" else None,
            "original_bytes": self.original_bytes,  # an A2A frame sent as its own JPEG, not re-encoded
            "image_detail": self.image_detail, "max_tokens_field": self.max_tokens_field, "extra_body": body,
        }, sort_keys=True, default=str)
        self.__dict__["_identity_memo"] = (settings, ident)
        return ident

    # ------------------------------------------------------------------ request building

    def _image_url(self, img, ascii: bool = False) -> "str | bytes":
        """A data URL (``ascii``: its ASCII bytes, no text made); for a ``Frame`` built once per (format, quality,
        original) and kept on the frame, so the decider, the classifier, a rethink and every retry reuse it."""
        fmt, q, orig = self.image_format, self.jpeg_quality, self.original_bytes
        if isinstance(img, Frame):
            return img.url_ascii(fmt, q, orig) if ascii else img.data_url(fmt, q, orig)
        return data_url_ascii(encode_array(img, fmt, q), fmt) if ascii else make_data_url(encode_array(img, fmt, q), fmt)

    def to_openai_messages(self, messages: list[Message], blobs: list | None = None) -> list[dict[str, Any]]:
        """Our messages -> the API's. Text-only messages use a plain string (some servers accept nothing else).
        With ``blobs`` (a list) each image URL is ``BLOB_MARK`` in the result and its data URL's ASCII bytes are
        appended to ``blobs``, in order: ``dumps_body_parts(body, blobs)`` then splices them in without walking the
        body (and no URL text is made)."""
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
                    if blobs is None:
                        image_url: dict[str, Any] = {"url": self._image_url(p)}
                    else:
                        blobs.append(self._image_url(p, ascii=True))
                        image_url = {"url": BLOB_MARK}
                    if self.image_detail:
                        image_url["detail"] = self.image_detail
                    parts.append({"type": "image_url", "image_url": image_url})
            out.append({"role": m.role, "content": parts})
        return out

    def _request_kwargs(self, messages: list[Message], gen: GenerationConfig, blobs: list | None = None
                        ) -> dict[str, Any]:
        kw: dict[str, Any] = {
            "model": self.model,
            "messages": self.to_openai_messages(messages, blobs),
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

    def _create(self, kwargs: dict[str, Any], blobs: list | None = None) -> Any:
        """POST /chat/completions through the SDK client (its auth, timeouts, errors and response model) without
        its request transform: ``chat.completions.create`` walks every message part against the typed schema,
        ~5 ms of CPU per request with images; our body is already plain JSON of the documented shape. With
        ``transport: http`` the plain transport sends it (``blobs``: the images' data URLs, marked in ``kwargs``)."""
        body = {k: v for k, v in kwargs.items() if k != "extra_body"}
        body.update(kwargs.get("extra_body") or {})
        if isinstance(self._client, _HTTPTransport):
            return self._client.post(body, blobs)
        if blobs is not None:
            body = _restore(body, iter(blobs))
        from openai.types.chat import ChatCompletion

        return self._client.post("/chat/completions", body=body, cast_to=ChatCompletion)

    @staticmethod
    def _parse(resp: Any) -> tuple[str, int, int, str]:
        """SDK result or JSON body -> (text, prompt_tokens, completion_tokens, model). Anything else is garbage."""
        if isinstance(resp, dict):
            return _parse_body(resp)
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
        if isinstance(exc, (_GarbageReply, ConnectionFault)):
            return True, None
        if isinstance(exc, HTTPStatusFault):
            if exc.status_code in RETRY_STATUS or exc.status_code >= 500:
                try:
                    return True, float(exc.headers.get("retry-after", ""))
                except (TypeError, ValueError):
                    return True, None
            return False, None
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
        # the plain transport gets the images apart (their URLs marked in the body): no walk of the body to find them
        blobs: list | None = [] if isinstance(self._client, _HTTPTransport) else None
        kwargs = self._request_kwargs(messages, gen, blobs)
        self._bump("calls")
        attempts = self.max_retries + 1
        gate = self.gate
        t0 = time.perf_counter()
        last: BaseException | None = None
        rejected: RequestRejected | None = None
        for attempt in range(1, attempts + 1):
            gate.acquire()
            exc: BaseException | None = None
            try:
                resp = self._create(kwargs, blobs)
                text, pt, ct, model = self._parse(resp)
            except Exception as e:  # classified below; non-transient errors re-raise unchanged
                exc = e
            finally:
                gate.release(ok=exc is None)  # the slot is free before any backoff sleep
            if exc is not None:
                retry, retry_after = self._retryable(exc)
                if not retry:
                    import openai

                    if not isinstance(exc, (openai.APIStatusError, HTTPStatusFault)):
                        raise exc
                    # not retried, but still redacted: a 400/401 body may echo the Authorization header; raised
                    # after this block so the transport's error is not even kept as __context__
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
                if getattr(exc, "status_code", None) in PUSHBACK_STATUS:
                    gate.push_back(delay)  # the whole pool waits; this request waits in acquire() with the rest
                else:
                    time.sleep(delay)  # a fault of this request (timeout, dropped connection): only it waits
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
        # The gate bounds what reaches the server whatever batch_concurrency is.
        if len(requests) <= 1 or self.batch_concurrency == 1:
            return [self.chat(r.messages, r.gen) for r in requests]
        if self._client is None:
            self.load()
        # A server batches concurrent requests itself (vLLM continuous batching); order is preserved.
        with ThreadPoolExecutor(max_workers=min(self.batch_concurrency, len(requests))) as pool:
            return list(pool.map(lambda r: self.chat(r.messages, r.gen), requests))


# Stands for an image's data URL in a request body until the body is encoded (``dumps_body_parts``): an invisible
# separator and a nonce drawn once per process, so never in a prompt by chance (and checked all the same).
BLOB_MARK = "\u2063" + _secrets.token_hex(8)


def dumps_body_parts(body: dict[str, Any], blobs: list | None = None) -> list[bytes]:
    """``json.dumps(body)`` as UTF-8 byte pieces whose concatenation is the body, with every ``DataURL`` spliced in
    rather than encoded: the encoder scans strings at ~70 MB/s here, and a classifier body is 1+m images (8 ms for
    560 kB, now ~0.3 ms). Pieces, not one ``bytes``: the HTTP transport sends them as they are (``sendmsg``), so
    the images are not copied into a body and then into a message.

    ``blobs``: the body holds ``BLOB_MARK`` where each of these data URLs goes, in order (``to_openai_messages``
    built it so): no walk of the body to find them. Without it every ``DataURL`` in the body is found and marked."""
    if blobs is None:
        blobs = []

        def sub(o: Any) -> Any:
            t = type(o)
            if t is DataURL:
                blobs.append(o)
                return BLOB_MARK
            if t is dict:
                return {k: sub(v) for k, v in o.items()}
            if t is list:
                return [sub(v) for v in o]
            if isinstance(o, dict):
                return {k: sub(v) for k, v in o.items()}
            if isinstance(o, list):
                return [sub(v) for v in o]
            return o

        skeleton = json.dumps(sub(body), ensure_ascii=False, separators=(",", ":"))
    else:
        skeleton = json.dumps(body, ensure_ascii=False, separators=(",", ":"))
    if not blobs:
        return [skeleton.encode("utf-8")]
    pieces = skeleton.split(BLOB_MARK)
    if len(pieces) != len(blobs) + 1:  # the mark turned up elsewhere: encode plainly
        plain = _restore(body, iter(blobs))  # marks back to their data URLs (a body without marks: unchanged)
        return [json.dumps(plain, ensure_ascii=False, separators=(",", ":")).encode("utf-8")]
    out = [pieces[0].encode("utf-8")]
    for blob, piece in zip(blobs, pieces[1:]):
        t = type(blob)
        out.append(blob if t is bytes else blob.as_bytes() if t is DataURL else str(blob).encode("utf-8"))
        out.append(piece.encode("utf-8"))
    return out


def _blob_text(blob: Any) -> Any:
    return DataURL.of(blob) if isinstance(blob, (bytes, bytearray)) else blob


def _restore(o: Any, blobs) -> Any:
    """A copy of a body with each image URL that is ``BLOB_MARK`` replaced by the next of ``blobs`` (in document
    order; the mark in any other place, a prompt's text say, stays)."""
    if isinstance(o, dict):
        return {k: _blob_text(next(blobs)) if k == "url" and v == BLOB_MARK else _restore(v, blobs)
                for k, v in o.items()}
    if isinstance(o, list):
        return [_restore(v, blobs) for v in o]
    return o


def dumps_body(body: dict[str, Any]) -> bytes:
    """``json.dumps(body, ensure_ascii=False, separators=(",", ":"))`` as UTF-8 bytes (``dumps_body_parts`` joined)."""
    return b"".join(dumps_body_parts(body))


def _parse_body(body: dict[str, Any]) -> tuple[str, int, int, str]:
    """``_parse`` for a JSON body (the plain transport's): the same checks, read from the dicts directly."""
    choices = body.get("choices")
    if not isinstance(choices, list) or not choices:
        raise _GarbageReply("no choices in reply body (dict)")
    message = choices[0].get("message") if isinstance(choices[0], dict) else None
    if not isinstance(message, dict):
        raise _GarbageReply("first choice has no message")
    text = message.get("content")
    if text is None:
        text = ""  # e.g. a refusal or an empty answer: a model outcome, not a transport fault
    if not isinstance(text, str):
        raise _GarbageReply(f"message content is {type(text).__name__}, not text")
    usage = body.get("usage")
    usage = usage if isinstance(usage, dict) else {}
    return text, int(usage.get("prompt_tokens") or 0), int(usage.get("completion_tokens") or 0), str(body.get("model") or "")
