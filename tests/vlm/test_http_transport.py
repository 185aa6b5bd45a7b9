"""The plain HTTP/1.1 transport (``transport: http``): response framing, keep-alive, reconnects and faults, against
raw sockets that send exactly the bytes a test scripts."""

import json
import socket
import struct
import threading
import time

import pytest

from tea.vlm.openai_backend import (
    ConnectionFault,
    HTTPStatusFault,
    _Conn,
    _HTTPTransport,
    _ProtocolError,
    read_response,
)


def _conn_with(data: bytes) -> _Conn:
    """A connection whose peer sent ``data`` and closed."""
    a, b = socket.socketpair()
    b.sendall(data)
    b.close()
    return _Conn(a)


def test_content_length_and_keep_alive():
    c = _conn_with(b"HTTP/1.1 200 OK\r\nContent-Length: 5\r\nX-A: 1\r\n\r\nhelloHTTP/1.1 204 No Content\r\n\r\n")
    status, headers, body, keep = read_response(c)
    assert (status, body, keep, headers["x-a"]) == (200, b"hello", True, "1")
    status, _, body, keep = read_response(c)  # the next response on the same connection
    assert (status, body, keep) == (204, b"", True)


def test_chunked_with_extensions_and_trailers():
    raw = (b"HTTP/1.1 200 OK\r\nTransfer-Encoding: chunked\r\n\r\n"
           b"4;ext=1\r\nWiki\r\n5\r\npedia\r\n0\r\nX-Trailer: t\r\n\r\n")
    status, _, body, keep = read_response(_conn_with(raw))
    assert (status, body, keep) == (200, b"Wikipedia", True)


def test_interim_100_then_final_response():
    raw = b"HTTP/1.1 100 Continue\r\n\r\nHTTP/1.1 200 OK\r\nContent-Length: 2\r\n\r\nok"
    assert read_response(_conn_with(raw))[2] == b"ok"


def test_http10_body_until_eof_and_connection_close():
    status, _, body, keep = read_response(_conn_with(b"HTTP/1.0 200 OK\r\n\r\nuntil the end"))
    assert (status, body, keep) == (200, b"until the end", False)
    assert read_response(_conn_with(b"HTTP/1.1 200 OK\r\nConnection: close\r\nContent-Length: 0\r\n\r\n"))[3] is False
    assert read_response(_conn_with(b"HTTP/1.0 200 OK\r\nConnection: keep-alive\r\nContent-Length: 0\r\n\r\n"))[3]


@pytest.mark.parametrize("raw", [
    b"SSH-2.0-OpenSSH\r\n\r\n",  # not HTTP
    b"HTTP/1.1 200 OK\r\nContent-Length: 10\r\n\r\nshort",  # closed mid-body
    b"HTTP/1.1 200 OK\r\nTransfer-Encoding: chunked\r\n\r\nzz\r\n",  # bad chunk size
    b"HTTP/1.1 200 OK\r\nno colon here\r\n\r\n",
    b"HTTP/1.1 200 OK\r\nContent-Le",  # closed inside the headers
])
def test_malformed_responses_are_protocol_errors(raw):
    with pytest.raises(_ProtocolError):
        read_response(_conn_with(raw))


class RawServer:
    """Accepts connections; each request (read by Content-Length) gets the next scripted action."""

    def __init__(self, script):
        self.script = list(script)
        self.requests: list[tuple[bytes, bytes]] = []  # (head, body)
        self.connections = 0
        self.sock = socket.create_server(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.url = f"http://127.0.0.1:{self.port}/v1"
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self):
        while True:
            try:
                s, _ = self.sock.accept()
            except OSError:
                return
            self.connections += 1
            threading.Thread(target=self._serve, args=(s,), daemon=True).start()

    def _serve(self, s):
        buf = b""
        with s:
            while True:
                while b"\r\n\r\n" not in buf:
                    chunk = s.recv(65536)
                    if not chunk:
                        return
                    buf += chunk
                head, buf = buf.split(b"\r\n\r\n", 1)
                n = int([ln.split(b":")[1] for ln in head.split(b"\r\n") if ln.lower().startswith(b"content-length")][0])
                while len(buf) < n:
                    buf += s.recv(65536)
                body, buf = buf[:n], buf[n:]
                self.requests.append((head, body))
                action = self.script.pop(0) if self.script else "ok"
                if action in ("ok", "ok_then_close", "ok_then_reset"):
                    payload = json.dumps({"choices": [{"message": {"content": f"reply {len(self.requests)}"}}]}).encode()
                    s.sendall(b"HTTP/1.1 200 OK\r\nContent-Length: %d\r\n\r\n%s" % (len(payload), payload))
                    if action == "ok_then_reset":  # linger 0: the close sends a reset instead of a FIN
                        s.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
                    if action != "ok":  # an idle keep-alive connection the server drops, unannounced
                        return
                elif action == "chunked_429":
                    s.sendall(b"HTTP/1.1 429 Too Many Requests\r\nRetry-After: 3\r\nTransfer-Encoding: chunked\r\n\r\n"
                              b"2\r\nno\r\n0\r\n\r\n")
                elif action == "drop":
                    return
                elif action == "reset":  # read the request, then reset the connection without a byte of reply
                    s.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
                    return

    def close(self):
        self.sock.close()


@pytest.fixture
def raw_server():
    servers = []

    def make(*script):
        servers.append(RawServer(script))
        return servers[-1]

    yield make
    for s in servers:
        s.close()


def test_requests_reuse_one_connection_and_carry_the_body(raw_server):
    srv = raw_server()
    t = _HTTPTransport(srv.url, "sk-x", 5.0)
    for i in range(1, 4):
        assert t.post({"model": "m", "i": i})["choices"][0]["message"]["content"] == f"reply {i}"
    assert srv.connections == 1
    head, body = srv.requests[0]
    lines = head.decode().split("\r\n")
    assert lines[0] == "POST /v1/chat/completions HTTP/1.1"
    assert f"Host: 127.0.0.1:{srv.port}" in lines and "Authorization: Bearer sk-x" in lines
    assert json.loads(body) == {"model": "m", "i": 1}


@pytest.mark.parametrize("drop", ["ok_then_close", "ok_then_reset"])
def test_an_idle_connection_closed_by_the_server_is_reopened_once(raw_server, drop):
    srv = raw_server(drop, "ok")
    t = _HTTPTransport(srv.url, "k", 5.0)
    t.post({"a": 1})
    time.sleep(0.05)  # the close (FIN or RST) reaches the client before its next request
    assert t.post({"a": 2})["choices"][0]["message"]["content"] == "reply 2"  # transparently on a new connection
    assert srv.connections == 2 and len(srv.requests) == 2


def test_a_reset_before_any_reply_on_a_reused_connection_is_retried_once(raw_server):
    srv = raw_server("ok", "reset", "ok")
    t = _HTTPTransport(srv.url, "k", 5.0)
    t.post({"a": 1})
    assert t.post({"a": 2})["choices"][0]["message"]["content"] == "reply 3"  # sent again on a new connection
    assert srv.connections == 2


def test_a_fresh_connection_dropped_without_reply_is_a_fault(raw_server):
    srv = raw_server("drop")
    with pytest.raises(ConnectionFault, match="without a response"):
        _HTTPTransport(srv.url, "k", 5.0).post({"a": 1})


def test_status_errors_keep_their_headers(raw_server):
    srv = raw_server("chunked_429", "ok")
    t = _HTTPTransport(srv.url, "k", 5.0)
    with pytest.raises(HTTPStatusFault) as info:
        t.post({"a": 1})
    assert info.value.status_code == 429 and info.value.headers["retry-after"] == "3"
    t.post({"a": 2})  # the connection stays usable after a chunked error body
    assert srv.connections == 1


def test_refused_connection_is_a_fault():
    s = socket.create_server(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    with pytest.raises(ConnectionFault):
        _HTTPTransport(f"http://127.0.0.1:{port}/v1", "k", 2.0).post({})


def test_bad_base_url_and_unsendable_key():
    with pytest.raises(ValueError, match="base_url"):
        _HTTPTransport("ftp://x/v1", "k", 1.0)
    with pytest.raises(ValueError, match="HTTP header") as info:
        _HTTPTransport("http://127.0.0.1:1/v1", "s\u00e9cr\u20acet", 1.0)
    assert "cr\u20ac" not in str(info.value)  # the key is never echoed
