"""One HTTP attempt with a deadline on the whole of it, over a urllib3 keep-alive pool (``Client.send``).

urllib3 never reuses a connection with unread bytes, follows redirects (at most 5, ``Authorization`` dropped across
hosts), decodes gzip / deflate, checks TLS and takes proxies from ``HTTP(S)_PROXY`` / ``NO_PROXY``. Its timeouts bound
each socket read, not a request (``100 Continue`` every 0.5 s never times out), so one daemon thread per process
(``WATCHDOG``) shuts an attempt's sockets at its deadline (``Attempt.expire``), which ends the read it is blocked
in. ``abort()`` shuts every socket (cancellation).
"""

from __future__ import annotations

import heapq
import http.client
import itertools
import logging
import socket
import threading
import time
import urllib.request
import weakref
from typing import Any, Callable

from tea.vlm.reply import ServiceFault

log = logging.getLogger(__name__)


def shut(conn) -> None:
    """Shut down ``conn``'s socket both ways: a thread blocked reading it wakes at once (a close would not wake it).
    The plain socket's shutdown, under a TLS one too (``SSLSocket.shutdown`` drops TLS state the reader still uses)."""
    try:
        socket.socket.shutdown(conn.sock, socket.SHUT_RDWR)
    except (AttributeError, OSError, TypeError, ValueError):  # no socket (yet, or any more)
        pass


class Watchdog:
    """Calls ``fn`` of each ``at(when, fn)`` at its time, from one daemon thread, unless the entry it returned
    (``[when, seq, fn]``) had ``fn`` set to None first."""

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

    def _run(self) -> None:
        while True:
            with self._cond:
                while not self._heap or self._heap[0][0] > time.monotonic():
                    self._cond.wait(self._heap[0][0] - time.monotonic() if self._heap else None)
                fn = heapq.heappop(self._heap)[2]
            try:
                if fn is not None:
                    fn()
            except Exception:  # noqa: BLE001 - one failed shutdown must not stop the watchdog
                log.debug("watchdog callback failed", exc_info=True)


WATCHDOG = Watchdog()


class Attempt:
    """The connections one attempt uses (``add``, from the connection's own hooks). ``expire`` (the deadline) shuts
    them down; after ``finish`` (before a connection goes back to the pool) a late ``expire`` does nothing, and a
    connection another attempt has taken since is never touched."""

    __slots__ = ("conns", "expired", "done", "lock")

    def __init__(self) -> None:
        self.conns: list = []
        self.expired = self.done = False
        self.lock = threading.Lock()

    def add(self, conn) -> None:
        with self.lock:
            if not self.done:
                conn._tea_attempt = self
                self.conns.append(conn)
                if self.expired:
                    shut(conn)

    def expire(self) -> None:
        with self.lock:
            if not self.done:
                self.expired = True
                for conn in self.conns:
                    if conn._tea_attempt is self:
                        shut(conn)

    def finish(self) -> None:
        with self.lock:
            self.done = True


class Client:
    """The connection pool, the endpoint and the request headers (the only holder of the key). Every connection
    to the server is a ``Tracked`` one (urllib3's ``ConnectionCls`` hook), so that the attempt using it can shut it
    at its deadline and ``abort()`` can shut them all."""

    def __init__(self, base_url: str, api_key: str, maxsize: int):
        import urllib3

        try:
            ("Bearer " + api_key).encode("latin-1")
        except UnicodeEncodeError:
            raise ValueError("the API key has characters an HTTP header cannot carry") from None
        self.base, self.api_key = base_url.rstrip("/"), api_key
        u = urllib3.util.parse_url(self.base)
        proxies = urllib.request.getproxies()
        proxy = proxies.get(u.scheme or "http") or proxies.get("all")
        kw = {"num_pools": 4, "maxsize": max(1, int(maxsize)), "block": False}  # the gate bounds what is in flight
        bypass = urllib.request.proxy_bypass(u.netloc or "")
        self.pool = urllib3.ProxyManager(proxy, **kw) if proxy and not bypass else urllib3.PoolManager(**kw)
        self.headers = {"Content-Type": "application/json", "Accept": "application/json",
                        "Authorization": f"Bearer {api_key}", **urllib3.util.make_headers(accept_encoding=True)}
        self.retries = urllib3.Retry(total=None, connect=0, read=0, status=0, other=0, redirect=5,
                                     raise_on_redirect=True, raise_on_status=False)
        self.conns: weakref.WeakSet = weakref.WeakSet()
        self.lock = threading.Lock()
        self.local = threading.local()  # .attempt: the attempt this thread is making
        pool, client = self.pool.connection_from_url(self.base), self

        class Tracked(pool.ConnectionCls):
            def connect(self):
                super().connect()
                with client.lock:
                    client.conns.add(self)
                client.watch(self)  # a socket made after the deadline passed is shut at once

            def request(self, *args, **kwargs):
                client.watch(self)
                return super().request(*args, **kwargs)

        pool.ConnectionCls = Tracked

    def watch(self, conn) -> None:
        att = getattr(self.local, "attempt", None)
        if att is not None:
            att.add(conn)

    def abort(self) -> None:
        """Shut down every socket to the server: a thread blocked reading a reply wakes at once."""
        with self.lock:
            conns = list(self.conns)
        for conn in conns:
            shut(conn)

    def send(self, method: str, path: str, body: bytes | None, timeout_s: float, max_bytes: int) -> tuple[int, Any, bytes]:
        """(status, headers, body) of one attempt, redirects followed, within ``timeout_s`` and ``max_bytes``;
        ``ServiceFault`` when no whole answer came. A connection with bytes left unread is closed, never reused."""
        import urllib3
        import urllib3.exceptions as ue

        errors = (ue.HTTPError, OSError, http.client.HTTPException, ValueError)
        att = self.local.attempt = Attempt()
        dog = WATCHDOG.at(time.monotonic() + timeout_s, att.expire)
        resp, whole, chunks, size = None, False, [], 0
        try:
            resp = self.pool.request(method, self.base + path, body=body, headers=self.headers, retries=self.retries,
                                     timeout=urllib3.Timeout(total=timeout_s), preload_content=False,
                                     decode_content=True)
            while chunk := resp.read1(65536):  # one socket read at most: read(n) waits for all n
                size += len(chunk)
                if size > max_bytes:
                    raise ServiceFault(f"reply body larger than max_reply_bytes={max_bytes}")
                chunks.append(chunk)
            if att.expired:  # the watchdog shut the socket: an end of stream that is no end of reply
                raise ServiceFault(f"no complete reply within {timeout_s:g} s", timed_out=True)
            whole = True
            return resp.status, resp.headers, b"".join(chunks)
        except errors as e:
            r = getattr(e, "reason", None) or e  # under urllib3's MaxRetryError: what really happened
            # a refused connect is a NewConnectionError, which urllib3 2 derives from ConnectTimeoutError
            timed_out = isinstance(r, (ue.TimeoutError, TimeoutError)) and not isinstance(r, ue.NewConnectionError)
            if att.expired or timed_out:
                what = "complete reply" if resp is not None else "reply"
                raise ServiceFault(f"no {what} within {timeout_s:g} s", timed_out=True) from None
            raise ServiceFault(f"{type(r).__name__}: {r}") from None
        finally:
            att.finish()  # before the connection can go back to the pool: a late watchdog leaves it alone
            dog[2] = None
            self.local.attempt = None
            if resp is not None:
                if not whole:
                    resp.close()  # its unread bytes never reach another request
                resp.release_conn()

