"""The backend (urllib3 + tenacity) against a local OpenAI-compatible server with injected faults."""

import base64
import collections
import json
import logging
import pickle
import re
import socket
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import cv2
import numpy as np
import pytest

from tea.vlm.base import ChatRequest, GenerationConfig, InfrastructureError, Message
from tea.vlm.openai_backend import MissingAPIKeyError, OpenAIChatModel

KEY_ENV = "TEA_TEST_OPENAI_KEY"
SECRET = "sk-test-SECRET-0123456789abcdef"
SLEEP_S = 1.0  # longer than the client timeout below


class FakeOpenAI:
    """A tiny /v1/chat/completions server; each request consumes one scripted behaviour (default ``ok``)."""

    def __init__(self):
        self.script = collections.deque()
        self.requests = []  # (lower-cased headers, body dict)
        self.lock = threading.Lock()
        fake = self

        class Handler(BaseHTTPRequestHandler):
            protocol_version = "HTTP/1.0"  # one request per connection: no keep-alive surprises after a drop

            def log_message(self, *args):  # keep test output quiet
                pass

            def do_POST(self):
                n = int(self.headers.get("content-length", 0))
                body = json.loads(self.rfile.read(n) or b"{}")
                with fake.lock:
                    fake.requests.append(({k.lower(): v for k, v in self.headers.items()}, body))
                    action = fake.script.popleft() if fake.script else "ok"
                try:
                    fake.respond(self, action, body)
                except (BrokenPipeError, ConnectionResetError, OSError):
                    pass  # the client gave up (timeout test)

            def finish(self):
                try:
                    super().finish()
                except OSError:
                    pass

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.server.daemon_threads = True
        self.server.handle_error = lambda *a: None
        self.port = self.server.server_address[1]
        self.base_url = f"http://127.0.0.1:{self.port}/v1"
        self.thread = threading.Thread(target=self.server.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
        self.thread.start()

    def close(self):
        self.server.shutdown()
        self.server.server_close()

    @staticmethod
    def _send(h, status, payload, ctype="application/json", headers=()):
        data = payload if isinstance(payload, bytes) else json.dumps(payload).encode()
        h.send_response(status)
        h.send_header("Content-Type", ctype)
        for k, v in headers:
            h.send_header(k, v)
        h.send_header("Content-Length", str(len(data)))
        h.end_headers()
        h.wfile.write(data)

    def respond(self, h, action, body):
        ok = {
            "id": "chatcmpl-1",
            "object": "chat.completion",
            "created": 0,
            "model": body.get("model", "?"),
            "choices": [{"index": 0, "message": {"role": "assistant", "content": "[FORWARD] fine"},
                         "finish_reason": "stop"}],
            "usage": {"prompt_tokens": 42, "completion_tokens": 7, "total_tokens": 49},
        }
        if action == "ok":
            self._send(h, 200, ok)
        elif action == "fingerprint":  # a server that names its build (OpenAI's system_fingerprint)
            self._send(h, 200, {**ok, "model": "test-vlm-2025-01-01", "system_fingerprint": "fp_abc"})
        elif action in ("429", "500", "503", "401", "400"):
            self._send(h, int(action), {"error": {"message": f"injected {action}", "type": "test"}})
        elif action.startswith("429_after_"):  # a push-back naming its pause: 429_after_<seconds>
            self._send(h, 429, {"error": {"message": "slow down", "type": "test"}},
                       headers=[("Retry-After", action.removeprefix("429_after_"))])
        elif action == "500_echo_key":  # a server that echoes the credentials back in its error
            self._send(h, 500, {"error": {"message": "bad auth " + h.headers.get("Authorization", "")}})
        elif action == "sleep":
            time.sleep(SLEEP_S)
            self._send(h, 200, ok)
        elif action == "drop":  # close the socket without any response
            h.close_connection = True
            h.connection.shutdown(socket.SHUT_RDWR)
        elif action == "garbage_text":
            self._send(h, 200, b"<html>upstream proxy error</html>", "text/html")
        elif action == "garbage_json":
            self._send(h, 200, b"{this is not json", "application/json")
        elif action == "no_choices":
            self._send(h, 200, {"id": "x", "object": "chat.completion", "model": "m"})
        elif action == "empty_choices":
            self._send(h, 200, {"id": "x", "object": "chat.completion", "model": "m", "choices": []})
        elif action == "no_message":
            self._send(h, 200, {"id": "x", "object": "chat.completion", "model": "m", "choices": [{"index": 0}]})
        elif action in ("null_content", "no_content"):
            msg = {"role": "assistant", "content": None} if action == "null_content" else {"role": "assistant"}
            self._send(h, 200, {**ok, "choices": [{"index": 0, "message": msg, "finish_reason": "stop"}]})
        elif action == "error_object":  # a proxy or server that reports its failure inside a 200
            self._send(h, 200, {"error": {"message": "upstream timed out", "type": "server_error"}})
        else:  # pragma: no cover
            raise AssertionError(action)


@pytest.fixture
def server():
    s = FakeOpenAI()
    yield s
    s.close()


@pytest.fixture
def client(server, monkeypatch):
    monkeypatch.setenv(KEY_ENV, SECRET)
    monkeypatch.setenv("NO_PROXY", "127.0.0.1,localhost")
    return OpenAIChatModel(
        model="test-vlm",
        base_url=server.base_url,
        api_key_env=KEY_ENV,
        timeout_s=0.3,
        max_retries=3,
        backoff_s=0.01,
        backoff_max_s=0.05,
    )


def _frame():
    img = np.zeros((36, 64, 3), np.uint8)
    img[:, :32] = (210, 210, 255)  # an overlay colour: must survive the trip exactly (PNG)
    return img


def _msgs():
    return [Message.text("system", "You are a robot."), Message("user", ["Where now?", _frame()])]


def test_success_request_body_and_usage(client, server):
    r = client.chat(_msgs(), GenerationConfig(temperature=1e-4, max_tokens=77, seed=5))
    assert r.text == "[FORWARD] fine" and r.prompt_tokens == 42 and r.completion_tokens == 7
    assert r.model == "test-vlm" and r.latency_s > 0 and not r.cached
    headers, body = server.requests[-1]
    assert body["model"] == "test-vlm" and body["temperature"] == 1e-4 and body["max_tokens"] == 77
    assert body["seed"] == 5
    assert headers["authorization"] == f"Bearer {SECRET}"  # the key came from the env var named in config
    sys_msg, user = body["messages"]
    assert sys_msg == {"role": "system", "content": "You are a robot."}
    text_part, image_part = user["content"]
    assert text_part == {"type": "text", "text": "Where now?"}
    url = image_part["image_url"]["url"]
    assert url.startswith("data:image/png;base64,")
    decoded = cv2.imdecode(np.frombuffer(base64.b64decode(url.split(",", 1)[1]), np.uint8), cv2.IMREAD_COLOR)
    assert np.array_equal(decoded, _frame())  # lossless, BGR order preserved
    assert client.stats == {"calls": 1, "retries": 0, "infra_errors": 0, "prompt_tokens": 42,
                            "completion_tokens": 7, "incomplete": 0, "other_model": 0}


def test_jpeg_and_detail_options(server, monkeypatch):
    m = OpenAIChatModel("m", base_url=server.base_url, api_key_env=None, image_format="jpeg", image_detail="low",
                        max_tokens_field="max_completion_tokens")
    m.chat(_msgs(), GenerationConfig(max_tokens=9, top_p=0.5))
    headers, body = server.requests[-1]
    part = body["messages"][1]["content"][1]["image_url"]
    assert part["url"].startswith("data:image/jpeg;base64,") and part["detail"] == "low"
    assert body["max_completion_tokens"] == 9 and "max_tokens" not in body and body["top_p"] == 0.5
    assert headers["authorization"] == "Bearer EMPTY"  # api_key_env: null -> dummy key for local servers


@pytest.mark.parametrize("fault", ["429", "500", "503", "sleep", "drop", "garbage_text", "garbage_json",
                                   "no_choices", "empty_choices", "no_message", "null_content", "no_content",
                                   "error_object"])
def test_transient_faults_are_retried(client, server, fault):
    server.script.extend([fault, fault])
    r = client.chat(_msgs())
    assert r.text == "[FORWARD] fine"
    assert client.stats["retries"] == 2 and client.stats["infra_errors"] == 0
    assert len(server.requests) == 3


@pytest.mark.parametrize("fault", ["429", "drop", "garbage_json", "sleep"])
def test_infrastructure_error_after_last_retry(client, server, fault):
    server.script.extend([fault] * 10)
    with pytest.raises(InfrastructureError, match="after 4 attempts"):
        client.chat(_msgs())
    assert len(server.requests) == 4  # 1 + max_retries
    assert client.stats["retries"] == 3 and client.stats["infra_errors"] == 1 and client.stats["calls"] == 1


def test_client_errors_are_not_retried(client, server):
    from tea.vlm.openai_backend import RequestRejected

    server.script.append("400")
    with pytest.raises(RequestRejected, match=r"127\.0\.0\.1.*HTTP 400.*injected 400") as info:
        client.chat(_msgs())  # redacted, and the transport's error is not kept as the cause
    assert info.value.status == 400 and info.value.__cause__ is None
    assert len(server.requests) == 1 and client.stats["retries"] == 0 and client.stats["infra_errors"] == 0


def _retry_waits(caplog) -> list[float]:
    """The waits the client announced before each retry (its warning lines), in order."""
    return [float(s) for s in re.findall(r"retrying in ([0-9.]+)s", caplog.text)]


def test_backoff_grows_and_is_capped(client, server, caplog):
    caplog.set_level(logging.WARNING)
    client.backoff_jitter, client.max_retries = 0.0, 4
    client.backoff_s, client.backoff_max_s = 0.01, 0.05
    server.script.extend(["500"] * 4)
    assert client.chat(_msgs()).text
    assert _retry_waits(caplog) == [0.01, 0.02, 0.04, 0.05]  # doubling, then backoff_max_s
    assert len(server.requests) == 5


def test_retry_after_is_honoured_above_backoff_up_to_its_cap(client, server, caplog):
    caplog.set_level(logging.WARNING)
    client.backoff_jitter, client.retry_after_max_s = 0.0, 0.2
    server.script.extend(["429_after_0.1", "429_after_45", "ok"])
    assert client.chat(_msgs()).text
    # 0.1 s above the 0.01 s backoff; 45 s cut to retry_after_max_s
    assert _retry_waits(caplog) == [0.1, 0.2]
    assert client.gate.stats()["pushbacks"] == 2 and len(server.requests) == 3


def test_key_never_in_repr_logs_or_pickles(client, server, caplog):
    caplog.set_level(logging.DEBUG)  # every logger, urllib3's debug output included
    server.script.extend(["500_echo_key", "500_echo_key", "500_echo_key", "500_echo_key"])
    with pytest.raises(InfrastructureError) as info:
        client.chat(_msgs())
    assert client.chat(_msgs()).text
    assert caplog.records  # the retries were logged ...
    assert SECRET not in caplog.text  # ... without the key, even when the server echoed it
    assert SECRET not in str(info.value)
    assert info.value.__cause__ is None or SECRET not in str(info.value.__cause__)
    assert SECRET not in repr(client) and SECRET not in str(client)
    assert KEY_ENV in repr(client)
    assert SECRET.encode() not in pickle.dumps(client)
    assert SECRET not in json.dumps({k: v for k, v in vars(client).items() if isinstance(v, (str, int, float))})


def test_missing_key_names_the_variable(server, monkeypatch):
    monkeypatch.delenv("TEA_TEST_UNSET_KEY", raising=False)
    m = OpenAIChatModel("gpt-4.1-mini", base_url=server.base_url, api_key_env="TEA_TEST_UNSET_KEY")
    with pytest.raises(MissingAPIKeyError, match="TEA_TEST_UNSET_KEY"):
        m.load()
    with pytest.raises(MissingAPIKeyError, match="TEA_TEST_UNSET_KEY"):
        m.chat(_msgs())
    assert not server.requests


def test_chat_batch_keeps_order(client, server):
    server.script.extend(["429", "ok", "ok", "ok"])
    reqs = [ChatRequest([Message.text("user", f"q{i}")], GenerationConfig(max_tokens=10 + i)) for i in range(4)]
    out = client.chat_batch(reqs)
    assert len(out) == 4 and all(r.text == "[FORWARD] fine" for r in out)
    assert sorted({b["max_tokens"] for _, b in server.requests}) == [10, 11, 12, 13]
    assert client.stats["calls"] == 4 and client.stats["retries"] == 1
    # text-only messages go as plain strings (servers that reject part lists for text still work)
    assert all(isinstance(b["messages"][0]["content"], str) for _, b in server.requests)


def test_a_request_body_is_the_compact_json_of_the_body_with_its_images():
    """The body's bytes are ``json.dumps(..., ensure_ascii=False, separators=(",", ":"))`` of the body holding the
    data URLs, whatever the prompts hold (quotes, escapes, non-ASCII, an invisible separator)."""
    import json as _json

    from tea.core.types import Frame

    rng = np.random.default_rng(2)
    frames = [Frame.from_array(rng.integers(0, 256, (8, 12, 3), dtype=np.uint8)) for _ in range(2)]
    model = OpenAIChatModel("m", base_url="http://127.0.0.1:9/v1", api_key_env=None, image_format="jpeg",
                            extra_body={"stop": ["</action>"], "n": 1.5})
    for text in ('plain \u00e9 \\ "', "\u2063 \n\t ok"):
        msgs = [Message.text("system", text), Message("user", ["one", frames[0], "two", frames[1], frames[0]])]
        gen = GenerationConfig(temperature=1e-4, max_tokens=7, seed=3)
        plain = {"model": "m", "messages": model.to_openai_messages(msgs), "temperature": 1e-4, "seed": 3,
                 "max_tokens": 7, "stop": ["</action>"], "n": 1.5}
        assert model.request_body(msgs, gen) == _json.dumps(plain, ensure_ascii=False, separators=(",", ":")).encode()


def test_server_gate_hands_every_freed_slot_on_and_never_exceeds_its_window():
    """One waiter woken per freed slot (no notify_all herd): 40 threads behind a window of 4, with a push-back
    in the middle, all get through, never more than the window at once, none left asleep by a lost wake-up."""
    from tea.vlm.gate import ServerGate

    gate = ServerGate(1)
    shares = [gate.share(4), gate.share(2)]  # the window is the larger cap; the second role stays under 2
    lock = threading.Lock()
    now = {"n": 0, "max": 0, "done": 0}

    def one(i):
        share = shares[i % 2]
        for _ in range(5):
            gate.acquire(share)
            with lock:
                now["n"] += 1
                now["max"] = max(now["max"], now["n"])
            time.sleep(0.001)
            with lock:
                now["n"] -= 1
            if i == 7:
                gate.push_back(0.02)  # halves the window, pauses everyone
            gate.release(share, ok=i != 7)
        with lock:
            now["done"] += 1

    threads = [threading.Thread(target=one, args=(i,)) for i in range(40)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(20)
    assert now["done"] == 40 and not any(t.is_alive() for t in threads)
    assert now["max"] <= 4 and gate.stats()["max_in_flight"] <= 4 and gate.stats()["in_flight"] == 0
    assert shares[1].max_in_flight <= 2 and gate.stats()["limit"] == 4


def test_identity_records_what_the_server_reported(client, server):
    server.script.extend(["ok", "fingerprint", "fingerprint"])
    for _ in range(3):
        client.chat(_msgs(), GenerationConfig(temperature=1e-4, max_tokens=8))
    ident = client.identity()
    assert ident["model"] == "test-vlm" and ident["base_url"] == server.base_url
    assert ident["reported"] == [{"model": "test-vlm", "system_fingerprint": None, "replies": 1},
                                 {"model": "test-vlm-2025-01-01", "system_fingerprint": "fp_abc", "replies": 2}]


def test_a_reply_body_without_text_content_is_a_fault():
    from tea.vlm.openai_backend import ServiceFault, parse_reply

    good = {"model": "m1", "choices": [{"message": {"role": "assistant", "content": "<action>[STOP]</action>"}}],
            "usage": {"prompt_tokens": 12, "completion_tokens": 3}}
    assert parse_reply(json.dumps(good).encode()) == ("<action>[STOP]</action>", 12, 3, "m1", None)
    assert parse_reply(b'{"choices": [{"message": {"content": ""}}]}') == ("", 0, 0, "", None)  # an empty answer is one
    for bad in ({}, {"choices": []}, {"choices": "x"}, {"choices": [{}]}, {"choices": [3]},
                {"choices": [{"message": {"content": 5}}]}, {"choices": [{"message": {"content": None}}]},
                {"choices": [{"message": {"role": "assistant"}}]}, {"error": {"message": "x"}}, [1]):
        with pytest.raises(ServiceFault):
            parse_reply(json.dumps(bad).encode())
    with pytest.raises(ServiceFault, match="not JSON"):
        parse_reply(b"<html>")


def test_a_reply_without_content_is_never_cached(server, monkeypatch, tmp_path):
    """Issue 22: the empty reply was cached, so a rerun against a healthy server failed the same way."""
    from tea.vlm.cache import CachedChatModel

    m = OpenAIChatModel("test-vlm", base_url=server.base_url, api_key_env=None, max_retries=1, backoff_s=0.01)
    cached = CachedChatModel(m, tmp_path / "cache")
    server.script.extend(["null_content", "null_content"])
    with pytest.raises(InfrastructureError):
        cached.chat(_msgs(), GenerationConfig())
    assert cached.stats["writes"] == 0
    assert cached.chat(_msgs(), GenerationConfig()).text == "[FORWARD] fine"  # asked again, not served a blank
    assert len(server.requests) == 3 and cached.stats["writes"] == 1


def test_the_deprecated_transport_is_accepted_with_a_note_and_changes_nothing(caplog):
    with caplog.at_level(logging.WARNING, logger="tea.vlm.openai_backend"):
        a = OpenAIChatModel("m", base_url="http://127.0.0.1:9/v1", api_key_env=None, transport="sdk")
    assert "deprecated" in caplog.text and "transport" in caplog.text
    b = OpenAIChatModel("m", base_url="http://127.0.0.1:9/v1", api_key_env=None)
    msgs = [Message.text("user", "x")]
    assert a.request_body(msgs, GenerationConfig()) == b.request_body(msgs, GenerationConfig())
    assert a.cache_identity() == b.cache_identity()
