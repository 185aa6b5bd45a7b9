"""OpenAI-compatible chat backend: the OpenAI API, vLLM servers, Ollama's ``/v1`` endpoint.

Transport only: messages -> ``POST <base_url>/chat/completions`` -> reply text + usage.

**Client.** Every request goes through urllib3 (one keep-alive ``PoolManager`` per backend, ``max_concurrency``
connections kept); the retry loop is tenacity's. Measured per request against the test server (client CPU, a 120 kB
body, loaded box): urllib3 ~0.5 ms, httpx ~0.75 ms, the openai SDK ~1.4-2 ms (request options, response model): the
SDK is not used; and httpx (0.29 / httpcore 1.0.9) serves a reply that a server sent twice on one connection as the
reply to the *next* request (the extra bytes stay in h11's buffer), where urllib3 drops what a response left in its
buffer with the response and never reuses a connection that has unread bytes on its socket. ``transport`` (``http``
or ``sdk``) is still accepted so existing configs and resumed runs stay valid; both values mean this one client.
From the libraries: proxies from ``HTTP(S)_PROXY`` / ``NO_PROXY`` (the standard library's ``getproxies``, as
curl and requests read them), redirects followed (at most 5, the same for every server), TLS with the system's CA
store, gzip / deflate replies decoded.

**What a reply must be.** ``timeout_s`` bounds one attempt from send to last byte, headers and interim replies
included: urllib3's timeouts bound each socket operation (``total``: what connecting left, per read), the body is
read against a deadline that shrinks the socket's timeout before every read, and a watchdog (one thread for the
process, ``_Watchdog``) shuts the attempt's socket down at ``timeout_s``, which ends a server that sends ``100
Continue`` every 0.5 s or its headers a byte a second (each read of those returns in time, so no read timeout
fires). A body larger than ``max_reply_bytes`` (after decoding) is not read further. A reply must be whole: a
``finish_reason`` other than ``finish_reasons`` (default ``stop``; ``length`` is a reply cut at ``max_tokens``,
``content_filter`` one the server withheld) is an ``IncompleteReply``, named in the error and counted in
``.stats["incomplete"]``. A non-JSON body (nested too deep included), a 200 without usable content (no choices, no
message, ``content`` missing or null, an ``error`` object), usage figures that are not token counts, text that is
not valid Unicode (a lone surrogate ``\\ud800``), whatever else reading a 200 body raises, a 408/409/429/5xx, a
timeout, a dropped connection: each is a transient service fault, retried ``max_retries`` times, then an
``InfrastructureError`` (counted in ``.stats["infra_errors"]``, apart from wrong answers; never cached, never
scored: the episode is left for the rerun). Other 4xx are our request's or our config's fault: ``RequestRejected``
at once. Retry n waits ``min(backoff_max_s, backoff_s * 2**(n-1)) * (1 + U(0, backoff_jitter))``, and at least the
server's ``Retry-After`` up to ``retry_after_max_s``. A reply in another model's name than ``model`` (a dated
snapshot of it, ``gpt-4.1-mini-2025-04-14``, is the same model) is used, counted in ``.stats["other_model"]``,
warned about once per model and backend, and kept in the reply cache under the model that answered
(``answered_identity``), never as the configured model's.

**The window per server.** Every backend instance (every role) talking to one server (its ``base_url``) goes
through one ``ServerGate``. Its window is the largest ``max_concurrency`` of the roles using it, and each role's own
``max_concurrency`` caps that role's requests in flight (``RoleShare``), so a lower limit for one role never lowers
another's; freed slots go round robin to the roles with waiters under their cap. When the server pushes back (429,
503) the whole pool pauses and the window halves (then widens by one per window of successes: additive increase,
multiplicative decrease), instead of letting the other requests keep hammering it.

**Stopping.** ``cancel()`` stops new requests and retries at once (waits in the gate and backoff sleeps end) and
aborts the requests in flight: the socket of every connection to the server is shut down, which wakes a thread
blocked reading a reply. Each of them raises ``RequestCancelled`` (an ``InfrastructureError``: the step is not
judged), and no retry follows. ``close()`` cancels and closes the pool's connections.

Images are encoded once per frame and format (``Frame.encoded``); an unmodified A2A frame is sent as its original
JPEG bytes when ``original_bytes`` is on and the format is ``jpeg``. The API key is read from the environment
variable named by ``api_key_env`` when the client is first needed; it lives only in the request headers of the
client object, which is never pickled, logged or shown by ``repr``.
"""

from __future__ import annotations

import email.utils
import heapq
import http.client
import itertools
import json
import logging
import os
import random
import re
import secrets as _secrets  # the standard library's (not tea.core.secrets)
import socket
import threading
import time
import urllib.parse
import urllib.request
import weakref
from concurrent.futures import ThreadPoolExecutor
from typing import Any, Callable

from tea.core.errors import require_extra
from tea.core.secrets import is_secret_key, scrub
from tea.core.types import DataURL, Frame, data_url_ascii, encode_array, make_data_url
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

# Sent when a local server needs no key (api_key_env: null); servers that check nothing still want the header.
DUMMY_API_KEY = "EMPTY"
# Status codes worth retrying: request timeout, lock conflict, rate limit, and any server error.
RETRY_STATUS = frozenset({408, 409, 429})
# Status codes that mean "the server is overloaded": they slow the whole pool down, not only the one request.
PUSHBACK_STATUS = frozenset({429, 503})
OPENAI_URL = "https://api.openai.com/v1"
MAX_REDIRECTS = 5
READ_BYTES = 65536


class RoleShare:
    """One role's part of a ``ServerGate``: its own cap (``max_concurrency``) and what it has in flight."""

    def __init__(self, gate: "ServerGate", cap: int):
        self.gate = gate
        self.cap = max(1, int(cap))
        self.in_flight = 0
        self.max_in_flight = 0
        self.waiting = 0
        self.cond = threading.Condition(gate._lock)  # the gate's lock: one lock guards the window and every share

    def stats(self) -> dict[str, int]:
        with self.gate._lock:
            return {"cap": self.cap, "in_flight": self.in_flight, "max_in_flight": self.max_in_flight}


class ServerGate:
    """The requests in flight to one server, shared by every role and thread that uses it.

    The rule: the server's window is the **largest** ``max_concurrency`` among the roles using it (what the server
    is said to take), and each role keeps its own ``max_concurrency`` as a cap on its own requests in flight. So a
    classifier capped at 4 and a decision-maker at 16 on one server have at most 16 requests in flight together,
    at most 4 of them the classifier's; the classifier's cap never lowers the decision-maker's. A freed slot goes
    to the next role (round robin) with a waiter under its cap.

    ``acquire(share)`` blocks while the window is full, the role is at its cap or the pool is paused.
    ``push_back(delay)`` (a 429/503) pauses everyone for ``delay`` and halves the window; every ``window`` successes
    widen it by one, up to ``limit``. ``max_in_flight`` records the most requests ever in flight at once.
    """

    def __init__(self, limit: int):
        self.limit = max(1, int(limit))
        self.window = self.limit
        self.in_flight = 0
        self.max_in_flight = 0
        self.pushbacks = 0
        self.paused_until = 0.0
        self._ok = 0
        self._lock = threading.Lock()
        self._shares: list[weakref.ref] = []
        self._next = 0  # where the round robin over the shares starts

    def share(self, cap: int) -> RoleShare:
        """A new role's share (its cap ``cap``); the window grows to the largest cap asked for."""
        s = RoleShare(self, cap)
        with self._lock:
            self._shares = [r for r in self._shares if r() is not None] + [weakref.ref(s)]
            if s.cap > self.limit:
                if self.window == self.limit:  # not narrowed by a push-back: it follows the limit
                    self.window = s.cap
                self.limit = s.cap
        return s

    def acquire(self, share: RoleShare, stop: threading.Event | None = None) -> bool:
        """Take a slot for ``share``'s role; ``False`` (no slot taken) as soon as ``stop`` is set (``wake()``
        ends the wait)."""
        with self._lock:
            share.waiting += 1
            try:
                while True:
                    if stop is not None and stop.is_set():
                        return False
                    wait = self.paused_until - time.monotonic()
                    if wait > 0:
                        share.cond.wait(wait)
                        continue
                    if self.in_flight < self.window and share.in_flight < share.cap:
                        self.in_flight += 1
                        share.in_flight += 1
                        self.max_in_flight = max(self.max_in_flight, self.in_flight)
                        share.max_in_flight = max(share.max_in_flight, share.in_flight)
                        share.waiting -= 1
                        self._hand_on()  # a slot may still be free: pass the wake-up on (one waiter, not all)
                        share.waiting += 1
                        return True
                    share.cond.wait()
            finally:
                share.waiting -= 1

    def _hand_on(self) -> None:
        """Wake one waiter that could take a free slot now (lock held): the next share, round robin, with a
        waiter and room under its cap. One waiter per freed slot: with 32 threads behind a window of 16,
        waking all of them for each reply cost more than the replies."""
        if self.in_flight >= self.window:
            return
        shares = [s for s in (r() for r in self._shares) if s is not None]
        n = len(shares)
        for i in range(n):
            s = shares[(self._next + i) % n]
            if s.waiting and s.in_flight < s.cap:
                self._next = (self._next + i + 1) % n
                s.cond.notify()
                return

    def release(self, share: RoleShare, ok: bool = True) -> None:
        with self._lock:
            self.in_flight -= 1
            share.in_flight -= 1
            if ok and self.window < self.limit:
                self._ok += 1
                if self._ok >= self.window:
                    self.window += 1
                    self._ok = 0
            self._hand_on()

    def push_back(self, delay: float) -> None:
        with self._lock:
            self.pushbacks += 1
            self.paused_until = max(self.paused_until, time.monotonic() + max(0.0, delay))
            self.window = max(1, self.window // 2)
            self._ok = 0
            self._wake_all()

    def _wake_all(self) -> None:
        for r in self._shares:
            s = r()
            if s is not None:
                s.cond.notify_all()

    def wake(self) -> None:
        """Wake every waiter (a cancelled backend's threads leave ``acquire``; the others wait on)."""
        with self._lock:
            self._wake_all()

    def stats(self) -> dict[str, int]:
        with self._lock:
            return {"limit": self.limit, "window": self.window, "in_flight": self.in_flight,
                    "max_in_flight": self.max_in_flight, "pushbacks": self.pushbacks}


_GATES: dict[str, ServerGate] = {}
_GATES_LOCK = threading.Lock()


def server_gate(base_url: str | None) -> ServerGate:
    """The one gate of the server at ``base_url`` (every model it serves: one GPU or one account's endpoint)."""
    key = (base_url or OPENAI_URL).rstrip("/")
    with _GATES_LOCK:
        g = _GATES.get(key)
        if g is None:
            g = _GATES[key] = ServerGate(1)  # its limit grows to the largest role cap that joins
        return g


def reset_gates() -> None:
    """Forget every gate (tests, benchmarks that start a fresh server on a reused port)."""
    with _GATES_LOCK:
        _GATES.clear()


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


class ServiceFault(Exception):
    """One attempt failed for a reason a retry may cure (timeout, dropped connection, 429/5xx, a 200 without a
    usable chat completion, a reply over the size cap). ``status``/``retry_after``: the HTTP answer's, if any."""

    def __init__(self, message: str, status: int | None = None, retry_after: float | None = None,
                 timed_out: bool = False):
        super().__init__(message)
        self.status = status
        self.retry_after = retry_after
        self.timed_out = timed_out
        self.delay = 0.0  # the pause before the next attempt (set by the retry loop, for its log line)


def retry_after_seconds(value: str | None) -> float | None:
    """A ``Retry-After`` header (seconds, or an HTTP date) as seconds from now; ``None`` when absent or unreadable."""
    if not value:
        return None
    try:
        return max(0.0, float(value))
    except ValueError:
        pass
    try:
        when = email.utils.parsedate_to_datetime(value)
    except (TypeError, ValueError):
        return None
    return max(0.0, when.timestamp() - time.time()) if when is not None else None


def _reason(exc: BaseException) -> BaseException:
    """The error under urllib3's ``MaxRetryError`` (what really happened)."""
    return getattr(exc, "reason", None) or exc


def _timed_out(exc: BaseException) -> bool:
    import urllib3.exceptions

    reason = _reason(exc)
    if isinstance(reason, urllib3.exceptions.NewConnectionError):  # refused / unroutable: urllib3 2 derives it
        return False  # from ConnectTimeoutError, yet a connect that timed out raises ConnectTimeoutError itself
    return isinstance(reason, (urllib3.exceptions.TimeoutError, TimeoutError, socket.timeout))


def _pool_manager(url: str, maxsize: int):
    """A keep-alive pool for ``url``: through the proxy the environment names for it (``NO_PROXY`` honoured)."""
    import urllib3

    u = urllib3.util.parse_url(url)
    proxies = urllib.request.getproxies()
    proxy = proxies.get(u.scheme or "http") or proxies.get("all")
    # block=False: a connection beyond maxsize is made and not kept (the gate bounds what is in flight)
    kw = {"num_pools": 4, "maxsize": max(1, int(maxsize)), "block": False}
    if proxy and not urllib.request.proxy_bypass(u.netloc or ""):
        return urllib3.ProxyManager(proxy, **kw)
    return urllib3.PoolManager(**kw)


def _shut(conn) -> None:
    """Shut down ``conn``'s socket in both directions: a thread blocked in a read on it wakes at once (a close would
    not wake it). The plain socket's shutdown, under a TLS one too (``SSLSocket.shutdown`` drops its TLS state,
    which the reading thread still uses)."""
    sock = getattr(conn, "sock", None)
    if sock is not None:
        try:
            socket.socket.shutdown(sock, socket.SHUT_RDWR)
        except (OSError, TypeError, ValueError):
            pass


class _Watchdog:
    """One daemon thread that calls each registered function at its deadline unless it was cancelled first.

    Written here because urllib3's timeouts bound each socket operation, not a request: a server that sends
    ``100 Continue`` every 0.5 s, or its headers a byte a second, never lets one read time out (http.client skips
    interim replies and reads header lines without a deadline of its own). Entries are ``[when, seq, fn]``; a
    cancelled one has ``fn`` None and is dropped when it comes up."""

    def __init__(self) -> None:
        self._heap: list[list] = []
        self._cond = threading.Condition()
        self._seq = itertools.count()
        self._thread: threading.Thread | None = None

    def at(self, when: float, fn: Callable[[], None]) -> list:
        entry = [when, next(self._seq), fn]
        with self._cond:
            heapq.heappush(self._heap, entry)
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name="tea-http-watchdog", daemon=True)
                self._thread.start()
            if self._heap[0] is entry:
                self._cond.notify()
        return entry

    def cancel(self, entry: list) -> None:
        with self._cond:
            entry[2] = None

    def _run(self) -> None:
        with self._cond:
            while True:
                while self._heap and self._heap[0][2] is None:
                    heapq.heappop(self._heap)
                if not self._heap:
                    self._cond.wait()
                    continue
                left = self._heap[0][0] - time.monotonic()
                if left > 0:
                    self._cond.wait(left)
                    continue
                fn = heapq.heappop(self._heap)[2]
                self._cond.release()
                try:
                    fn()
                except Exception:  # noqa: BLE001 - one failed shutdown must not stop the watchdog
                    log.debug("watchdog callback failed", exc_info=True)
                finally:
                    self._cond.acquire()


WATCHDOG = _Watchdog()


class _Attempt:
    """The connections one attempt is using: at its deadline (``expire``, from the watchdog) their sockets are shut
    down, which ends whatever read the attempt is blocked in. ``finish`` (before the connection goes back to the
    pool) makes a late ``expire`` do nothing; a connection another attempt has taken since is never touched."""

    __slots__ = ("conns", "expired", "done", "lock")

    def __init__(self) -> None:
        self.conns: list = []
        self.expired = self.done = False
        self.lock = threading.Lock()

    def add(self, conn) -> None:
        with self.lock:
            if self.done:
                return
            conn._tea_attempt = self
            if conn not in self.conns:
                self.conns.append(conn)
            if self.expired:
                _shut(conn)

    def expire(self) -> None:
        with self.lock:
            if self.done:
                return
            self.expired = True
            for conn in self.conns:
                if getattr(conn, "_tea_attempt", None) is self:
                    _shut(conn)

    def finish(self) -> None:
        with self.lock:
            self.done = True


class _Client:
    """The connection pool, the endpoint and the request headers (the only holder of the key)."""

    def __init__(self, base_url: str, api_key: str, maxsize: int):
        import urllib3

        try:
            ("Bearer " + api_key).encode("latin-1")
        except UnicodeEncodeError:
            raise ValueError("the API key has characters an HTTP header cannot carry") from None
        self.base = base_url.rstrip("/")
        self.api_key = api_key
        self.pool = _pool_manager(self.base, maxsize)
        enc = urllib3.util.make_headers(accept_encoding=True)
        self.headers = {"Content-Type": "application/json", "Accept": "application/json",
                        "Authorization": f"Bearer {api_key}", **enc}
        self.retries = urllib3.Retry(total=None, connect=0, read=0, status=0, other=0, redirect=MAX_REDIRECTS,
                                     raise_on_redirect=True, raise_on_status=False)
        # Every connection to the server is remembered (``ConnectionCls``, urllib3's hook for the connection class),
        # so that cancel() can shut down the sockets of requests still waiting for their reply.
        self._conns: weakref.WeakSet = weakref.WeakSet()
        self._conns_lock = threading.Lock()
        pool = self.pool.connection_from_url(self.base)
        base_cls, client = pool.ConnectionCls, self

        # The attempt a thread is making (``local.attempt``) learns each connection it uses, for its watchdog.
        self.local = threading.local()

        class Tracked(base_cls):
            def connect(self):
                super().connect()
                with client._conns_lock:
                    client._conns.add(self)
                client._watch(self)  # a socket made after the deadline passed is shut at once

            def request(self, *args, **kwargs):
                client._watch(self)
                return super().request(*args, **kwargs)

        pool.ConnectionCls = Tracked

    def _watch(self, conn) -> None:
        att = getattr(self.local, "attempt", None)
        if att is not None:
            att.add(conn)

    def abort(self) -> None:
        """Shut down every socket to the server: a thread blocked reading a reply wakes at once (a close would
        not wake it)."""
        with self._conns_lock:
            conns = list(self._conns)
        for conn in conns:
            _shut(conn)


SAMPLING_FIELDS = ("temperature", "max_tokens", "top_p", "seed")


class OpenAIChatModel(BaseChatModel):
    """Chat completions over any OpenAI-compatible HTTP API.

    Args:
        model: model name sent in the request (``gpt-4.1-mini``, ``Qwen/Qwen2.5-VL-7B-Instruct``, ``qwen2.5vl:32b``).
        base_url: API root, e.g. ``http://127.0.0.1:8000/v1`` for vLLM; ``None`` means the OpenAI API. No query
            string or fragment (they would not reach the endpoint the same way).
        api_key_env: name of the environment variable holding the key; ``None`` for servers without auth.
        timeout_s: one attempt, from send to the reply's last byte.
        max_retries: retries after the first attempt (so up to ``max_retries + 1`` requests per call).
        backoff_s, backoff_max_s, backoff_jitter: delay before retry n is
            ``min(backoff_max_s, backoff_s * 2**(n-1)) * (1 + U(0, backoff_jitter))``.
        retry_after_max_s: a server's ``Retry-After`` is waited for up to this long (longer ones are cut to it).
        max_reply_bytes: a reply body (decoded) larger than this is a service fault, not read further.
        finish_reasons: the ``finish_reason`` values of a whole reply (default ``[stop]``); any other (``length``:
            cut at ``max_tokens``, ``content_filter``, ...) is a service fault named in the error, retried, never
            cached or scored. A reply without a ``finish_reason`` is taken as whole.
        image_format: ``png`` (lossless, overlay colours stay exact) or ``jpeg`` (overlays and the map as JPEG).
        jpeg_quality: quality for ``jpeg``.
        original_bytes: send an unmodified frame's file bytes unchanged when they are already in ``image_format``
            (an A2A JPEG with ``jpeg``): no decode, no re-encode, and the model sees the benchmark's exact bytes.
        max_concurrency: requests in flight to this server/model, shared by every role and episode using it.
        transport: ``http`` or ``sdk``, both the one client described in the module docstring (kept for configs).
        image_detail: optional OpenAI ``detail`` field (``low``/``high``/``auto``); omitted when ``None``.
        temperature, max_tokens: defaults used when a call passes no ``GenerationConfig``.
        max_tokens_field: request field for the token limit (``max_completion_tokens`` for models that want it).
        extra_body: extra JSON fields merged into each request (server-specific options).
        source_bytes: send every frame that has file bytes as those bytes in their own format (an A2A JPEG as
            JPEG even with ``image_format`` png), drawn images (overlays, the map) in ``image_format``: what the
            released code sends (each image's file).
        sampling: the sampling fields sent (of ``temperature``, ``max_tokens``, ``top_p``, ``seed``; the last two only
            when set); ``None``: all of them. The released code's planner sends none, its decider ``[temperature]``.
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
        transport: str = "http",
        retry_after_max_s: float = 60.0,
        max_reply_bytes: int = 32 * 2**20,
        sampling: list[str] | None = None,
        source_bytes: bool = False,
        finish_reasons: list[str] | None = None,
    ) -> None:
        require_extra(f"the OpenAI-compatible backend ({model})", "openai", "urllib3", "tenacity")
        if transport not in ("sdk", "http"):
            raise ValueError(f"transport must be http or sdk, got {transport!r}")
        if base_url is not None:
            u = urllib.parse.urlsplit(base_url)
            if u.scheme not in ("http", "https") or not u.hostname:
                raise ValueError(f"base_url must be http(s)://host[:port]/path, got {u.scheme}://{u.hostname}...")
            if u.query or u.fragment or base_url.rstrip().endswith(("?", "#")):
                raise ValueError("base_url must not have a query string or fragment (?... / #...): "
                                 f"{u.scheme}://{u.hostname}{u.path} is the API root the endpoint path is added to")
        self.transport = transport
        fmt = image_format.lower().lstrip(".")
        if fmt not in ("png", "jpeg", "jpg"):
            raise ValueError(f"image_format must be png or jpeg, got {image_format!r}")
        if max_retries < 0:
            raise ValueError("max_retries must be >= 0")
        if int(max_reply_bytes) < 1:
            raise ValueError("max_reply_bytes must be >= 1")
        self.model = model
        self.base_url = base_url
        self.api_key_env = api_key_env
        self.timeout_s = float(timeout_s)
        self.max_retries = int(max_retries)
        self.backoff_s = float(backoff_s)
        self.backoff_max_s = float(backoff_max_s)
        self.backoff_jitter = float(backoff_jitter)
        self.retry_after_max_s = float(retry_after_max_s)
        self.max_reply_bytes = int(max_reply_bytes)
        self.finish_reasons = tuple(str(r) for r in (finish_reasons if finish_reasons is not None else ["stop"]))
        if not self.finish_reasons:
            raise ValueError("finish_reasons must name at least one finish_reason (e.g. [stop])")
        self.image_format = "jpeg" if fmt == "jpg" else fmt
        self.jpeg_quality = int(jpeg_quality)
        self.image_detail = image_detail
        self.default_gen = GenerationConfig(temperature=temperature, max_tokens=max_tokens)
        self.max_tokens_field = max_tokens_field
        bad = sorted(set(sampling or ()) - set(SAMPLING_FIELDS))
        if bad:
            raise ValueError(f"sampling fields must be among {SAMPLING_FIELDS}, got {bad}")
        self.sampling = None if sampling is None else tuple(sampling)
        self.source_bytes = bool(source_bytes)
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
            "incomplete": 0,  # replies cut short (finish_reason other than stop): faults, retried, never used
            "other_model": 0,  # replies in the name of another model than ``model``
        }
        self._client: _Client | None = None
        self._lock = threading.Lock()
        self._cancel = threading.Event()
        self._reported: dict[tuple[str, str | None], int] = {}  # (model, system_fingerprint) the server replied with
        self._share: RoleShare | None = None
        self._models_seen: set[str] = set()  # other models that answered (one warning each)

    @property
    def gate(self) -> ServerGate:
        return self.share.gate

    @property
    def share(self) -> RoleShare:
        """This backend's (this role's) share of its server's gate, joined on first use (and again after
        ``reset_gates``)."""
        gate = server_gate(self.base_url)
        s = self.__dict__.get("_share")
        if s is None or s.gate is not gate:
            s = self._share = gate.share(self.max_concurrency)
        return s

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
        state.update(_client=None, _lock=None, _cancel=None, _share=None, _models_seen=None)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._lock = threading.Lock()
        self._cancel = threading.Event()
        self._models_seen = set()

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
        """Create the client now (reads the key), so a missing key fails before any episode runs."""
        with self._lock:
            if self._client is None:
                self._client = _Client(self.url, self._read_key(), self.max_concurrency)
        return self

    def cancel(self) -> None:
        """Stop at once: no new request or retry starts, waits for the gate or a backoff end, requests in flight are
        cut (their sockets shut down). Each affected ``chat`` raises ``RequestCancelled``. For good: make a new
        backend to go on."""
        self._cancel.set()
        self.gate.wake()
        if self._client is not None:
            self._client.abort()

    def close(self) -> None:
        """``cancel()``, then close the pool's connections."""
        self.cancel()
        client = self._client
        if client is not None:
            client.pool.clear()

    def _redact(self, text: str) -> str:
        """Scrub the key from text we log or raise (a misbehaving server may echo credentials back)."""

        key = getattr(self._client, "api_key", None)
        if isinstance(key, str) and key and key != DUMMY_API_KEY:
            text = text.replace(key, "***")
        return scrub(text)

    @property
    def url(self) -> str:
        """The API root requests go to (for messages)."""
        return (self.base_url or OPENAI_URL).rstrip("/")

    def cache_identity(self, model: str | None = None) -> str:
        """Every setting that changes what the server sees or answers (for the reply-cache key): the model id,
        the image encoding and detail, the token-limit field and the extra body without secret-looking keys.
        Transport settings (base_url, timeouts, retries, backoff, concurrency) are left out. Made once per set of
        values (it is part of every call's key). ``model``: the identity as if that model were configured (where
        a reply another model gave is kept)."""
        if model is not None and model != self.model:
            return self._identity(model)
        settings = (self.model, self.image_format, self.jpeg_quality, self.original_bytes, self.image_detail,
                    self.max_tokens_field, repr(self.extra_body), self.sampling, self.source_bytes)
        memo = self.__dict__.get("_identity_memo")
        if memo is not None and memo[0] == settings:
            return memo[1]
        ident = self._identity(self.model)
        self.__dict__["_identity_memo"] = (settings, ident)
        return ident

    def _identity(self, model: str) -> str:
        body = {k: v for k, v in (self.extra_body or {}).items() if not is_secret_key(k)}
        return json.dumps({
            "model": model, "image_format": self.image_format,
            "jpeg_quality": self.jpeg_quality if self.image_format == "jpeg" else None,
            "original_bytes": self.original_bytes,  # an A2A frame sent as its own JPEG, not re-encoded
            "image_detail": self.image_detail, "max_tokens_field": self.max_tokens_field, "extra_body": body,
            **({"sampling": list(self.sampling)} if self.sampling is not None else {}),
            **({"source_bytes": True} if self.source_bytes else {}),
        }, sort_keys=True, default=str)

    # ------------------------------------------------------------------ request building

    def _image_url(self, img, ascii: bool = False) -> "str | bytes":
        """A data URL (``ascii``: its ASCII bytes, no text made); for a ``Frame`` built once per (format, quality,
        original) and kept on the frame, so the decider, the classifier, a rethink and every retry reuse it."""
        fmt, q, orig = self.image_format, self.jpeg_quality, self.original_bytes
        if self.source_bytes and isinstance(img, Frame) and img.source is not None and img.source_format:
            fmt, orig = img.source_format, True
        if isinstance(img, Frame):
            return img.url_ascii(fmt, q, orig) if ascii else img.data_url(fmt, q, orig)
        return data_url_ascii(encode_array(img, fmt, q), fmt) if ascii else make_data_url(encode_array(img, fmt, q), fmt)

    def to_openai_messages(self, messages: list[Message], blobs: list | None = None) -> list[dict[str, Any]]:
        """Our messages -> the API's. Text-only messages use a plain string (some servers accept nothing else).
        With ``blobs`` (a list) each image URL is ``BLOB_MARK`` in the result and its data URL's ASCII bytes are
        appended to ``blobs``, in order, for ``encode_body`` to splice in."""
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

    def request_body(self, messages: list[Message], gen: GenerationConfig) -> bytes:
        """The JSON body of ``POST /chat/completions`` for these messages and settings, as sent."""
        blobs: list = []
        sent = SAMPLING_FIELDS if self.sampling is None else self.sampling
        body: dict[str, Any] = {
            "model": self.model,
            "messages": self.to_openai_messages(messages, blobs),
        }
        if "temperature" in sent:
            body["temperature"] = gen.temperature
        if gen.top_p is not None and "top_p" in sent:
            body["top_p"] = gen.top_p
        if gen.seed is not None and "seed" in sent:
            body["seed"] = gen.seed
        limit = "max_tokens" in sent
        if limit and self.max_tokens_field == "max_tokens":
            body["max_tokens"] = gen.max_tokens
        elif limit and self.max_tokens_field == "max_completion_tokens":
            body["max_completion_tokens"] = gen.max_tokens
        body.update(self.extra_body or {})
        if limit and self.max_tokens_field not in ("max_tokens", "max_completion_tokens"):
            body[self.max_tokens_field] = gen.max_tokens  # a server-specific field name, after the extra body
        return encode_body(body, blobs)

    # ------------------------------------------------------------------ one attempt

    def _session(self) -> _Client:
        if self._client is None:
            self.load()
        return self._client  # type: ignore[return-value]

    def _fault(self, e: BaseException, att: _Attempt, timeout_s: float, what: str) -> Exception:
        """What a transport error in an attempt means: cancelled, past its deadline, or another fault."""
        if self._cancel.is_set():
            return RequestCancelled(f"{self.name}: cancelled")
        if att.expired or _timed_out(e):
            return ServiceFault(f"no {what} within {timeout_s:g} s", timed_out=True)
        r = _reason(e)
        return ServiceFault(f"{type(r).__name__}: {r}")

    def _read(self, resp, deadline: float, timeout_s: float, att: _Attempt) -> bytes:
        """The body of ``resp`` (decoded), against ``deadline`` and ``max_reply_bytes``. Whatever happens, a
        connection with bytes left unread is closed, never reused."""
        import urllib3.exceptions

        sock = getattr(resp.connection, "sock", None)
        chunks, size, done = [], 0, False
        try:
            while True:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise ServiceFault(f"no complete reply within {timeout_s:g} s", timed_out=True)
                if sock is not None and hasattr(sock, "settimeout"):
                    sock.settimeout(left)  # the next read ends at the deadline, however the bytes trickle in
                chunk = resp.read1(READ_BYTES)  # one socket read at most: read() waits for the whole amount
                if not chunk:
                    if att.expired:  # the watchdog shut the socket: an end of stream that is no end of reply
                        raise ServiceFault(f"no complete reply within {timeout_s:g} s", timed_out=True)
                    done = True
                    return b"".join(chunks)
                size += len(chunk)
                if size > self.max_reply_bytes:
                    raise ServiceFault(f"reply body larger than max_reply_bytes={self.max_reply_bytes}")
                chunks.append(chunk)
        except (urllib3.exceptions.HTTPError, OSError, http.client.HTTPException, ValueError) as e:
            raise self._fault(e, att, timeout_s, "complete reply") from None
        finally:
            att.finish()  # before the connection can go back to the pool: a late watchdog leaves it alone
            if sock is not None and hasattr(sock, "settimeout"):
                try:  # urllib3 sets a reused connection's timeout only after sending: not our shrunken one
                    sock.settimeout(timeout_s)
                except OSError:
                    pass
            if not done:
                resp.close()  # closes the connection: its unread bytes never reach another request
            resp.release_conn()

    def _send(self, method: str, path: str, body: bytes | None, timeout_s: float) -> tuple[int, Any, bytes]:
        """(status, headers, body) of one request, redirects followed; raises ``ServiceFault`` for no answer.
        The watchdog shuts the attempt's socket at ``timeout_s``, headers and interim replies included."""
        import urllib3

        c = self._session()
        deadline = time.monotonic() + timeout_s
        att = _Attempt()
        c.local.attempt = att
        dog = WATCHDOG.at(deadline, att.expire)
        try:
            try:
                resp = c.pool.request(method, c.base + path, body=body, headers=c.headers, retries=c.retries,
                                      timeout=urllib3.Timeout(total=timeout_s), preload_content=False,
                                      decode_content=True)
            except (urllib3.exceptions.HTTPError, OSError, http.client.HTTPException, ValueError) as e:
                att.finish()
                raise self._fault(e, att, timeout_s, "reply") from None
            return resp.status, resp.headers, self._read(resp, deadline, timeout_s, att)
        finally:
            WATCHDOG.cancel(dog)
            c.local.attempt = None

    def _attempt(self, body: bytes) -> tuple[str, int, int, str]:
        if self._cancel.is_set():
            raise RequestCancelled(f"{self.name}: cancelled")
        share = self.share
        gate = share.gate
        if not gate.acquire(share, self._cancel):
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
                *result, fingerprint = parse_reply_full(raw, self.finish_reasons)
            except IncompleteReply:
                self._bump("incomplete")
                raise
            with self._lock:
                key = (result[3], fingerprint)
                self._reported[key] = self._reported.get(key, 0) + 1
            ok = True
            return tuple(result)
        finally:
            gate.release(share, ok=ok)  # the slot is free before any backoff sleep

    # ------------------------------------------------------------------ retries

    def _delay(self, retry_index: int, retry_after: float | None) -> float:
        d = min(self.backoff_max_s, self.backoff_s * (2 ** (retry_index - 1)))
        d *= 1.0 + random.uniform(0.0, self.backoff_jitter)
        if retry_after is not None:
            d = max(d, min(retry_after, self.retry_after_max_s))
        return d

    def _wait(self, state) -> float:
        """tenacity's wait: the pause before the next attempt. A push-back (429/503) pauses the whole pool
        instead, and this request then waits in ``acquire`` with the rest."""
        exc = state.outcome.exception()
        exc.delay = self._delay(state.attempt_number, exc.retry_after)
        if exc.status in PUSHBACK_STATUS:
            self.gate.push_back(exc.delay)
            return 0.0
        return exc.delay

    def _before_sleep(self, state) -> None:
        exc = state.outcome.exception()
        self._bump("retries")
        log.warning("%s: attempt %d/%d failed (%s); retrying in %.2fs", self.name, state.attempt_number,
                    self.max_retries + 1, self._redact(str(exc))[:300], exc.delay)

    def identity(self) -> dict[str, Any]:
        """The configured model and what the server said it ran (manifest.json): each (model,
        system_fingerprint) its replies carried, with their count (replies from the cache carry none)."""
        with self._lock:
            seen = sorted(self._reported.items(), key=lambda kv: (kv[0][0], kv[0][1] or ""))
        return {"model": self.model, "base_url": self.base_url,
                "reported": [{"model": m, "system_fingerprint": f, "replies": n} for (m, f), n in seen]}

    def _bump(self, key: str, n: int = 1) -> None:
        with self._lock:
            self.stats[key] += n

    def chat(self, messages: list[Message], gen: GenerationConfig | None = None) -> ChatReply:
        import tenacity

        gen = gen or self.default_gen
        self._session()
        body = self.request_body(messages, gen)
        self._bump("calls")
        attempts = self.max_retries + 1
        t0 = time.perf_counter()
        retrying = tenacity.Retrying(
            stop=tenacity.stop_after_attempt(attempts),
            wait=self._wait,
            retry=tenacity.retry_if_exception_type(ServiceFault),
            before_sleep=self._before_sleep,
            sleep=self._cancel.wait,  # a backoff ends at once on cancel(); the next attempt then stops
            reraise=True,
        )
        try:
            text, pt, ct, model = retrying(self._attempt, body)
        except ServiceFault as last:
            self._bump("infra_errors")
            reason = self._redact(str(last))[:300]
            log.error("%s: giving up after %d attempts (%s)", self.name, attempts, reason)
            raise InfrastructureError(
                f"{self.name} at {self.url}: service failed after {attempts} attempts; last error: {reason}"
            ) from None
        self._bump("prompt_tokens", pt)
        self._bump("completion_tokens", ct)
        if model and not self.same_model(model):
            self._other_model(model)
        return ChatReply(text=text, prompt_tokens=pt, completion_tokens=ct, latency_s=time.perf_counter() - t0,
                         model=model or self.model)

    def same_model(self, answered: str) -> bool:
        """Whether a reply in the name of ``answered`` is from the configured ``model``: the same name, or that
        name with a dated snapshot (the OpenAI API answers ``gpt-4.1-mini`` as ``gpt-4.1-mini-2025-04-14``)."""
        return answered == self.model or re.fullmatch(re.escape(self.model) + r"-\d{4}-\d{2}-\d{2}", answered) is not None

    def _other_model(self, answered: str) -> None:
        self._bump("other_model")
        with self._lock:
            first = answered not in self._models_seen
            self._models_seen.add(answered)
        if first:  # once per model and backend (per run): the reply cache keeps such replies under that model
            log.warning("%s at %s: the reply came from model %s, not %s (kept in the reply cache under %s)",
                        self.name, self.url, ascii(answered)[1:-1][:120], self.model, ascii(answered)[1:-1][:120])

    def answered_identity(self, reply: ChatReply) -> str | None:
        """For the reply cache: the identity to store ``reply`` under when another model than ``model``
        answered (``cache_identity`` with that model's name), else ``None`` (the configured identity)."""
        if not reply.model or self.same_model(reply.model):
            return None
        return self.cache_identity(model=reply.model)

    def chat_batch(self, requests: list[ChatRequest]) -> list[ChatReply]:
        # The gate bounds what reaches the server whatever batch_concurrency is.
        if len(requests) <= 1 or self.batch_concurrency == 1:
            return [self.chat(r.messages, r.gen) for r in requests]
        self._session()
        # A server batches concurrent requests itself (vLLM continuous batching); order is preserved.
        with ThreadPoolExecutor(max_workers=min(self.batch_concurrency, len(requests))) as pool:
            return list(pool.map(lambda r: self.chat(r.messages, r.gen), requests))

    def get(self, path: str, timeout_s: float) -> tuple[int, bytes]:
        """``GET <url>/<path>`` through this backend's client (pre-flight): (status, body). Raises
        ``ServiceUnreachable`` when no HTTP answer came (``timed_out`` when none came within ``timeout_s``)."""
        try:
            status, _, raw = self._send("GET", "/" + path.lstrip("/"), None, timeout_s)
        except ServiceFault as e:
            raise ServiceUnreachable(self._redact(str(e)), timed_out=e.timed_out) from None
        return status, raw


MAX_TOKENS_COUNT = 10**12  # a usage figure above this is not a token count


class IncompleteReply(ServiceFault):
    """A 200 whose reply was cut short (``finish_reason`` ``length``, ``content_filter``, ...): not a whole
    answer, so a fault (retried, never cached, never scored); ``finish_reason`` names why."""

    def __init__(self, message: str, finish_reason: str):
        super().__init__(message)
        self.finish_reason = finish_reason


def _token_count(usage: dict, field: str) -> int:
    v = usage.get(field)
    if v is None:
        return 0
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 <= v <= MAX_TOKENS_COUNT or v != int(v):
        raise ServiceFault(f"usage.{field} is not a token count: {ascii(v)[:60]}")
    return int(v)


def _utf8(value: str, what: str) -> str:
    try:
        value.encode("utf-8")
    except UnicodeEncodeError:  # a lone surrogate (\ud800) from a JSON escape: no file or cache could hold it
        raise ServiceFault(f"{what} is not valid Unicode (a lone surrogate)") from None
    return value


def parse_reply(raw: bytes, finish_reasons: "tuple[str, ...] | list[str]" = ("stop",)) -> tuple[str, int, int, str]:
    """A 2xx body -> (text, prompt_tokens, completion_tokens, model); ``ServiceFault`` unless it is a whole chat
    completion with text content. Faults: not JSON (or nested too deep to parse), no choices, no message, content
    missing or null, an error object, usage figures that are not token counts, text that is not valid Unicode;
    ``IncompleteReply`` when ``finish_reason`` is not one of ``finish_reasons`` (a reply without one is taken as
    whole: such a server cannot say). Whatever else reading the body raises is a ``ServiceFault`` too, never a
    run error."""
    return parse_reply_full(raw, finish_reasons)[:4]


def parse_reply_full(raw: bytes, finish_reasons: "tuple[str, ...] | list[str]" = ("stop",)
                     ) -> tuple[str, int, int, str, str | None]:
    """``parse_reply`` plus the body's ``system_fingerprint`` (None when the server sends none)."""
    try:
        return _parse_reply(raw, tuple(finish_reasons))
    except ServiceFault:
        raise
    except Exception as e:  # RecursionError (deep JSON), ValueError, TypeError, OverflowError, UnicodeError, ...
        raise ServiceFault(f"unreadable reply body ({len(raw)} bytes): {type(e).__name__}") from None


def _parse_reply(raw: bytes, finish_reasons: tuple[str, ...]) -> tuple[str, int, int, str, str | None]:
    try:
        body = json.loads(raw)
    except RecursionError:
        raise ServiceFault(f"reply body is JSON nested too deep to read ({len(raw)} bytes)") from None
    except (ValueError, UnicodeDecodeError):
        raise ServiceFault(f"reply body is not JSON ({len(raw)} bytes)") from None
    if not isinstance(body, dict):
        raise ServiceFault(f"reply body is {type(body).__name__}, not an object")
    if body.get("error"):
        raise ServiceFault(f"error object in a 2xx reply: {ascii(body['error'])[:200]}")
    choices = body.get("choices")
    if not isinstance(choices, list) or not choices:
        raise ServiceFault("no choices in reply body")
    choice = choices[0]
    message = choice.get("message") if isinstance(choice, dict) else None
    if not isinstance(message, dict):
        raise ServiceFault("first choice has no message")
    text = message.get("content")
    if not isinstance(text, str):  # missing or null (a refusal, a server fault): nothing to judge
        raise ServiceFault(f"message content is {type(text).__name__}, not text")
    reason = choice.get("finish_reason")
    if reason is not None and reason not in finish_reasons:
        name = ascii(reason)[:60] if not isinstance(reason, str) else ascii(reason)[1:-1][:60]
        raise IncompleteReply(f"reply not whole: finish_reason={name} (finish_reasons accepts "
                              f"{', '.join(finish_reasons)})", name)
    usage = body.get("usage")
    usage = usage if isinstance(usage, dict) else {}
    model = body.get("model")
    model = model if isinstance(model, str) else ""
    fp = body.get("system_fingerprint")
    fp = _utf8(fp, "system_fingerprint") if isinstance(fp, str) and fp else None
    return (_utf8(text, "message content"), _token_count(usage, "prompt_tokens"),
            _token_count(usage, "completion_tokens"), _utf8(model, "model name"), fp)


# Stands for an image's data URL in a request body until the body is encoded (``encode_body``): an invisible
# separator and a nonce drawn once per process, so never in a prompt by chance (and checked all the same).
BLOB_MARK = "\u2063" + _secrets.token_hex(8)


def encode_body(body: dict[str, Any], blobs: list[bytes]) -> bytes:
    """``json.dumps(body, ensure_ascii=False, separators=(",", ":"))`` as UTF-8, where ``body`` holds ``BLOB_MARK``
    for each of ``blobs`` (data URLs' ASCII bytes, JSON-safe by construction) in order: they are spliced in rather
    than scanned by the encoder (~70 MB/s; a classifier body of 1+m images is ~560 kB: 8 ms, spliced ~0.3 ms)."""
    skeleton = json.dumps(body, ensure_ascii=False, separators=(",", ":"))
    if not blobs:
        return skeleton.encode("utf-8")
    pieces = skeleton.split(BLOB_MARK)
    if len(pieces) != len(blobs) + 1:  # the mark turned up elsewhere (a prompt): encode plainly
        plain = _restore(body, iter(blobs))
        return json.dumps(plain, ensure_ascii=False, separators=(",", ":")).encode("utf-8")
    out = [pieces[0].encode("utf-8")]
    for blob, piece in zip(blobs, pieces[1:]):
        out.append(blob)
        out.append(piece.encode("utf-8"))
    return b"".join(out)


def _restore(o: Any, blobs) -> Any:
    """A copy of a body with each image URL that is ``BLOB_MARK`` replaced by the next of ``blobs`` (in document
    order; the mark in any other place, a prompt's text say, stays)."""
    if isinstance(o, dict):
        return {k: DataURL.of(next(blobs)) if k == "url" and v == BLOB_MARK else _restore(v, blobs)
                for k, v in o.items()}
    if isinstance(o, list):
        return [_restore(v, blobs) for v in o]
    return o
