"""The backend's HTTP client against raw sockets that send exactly the bytes a test scripts: keep-alive and stale
connections, replies sent twice or with a wrong length, trickling and oversized replies, gzip, redirects, proxies,
cancellation, and the request bytes themselves (against bodies captured from the transport this one replaced)."""

import gzip
import json
import logging
import re
import socket
import struct
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from tea.core.types import Frame
from tea.vlm.base import GenerationConfig, InfrastructureError, Message
from tea.vlm.gate import reset_gates
from tea.vlm.openai_backend import OpenAIChatModel, RequestCancelled
from tests.support.raw_server import RawServer as SharedRawServer, response

DATA = Path(__file__).parent / "data"


@pytest.fixture(autouse=True)
def _fresh(monkeypatch):
    for k in ("HTTP_PROXY", "http_proxy", "HTTPS_PROXY", "https_proxy", "ALL_PROXY", "all_proxy"):
        monkeypatch.delenv(k, raising=False)
    monkeypatch.setenv("NO_PROXY", "127.0.0.1,localhost")
    reset_gates()
    yield
    reset_gates()


def _reply(text: str) -> bytes:
    return json.dumps({"model": "m", "choices": [{"message": {"role": "assistant", "content": text}}]}).encode()


def _named(action):
    """A named action of this file's script as an action of the shared raw-socket server (tests.support)."""
    if action is None:
        action = "ok"
    return lambda conn: _act(conn.sock, action, _reply(f"reply {conn.n}"))


def RawServer(script):  # noqa: N802 (the shared server, given this file's named actions)
    return SharedRawServer([_named(a) for a in script])


def _act(s, action, payload):
    if action in ("ok", "ok_then_close", "ok_then_reset"):
        s.sendall(response(payload))
        if action == "ok_then_reset":  # linger 0: the close sends a reset instead of a FIN
            s.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
        return "close" if action != "ok" else None
    if action == "twice":  # the same reply twice, in one write: the second is never the next request's
        s.sendall(response(payload) * 2)
    elif action == "short_length":  # a Content-Length shorter than the body: the rest stays on the wire
        s.sendall(b"HTTP/1.1 200 OK\r\nContent-Length: %d\r\n\r\n%s" % (len(payload) - 5, payload))
    elif action == "null_content":
        s.sendall(response(json.dumps({"choices": [{"message": {"role": "assistant", "content": None}}]}).encode()))
    elif action == "trickle":  # headers at once, then one byte every 0.1 s
        data = response(payload + b" " * 200)
        cut = data.index(b"\r\n\r\n") + 4
        s.sendall(data[:cut])
        for i in range(cut, len(data)):
            s.sendall(data[i:i + 1])
            time.sleep(0.1)
    elif action == "stall_body":  # half a body, then nothing
        data = response(payload)
        s.sendall(data[: len(data) - 10])
        time.sleep(30)
        return "close"
    elif action == "huge":
        s.sendall(b"HTTP/1.1 200 OK\r\nContent-Length: %d\r\n\r\n" % (64 << 20))
        block = b" " * 65536
        for _ in range(1024):
            s.sendall(block)
    elif action == "gzip":
        z = gzip.compress(payload)
        s.sendall(response(z, extra=b"Content-Encoding: gzip\r\n"))
    elif action == "redirect":
        s.sendall(b"HTTP/1.1 307 Temporary Redirect\r\nLocation: /v2/chat/completions\r\nContent-Length: 0\r\n\r\n")
    elif action == "chunked_429":
        s.sendall(b"HTTP/1.1 429 Too Many Requests\r\nRetry-After: 0.3\r\nTransfer-Encoding: chunked\r\n\r\n"
                  b"2\r\nno\r\n0\r\n\r\n")
    elif action == "drop":
        return "close"
    elif action == "reset":  # read the request, then reset the connection without a byte of reply
        s.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
        return "close"
    else:  # pragma: no cover
        raise AssertionError(action)
    return None


@pytest.fixture
def raw_server():
    servers = []

    def make(*script):
        servers.append(RawServer(script))
        return servers[-1]

    yield make
    for s in servers:
        s.close()


def _model(url, model="m", **kw):
    kw = {"api_key_env": None, "timeout_s": 5.0, "max_retries": 2, "backoff_s": 0.01, "backoff_max_s": 0.02, **kw}
    return OpenAIChatModel(model, base_url=url, **kw)


def _ask(m, text="q"):
    return m.chat([Message.text("user", text)]).text


def test_requests_reuse_one_connection_and_carry_the_body(raw_server, monkeypatch):
    monkeypatch.setenv("TEA_TEST_KEY", "sk-x")
    srv = raw_server()
    m = _model(srv.url, api_key_env="TEA_TEST_KEY")
    assert [_ask(m, f"q{i}") for i in range(3)] == ["reply 1", "reply 2", "reply 3"]
    assert srv.connections == 1 and m.stats["retries"] == 0
    head, body = srv.requests[0]
    lines = head.decode().split("\r\n")
    assert lines[0] == "POST /v1/chat/completions HTTP/1.1"
    low = [ln.lower() for ln in lines]
    assert f"host: 127.0.0.1:{srv.port}" in low and "authorization: bearer sk-x" in low
    assert any(ln.startswith("accept-encoding:") and "gzip" in ln for ln in low)
    assert json.loads(body)["messages"] == [{"role": "user", "content": "q0"}]


@pytest.mark.parametrize("fault", ["twice", "short_length"])
def test_a_connection_with_bytes_left_after_a_reply_is_never_reused(raw_server, fault):
    """Issue 22: a reply sent twice (or a body longer than its Content-Length) left bytes on the connection, and
    the next request read them as its own reply. Every request gets its own reply, whatever came before."""
    srv = raw_server("ok", fault, "ok", "ok")
    m = _model(srv.url)
    first = [_ask(m, "a"), _ask(m, "b")]
    assert first[0] == "reply 1"
    assert first[1] == "reply 2" or fault == "short_length"  # a cut body is not JSON: retried (below)
    later = [_ask(m, "c"), _ask(m, "d")]
    n = len(srv.requests)
    assert later == [f"reply {n - 1}", f"reply {n}"]  # each the reply to that very request
    assert m.stats["infra_errors"] == 0


def test_a_200_without_content_is_a_fault_retried_and_never_an_answer(raw_server):
    srv = raw_server("null_content", "null_content", "ok")
    m = _model(srv.url)
    assert _ask(m) == "reply 3" and m.stats["retries"] == 2
    srv2 = raw_server(*["null_content"] * 5)
    m2 = _model(srv2.url)
    with pytest.raises(InfrastructureError, match="content is NoneType"):
        _ask(m2)
    assert m2.stats["infra_errors"] == 1


@pytest.mark.parametrize("drop", ["ok_then_close", "ok_then_reset"])
def test_an_idle_connection_closed_by_the_server_is_reopened(raw_server, drop):
    srv = raw_server(drop, "ok")
    m = _model(srv.url)
    _ask(m)
    deadline = time.monotonic() + 30  # until the server has closed it (a condition: a loaded box takes longer)
    while srv.closed < 1 and time.monotonic() < deadline:
        time.sleep(0.005)
    assert srv.closed == 1  # its FIN or RST is on the wire before the client's next request
    assert _ask(m) == "reply 2"  # on a new connection, no retry spent
    assert srv.connections == 2 and len(srv.requests) == 2 and m.stats["retries"] == 0


def test_a_reset_before_any_reply_is_retried(raw_server):
    srv = raw_server("ok", "reset", "ok")
    m = _model(srv.url)
    _ask(m)
    assert _ask(m) == "reply 3" and m.stats["retries"] == 1 and srv.connections == 2


def test_a_connection_dropped_without_reply_is_an_infrastructure_error(raw_server):
    srv = raw_server("drop")
    with pytest.raises(InfrastructureError, match="after 1 attempts"):
        _ask(_model(srv.url, max_retries=0))


def test_retry_after_is_honoured_above_backoff_max_and_pauses_the_pool(raw_server, caplog):
    caplog.set_level(logging.WARNING)
    srv = raw_server("chunked_429", "ok", "chunked_429", "ok")
    m = _model(srv.url, backoff_jitter=0.0)
    assert _ask(m) == "reply 2"
    assert m.gate.stats()["pushbacks"] == 1 and srv.connections == 1  # the chunked error body was read whole
    m.retry_after_max_s = 0.05
    assert _ask(m) == "reply 4" and srv.connections == 1
    # Retry-After 0.3 s waited above backoff_max_s 0.02 s; then cut to retry_after_max_s
    assert re.findall(r"retrying in ([0-9.]+)s", caplog.text) == ["0.30", "0.05"]
    assert m.gate.stats()["pushbacks"] == 2


def test_refused_connection_is_an_infrastructure_error():
    s = socket.create_server(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    with pytest.raises(InfrastructureError, match="127.0.0.1"):
        _ask(_model(f"http://127.0.0.1:{port}/v1", max_retries=0))


def test_a_trickling_reply_is_cut_at_timeout_s(raw_server):
    srv = raw_server("trickle", "ok")
    m = _model(srv.url, timeout_s=0.5, max_retries=0)
    t0 = time.monotonic()
    with pytest.raises(InfrastructureError, match="within 0.5 s"):
        _ask(m)
    assert time.monotonic() - t0 < 15  # not ~30 s of trickle at one byte per 0.1 s (generous for a loaded box)


def test_a_reply_over_max_reply_bytes_is_a_fault_and_not_read_whole(raw_server):
    srv = raw_server("huge", "ok")
    m = _model(srv.url, max_reply_bytes=100_000, max_retries=0)
    with pytest.raises(InfrastructureError, match="max_reply_bytes=100000"):
        _ask(m)
    assert _ask(m) == "reply 2" and srv.connections == 2  # the cut connection was not reused


def test_gzip_replies_and_redirects_come_from_the_library(raw_server):
    srv = raw_server("gzip", "redirect", "ok")
    m = _model(srv.url)
    assert _ask(m, "a") == "reply 1"
    assert _ask(m, "b") == "reply 3"  # 307: the same POST, body and all, to the new place
    (h2, b2), (h3, b3) = srv.requests[1:]
    assert h3.startswith(b"POST /v2/chat/completions ") and b3 == b2 and m.stats["retries"] == 0


def test_the_proxy_named_by_the_environment_is_used_and_no_proxy_honoured(raw_server, monkeypatch):
    proxy = raw_server("ok")
    monkeypatch.setenv("HTTP_PROXY", f"http://127.0.0.1:{proxy.port}")
    monkeypatch.setenv("NO_PROXY", "localhost")
    assert _ask(_model("http://model.invalid:8000/v1")) == "reply 1"
    assert proxy.requests[0][0].startswith(b"POST http://model.invalid:8000/v1/chat/completions HTTP/1.1")
    monkeypatch.setenv("NO_PROXY", "model.invalid")
    with pytest.raises(InfrastructureError):  # straight to a host that does not resolve
        _ask(_model("http://model.invalid:8000/v1", max_retries=0))
    assert len(proxy.requests) == 1


def test_cancel_cuts_a_reply_being_read_and_stops_retries(raw_server):
    srv = raw_server("stall_body")
    m = _model(srv.url, timeout_s=30.0)
    out = {}

    def call():
        t0 = time.monotonic()
        try:
            _ask(m)
        except BaseException as e:  # noqa: BLE001 - the test inspects it
            out["exc"] = e
        out["s"] = time.monotonic() - t0

    t = threading.Thread(target=call)
    t.start()
    time.sleep(0.5)
    m.cancel()
    t.join(20)  # far below timeout_s (30 s): the cancel, not the timeout, ended it (generous for a loaded box)
    assert not t.is_alive() and isinstance(out["exc"], RequestCancelled) and out["s"] < 20
    assert len(srv.requests) == 1  # no retry after the cancel
    with pytest.raises(RequestCancelled):
        _ask(m)  # and nothing new starts


def test_cancel_aborts_a_request_waiting_for_its_reply():
    """A server that accepted the request and never answers (issue 22: Ctrl-C waited out every timeout)."""
    s = socket.create_server(("127.0.0.1", 0))
    s.listen(8)
    m = _model(f"http://127.0.0.1:{s.getsockname()[1]}/v1", timeout_s=60.0)
    threading.Timer(0.5, m.cancel).start()
    t0 = time.monotonic()
    try:
        with pytest.raises(RequestCancelled):
            _ask(m)
        assert time.monotonic() - t0 < 30  # not timeout_s = 60 s (generous for a loaded box)
    finally:
        s.close()


def test_cancel_ends_a_backoff_at_once(raw_server):
    srv = raw_server("reset", "reset")
    m = _model(srv.url, backoff_s=20.0, backoff_max_s=20.0)
    threading.Timer(0.3, m.cancel).start()
    t0 = time.monotonic()
    with pytest.raises(RequestCancelled):
        _ask(m)
    assert time.monotonic() - t0 < 15 and len(srv.requests) == 1  # not the 20 s backoff


def test_bad_base_urls_and_an_unsendable_key(monkeypatch):
    with pytest.raises(ValueError, match="base_url"):
        OpenAIChatModel("m", base_url="ftp://x/v1")
    for url in ("http://h/v1?api-version=1", "http://h/v1#x", "http://h/v1?"):
        with pytest.raises(ValueError, match="query string") as info:
            OpenAIChatModel("m", base_url=url)
        assert "\n" not in str(info.value) and "api-version" not in str(info.value)
    monkeypatch.setenv("TEA_TEST_KEY", "s\u00e9cr\u20acet")
    with pytest.raises(ValueError, match="HTTP header") as info:
        OpenAIChatModel("m", base_url="http://127.0.0.1:1/v1", api_key_env="TEA_TEST_KEY").load()
    assert "cr\u20ac" not in str(info.value)  # the key is never echoed


# --------------------------------------------------------------------------- the bytes a model receives

_URL = re.compile(rb"data:image/(?:png|jpeg);base64,[A-Za-z0-9+/=]+")


def _golden_messages():
    """The message list the golden bodies were captured with (from the transport this one replaced)."""
    frame = Frame.from_file(DATA / "golden_frame.jpg", tick=3)
    arr = np.zeros((6, 8, 3), np.uint8)
    arr[:, :4] = (210, 210, 255)
    return [Message.text("system", 'You are a robot. Quotes " back\\slash \n é ✓ \u2063'),
            Message("user", ["Where now?", frame, "and the map:", arr, frame]),
            Message.text("assistant", "<action>[FORWARD]</action>"),
            Message("user", ["again", frame])], arr


@pytest.mark.parametrize("case, kw", [
    ("png", dict(image_format="png")),
    ("jpeg", dict(image_format="jpeg", jpeg_quality=90, image_detail="high", max_tokens_field="max_completion_tokens",
                  extra_body={"top_k": 1, "repetition_penalty": 1.05})),
    ("custom_field", dict(image_format="jpeg", max_tokens_field="num_predict", extra_body={"stop": ["</action>"]})),
])
@pytest.mark.parametrize("gi, gen", [(0, GenerationConfig(temperature=1e-4, max_tokens=77, seed=5, top_p=0.9)),
                                     (1, GenerationConfig())])
def test_request_bodies_are_the_bytes_the_old_transports_sent(raw_server, case, kw, gi, gen):
    """Byte for byte what both old transports sent (tests/vlm/data/golden_bodies.json, captured before the
    rewrite), except the images this machine's OpenCV encodes: those are compared by their pixels."""
    import base64

    import cv2

    golden = json.loads((DATA / "golden_bodies.json").read_text(encoding="utf-8"))[f"{case}/gen{gi}"].encode("utf-8")
    srv = raw_server()
    msgs, arr = _golden_messages()
    m = _model(srv.url, "test-vlm", **kw)
    m.chat(msgs, gen)
    sent = srv.requests[0][1]
    original = b"data:image/jpeg;base64," + base64.b64encode((DATA / "golden_frame.jpg").read_bytes())

    def mask(body):
        return _URL.sub(lambda mt: mt.group(0) if mt.group(0) == original else b"<encoded>", body)

    assert mask(sent) == mask(golden)
    assert sent == m.request_body(msgs, gen)
    if case == "png":  # lossless: the array's encoding decodes to its exact pixels
        urls = [u for u in _URL.findall(sent) if u != original]
        decoded = [cv2.imdecode(np.frombuffer(base64.b64decode(u.split(b",", 1)[1]), np.uint8), cv2.IMREAD_COLOR)
                   for u in urls]
        assert any(d.shape == arr.shape and np.array_equal(d, arr) for d in decoded)
    elif gi == 0:
        assert original in sent  # the A2A frame goes as its own JPEG bytes
