"""A raw-socket HTTP server for tests that need exact, hostile bytes on the wire.

Each request (head read to the blank line, body by ``Content-Length``) gets the next action of the script;
``None`` or an exhausted script answers a whole chat completion saying ``reply <n>`` (the n-th request). An action
is ``bytes`` (sent as they are, then the connection is kept) or a callable ``action(conn) -> "close" | None`` given a
``Conn`` (its socket, the request number, the server's stop event). Binds 127.0.0.1 on a free port; ``close()``
stops every loop an action runs (they check ``conn.stopped``) and the accept loop.
"""

from __future__ import annotations

import json
import re
import socket
import threading
import time
from dataclasses import dataclass


def completion(text: str, model: str = "m", finish_reason: str | None = "stop", usage: object = None) -> bytes:
    """A chat-completion body; ``usage`` as given (any JSON value), left out when ``None``."""
    choice: dict = {"index": 0, "message": {"role": "assistant", "content": text}}
    if finish_reason is not None:
        choice["finish_reason"] = finish_reason
    body: dict = {"object": "chat.completion", "model": model, "choices": [choice]}
    if usage is not None:
        body["usage"] = usage
    return json.dumps(body).encode()


def response(payload: bytes, status: bytes = b"200 OK", extra: bytes = b"") -> bytes:
    """An HTTP/1.1 response carrying ``payload`` with its exact Content-Length."""
    return b"HTTP/1.1 %s\r\nContent-Type: application/json\r\nContent-Length: %d\r\n%s\r\n%s" % (
        status, len(payload), extra, payload)


@dataclass
class Conn:
    sock: socket.socket
    n: int  # this request's number, from 1
    stop: threading.Event

    @property
    def stopped(self) -> bool:
        return self.stop.is_set()

    def send(self, data: bytes) -> bool:
        """Send ``data``; False once the client has gone (reset, shut down) or the server is closing."""
        if self.stopped:
            return False
        try:
            self.sock.sendall(data)
            return True
        except OSError:
            return False

    def pause(self, seconds: float) -> bool:
        """Sleep ``seconds`` unless the server closes first; False when it does."""
        return not self.stop.wait(seconds)


class RawServer:
    def __init__(self, script=()):
        self.script = list(script)
        self.requests: list[tuple[bytes, bytes]] = []  # (head, body) of each request, in arrival order
        self.connections = 0
        self.closed = 0  # connections this server has closed (their FIN or RST is on the wire)
        self.stop = threading.Event()
        self._lock = threading.Lock()
        self.sock = socket.create_server(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.url = f"http://127.0.0.1:{self.port}/v1"
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        while not self.stop.is_set():
            try:
                s, _ = self.sock.accept()
            except OSError:
                return
            self.connections += 1
            threading.Thread(target=self._serve, args=(s,), daemon=True).start()

    def _serve(self, s: socket.socket) -> None:
        buf = b""
        try:
            with s:
                while not self.stop.is_set():
                    while b"\r\n\r\n" not in buf:
                        chunk = s.recv(65536)
                        if not chunk:
                            return
                        buf += chunk
                    head, buf = buf.split(b"\r\n\r\n", 1)
                    m = re.search(rb"(?im)^content-length:\s*(\d+)", head)
                    n = int(m.group(1)) if m else 0
                    while len(buf) < n:
                        chunk = s.recv(65536)
                        if not chunk:
                            return
                        buf += chunk
                    body, buf = buf[:n], buf[n:]
                    with self._lock:
                        self.requests.append((head, body))
                        k = len(self.requests)
                        action = self.script.pop(0) if self.script else None
                    if action is None:
                        s.sendall(response(completion(f"reply {k}")))
                    elif isinstance(action, bytes):
                        s.sendall(action)
                    elif action(Conn(s, k, self.stop)) == "close":
                        return
        except OSError:
            pass
        finally:
            with self._lock:
                self.closed += 1

    def close(self) -> None:
        self.stop.set()
        self.sock.close()


def continue_flood(every_s: float = 0.5, for_s: float = 120.0):
    """An action: ``100 Continue`` every ``every_s`` seconds, never a final answer (until the client goes)."""

    def act(conn: Conn):
        end = time.monotonic() + for_s
        while time.monotonic() < end and conn.send(b"HTTP/1.1 100 Continue\r\n\r\n") and conn.pause(every_s):
            pass
        return "close"

    return act


def trickled_headers(every_s: float = 1.0, for_s: float = 120.0):
    """An action: a status line, then one header byte every ``every_s`` seconds (the header never ends)."""

    def act(conn: Conn):
        end = time.monotonic() + for_s
        if not conn.send(b"HTTP/1.1 200 OK\r\nX-Slow: "):
            return "close"
        while time.monotonic() < end and conn.pause(every_s) and conn.send(b"a"):
            pass
        return "close"

    return act


def hold(release: threading.Event, text: str = "held"):
    """An action: answer only once ``release`` is set (to see how many requests are in flight at once)."""

    def act(conn: Conn):
        while not release.wait(0.05):
            if conn.stopped:
                return "close"
        conn.send(response(completion(f"{text} {conn.n}")))
        return None

    return act
