"""Issue 28, the network: a reply is whole or it is a fault (finish_reason, malformed 200 bodies, lone surrogates),
a reply in another model's name, a deadline on the whole attempt (100 Continue floods, trickled headers) and one
request window per server shared fairly by roles. Against ``tests.support.raw_server`` (exact bytes on the wire)."""

import json
import logging
import threading
import time

import pytest

from tea.vlm.base import GenerationConfig, InfrastructureError, Message
from tea.vlm.cache import CachedChatModel
from tea.vlm.gate import reset_gates
from tea.vlm.openai_backend import OpenAIChatModel, parse_reply
from tests.support.raw_server import RawServer, completion, continue_flood, hold, response, trickled_headers


@pytest.fixture(autouse=True)
def _fresh(monkeypatch):
    for k in ("HTTP_PROXY", "http_proxy", "HTTPS_PROXY", "https_proxy", "ALL_PROXY", "all_proxy"):
        monkeypatch.delenv(k, raising=False)
    monkeypatch.setenv("NO_PROXY", "127.0.0.1,localhost")
    reset_gates()
    yield
    reset_gates()


@pytest.fixture
def raw():
    servers = []

    def make(*script):
        servers.append(RawServer(script))
        return servers[-1]

    yield make
    for s in servers:
        s.close()


def _model(url, model="m", **kw):
    kw = {"api_key_env": None, "timeout_s": 30.0, "max_retries": 1, "backoff_s": 0.01, "backoff_max_s": 0.02, **kw}
    return OpenAIChatModel(model, base_url=url, **kw)


def _ask(m, text="q"):
    return m.chat([Message.text("user", text)]).text


# ---------------------------------------------------------------------- a reply is whole or it is a fault


@pytest.mark.parametrize("reason", ["length", "content_filter"])
def test_a_reply_cut_short_is_a_fault_retried_named_and_never_cached(raw, tmp_path, reason):
    cut = response(completion("<traversable_seg>1, 2", finish_reason=reason))
    srv = raw(cut, cut)
    m = _model(srv.url)
    cached = CachedChatModel(m, tmp_path)
    with pytest.raises(InfrastructureError, match=f"finish_reason={reason}"):
        cached.chat([Message.text("user", "q")], GenerationConfig())
    assert m.stats["incomplete"] == 2 and m.stats["retries"] == 1 and m.stats["infra_errors"] == 1
    assert cached.stats["writes"] == 0  # nothing stored: a healthy rerun asks again
    assert cached.chat([Message.text("user", "q")], GenerationConfig()).text == "reply 3"
    assert cached.stats["writes"] == 1 and len(srv.requests) == 3


def test_a_cut_reply_then_a_whole_one_is_the_whole_one(raw):
    srv = raw(response(completion("half", finish_reason="length")))
    m = _model(srv.url)
    assert _ask(m) == "reply 2" and m.stats["retries"] == 1 and m.stats["infra_errors"] == 0


def test_finish_reasons_are_configurable_and_a_reply_without_one_is_whole(raw):
    srv = raw(response(completion("half", finish_reason="length")), response(completion("no reason", finish_reason=None)))
    m = _model(srv.url, finish_reasons=["stop", "length"], max_retries=0)
    assert _ask(m) == "half" and _ask(m) == "no reason" and m.stats["incomplete"] == 0
    with pytest.raises(ValueError, match="finish_reasons"):
        _model(srv.url, finish_reasons=[])


DEEP = b'{"choices": ' + b"[" * 100_000 + b"]" * 100_000 + b"}"
MALFORMED = {
    "deep JSON (RecursionError)": DEEP,
    "usage a word (ValueError)": completion("x", usage={"prompt_tokens": "many", "completion_tokens": 3}),
    "usage a list (TypeError)": completion("x", usage={"prompt_tokens": [1], "completion_tokens": 3}),
    "usage 1e999 (OverflowError)": completion("x").replace(b'"model"', b'"usage": {"prompt_tokens": 1e999}, "model"'),
    "usage negative": completion("x", usage={"prompt_tokens": -5}),
    "lone surrogate in the content": completion("x").replace(b'"content": "x"', b'"content": "ok \\ud800"'),
    "lone surrogate in the model": completion("x").replace(b'"model": "m"', b'"model": "m\\udfff"'),
    "bytes that are not UTF-8": completion("x").replace(b'"content": "x"', b'"content": "\xff\xfe"'),
    "choices of strings": b'{"choices": ["x"]}',
}


@pytest.mark.parametrize("body", list(MALFORMED.values()), ids=list(MALFORMED))
def test_every_malformed_200_is_a_counted_service_fault_never_a_run_error(raw, body):
    srv = raw(response(body), response(body))
    m = _model(srv.url)
    with pytest.raises(InfrastructureError, match="after 2 attempts"):
        _ask(m)
    assert m.stats["infra_errors"] == 1 and m.stats["retries"] == 1
    srv2 = raw(response(body))
    m2 = _model(srv2.url)
    assert _ask(m2) == "reply 2"  # retried, and the whole reply is the one used


def test_parse_reply_turns_whatever_a_body_raises_into_a_service_fault():
    from tea.vlm.openai_backend import IncompleteReply, ServiceFault

    for body in MALFORMED.values():
        with pytest.raises(ServiceFault):
            parse_reply(body)
    with pytest.raises(IncompleteReply) as e:
        parse_reply(completion("x", finish_reason="length"))
    assert e.value.finish_reason == "length"
    text, pt, ct, model, _ = parse_reply(completion("fine \u00e9", usage={"prompt_tokens": 12, "completion_tokens": 3.0}))
    assert (text, pt, ct, model) == ("fine \u00e9", 12, 3, "m")


# ---------------------------------------------------------------------- another model answered


def test_a_reply_from_another_model_warns_once_and_is_cached_under_that_model(raw, tmp_path, caplog):
    other = response(completion("from the other", model="other-model"))
    srv = raw(other, other, other)
    m = _model(srv.url)
    cached = CachedChatModel(m, tmp_path)
    msgs, gen = [Message.text("user", "q")], GenerationConfig()
    with caplog.at_level(logging.WARNING, logger="tea.vlm.openai_backend"):
        assert cached.chat(msgs, gen).text == "from the other"
        assert cached.chat(msgs, gen).text == "from the other"  # not served from the cache as model m's reply
        assert cached.chat([Message.text("user", "q2")], gen).model == "other-model"
    warnings = [r for r in caplog.records if "other-model" in r.getMessage()]
    assert len(warnings) == 1 and m.stats["other_model"] == 3 and len(srv.requests) == 3
    assert cached.get(cached.key(msgs, gen)) is None  # nothing under the configured model's key
    as_other = cached._answered_key(_req(msgs, gen), "", _reply("other-model"))
    hit = cached.get(as_other)
    assert hit is not None and hit.text == "from the other" and hit.model == "other-model"


def test_a_dated_snapshot_of_the_configured_model_is_the_configured_model(raw, tmp_path):
    srv = raw(response(completion("dated", model="gpt-4.1-mini-2025-04-14")))
    m = _model(srv.url, model="gpt-4.1-mini")
    cached = CachedChatModel(m, tmp_path)
    msgs, gen = [Message.text("user", "q")], GenerationConfig()
    assert cached.chat(msgs, gen).text == "dated" and m.stats["other_model"] == 0
    assert cached.get(cached.key(msgs, gen)).text == "dated"


def _req(msgs, gen):
    from tea.vlm.base import ChatRequest

    return ChatRequest(msgs, gen)


def _reply(model):
    from tea.vlm.base import ChatReply

    return ChatReply(text="", model=model)


# ---------------------------------------------------------------------- a deadline on the whole attempt


@pytest.mark.parametrize("action", [continue_flood(0.5), trickled_headers(1.0)], ids=["100-continue", "trickle"])
def test_headers_that_never_end_are_cut_at_timeout_s(raw, action):
    """Issue 28: 60 s and 88 s with timeout_s=2 before; the bound asserted is far above the deadline."""
    srv = raw(action)
    m = _model(srv.url, timeout_s=2.0, max_retries=0)
    t0 = time.monotonic()
    with pytest.raises(InfrastructureError, match="within 2 s"):
        _ask(m)
    assert time.monotonic() - t0 < 30
    m.timeout_s = 30.0
    assert _ask(m) == "reply 2"  # the next request goes through (a fresh connection)


def test_a_late_watchdog_never_touches_a_connection_another_request_took():
    """An attempt's deadline that comes after it finished, or after another attempt took its connection, shuts
    nothing: the connection went back to the pool and serves the next request."""
    import socket

    from tea.vlm.http_client import Attempt as _Attempt

    class Conn:
        def __init__(self):
            self.sock, self.peer = socket.socketpair()

        def alive(self):
            self.peer.sendall(b"x")
            return self.sock.recv(1) == b"x"

    done, taken, mine = Conn(), Conn(), Conn()
    a = _Attempt()
    a.add(done)
    a.finish()
    a.expire()  # late: the attempt had finished
    assert done.alive() and not a.expired
    b, c = _Attempt(), _Attempt()
    b.add(taken)
    b.add(mine)
    c.add(taken)  # another attempt reuses the connection b had (b's watchdog has not fired yet)
    b.expire()
    assert taken.alive() and b.expired
    mine.sock.settimeout(10)  # were it not shut down, the read below would wait (and fail the test)
    assert mine.sock.recv(1) == b""  # b's own connection was shut down: end of stream at once


def test_requests_that_end_in_time_leave_their_connection_reusable(raw):
    srv = raw()
    m = _model(srv.url, timeout_s=30.0, max_retries=0)
    assert [_ask(m) for _ in range(5)] == [f"reply {i}" for i in range(1, 6)]
    assert srv.connections == 1  # one keep-alive connection: no watchdog shut it


# ---------------------------------------------------------------------- one window per server


def test_a_role_with_a_lower_cap_never_lowers_another_roles(raw):
    """Decision-maker max_concurrency 4 and classifier 1 on one server: the window is 4, the classifier has at
    most 1 of them. Before, the smaller limit won: the decision-maker never had 4 in flight."""
    release = threading.Event()
    srv = raw(*[hold(release) for _ in range(12)])
    decider = _model(srv.url, max_concurrency=4, timeout_s=60.0)
    classifier = _model(srv.url, max_concurrency=1, jpeg_quality=80, timeout_s=60.0)
    assert decider.gate is classifier.gate
    out, threads = [], []
    for i in range(12):
        m = decider if i % 2 else classifier
        threads.append(threading.Thread(target=lambda m=m, i=i: out.append(_ask(m, f"q{i}"))))
    for t in threads:
        t.start()
    end = time.monotonic() + 30
    while len(srv.requests) < 4 and time.monotonic() < end:
        time.sleep(0.02)
    try:
        gate = decider.gate.stats()
        assert len(srv.requests) == 4 and gate["in_flight"] == 4 and gate["limit"] == 4
        c_now, d_now = classifier.share.in_flight, decider.share.in_flight
        assert c_now <= 1 and c_now + d_now == 4
    finally:
        release.set()
        for t in threads:
            t.join(30)
    assert len(out) == 12 and len(srv.requests) == 12
    assert decider.gate.stats()["max_in_flight"] == 4 and classifier.share.max_in_flight == 1
