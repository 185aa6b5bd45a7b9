"""Many episodes against one server: the shared gate bounds requests in flight and slows the whole pool on 429;
the frame of a step is encoded once for every role; an A2A frame goes as its own JPEG bytes."""

import base64
import threading

import cv2
import numpy as np
import pytest

import tea.core.types as T
from tea.core.types import Frame
from tea.vlm.base import Message
from tests.support.mock_server import MockServer
from tea.vlm.gate import reset_gates
from tea.vlm.openai_backend import OpenAIChatModel


@pytest.fixture(autouse=True)
def _fresh_gates(monkeypatch):
    monkeypatch.setenv("NO_PROXY", "127.0.0.1,localhost")
    reset_gates()
    yield
    reset_gates()


@pytest.fixture
def serve():
    servers = []

    def make(**kw):
        s = MockServer(**kw)
        s.start()
        servers.append(s)
        return s

    yield make
    for s in servers:
        s.close()


def _model(url, **kw):
    return OpenAIChatModel("mock", base_url=url, api_key_env=None, max_retries=6, **kw)


def _hammer(models, n_threads, per_thread):
    errors = []

    def loop(i):
        m = models[i % len(models)]
        for j in range(per_thread):
            try:
                m.chat([Message.text("user", f"request {i}.{j}")])
            except Exception as e:  # pragma: no cover - reported below
                errors.append(e)

    ts = [threading.Thread(target=loop, args=(i,)) for i in range(n_threads)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    return errors


def test_max_concurrency_is_never_exceeded_and_is_shared_by_roles(serve):
    s = serve(latency_s=0.03, max_concurrency=64, answer=lambda m: "ok")
    # two roles, two instances (different configs) on one server: one gate, the larger bound for both together,
    # each role under its own
    decider, classifier = _model(s.base_url, max_concurrency=5), _model(s.base_url, max_concurrency=3, jpeg_quality=80)
    assert decider.gate is classifier.gate
    errors = _hammer([decider, classifier], n_threads=24, per_thread=3)
    assert not errors
    assert s.stats["requests"] == 72 and s.stats["max_in_flight"] <= 5
    assert decider.gate.stats()["max_in_flight"] <= 5 and classifier.share.max_in_flight <= 3


def test_429_pauses_the_whole_pool(serve):
    s = serve(latency_s=0.02, max_concurrency=64, reject_first=1, retry_after_s=0.4, answer=lambda m: "ok")
    m = _model(s.base_url, max_concurrency=4, backoff_s=0.01, backoff_jitter=0.0)
    errors = _hammer([m], n_threads=8, per_thread=2)
    assert not errors and s.stats["rejected"] == 1 and s.stats["requests"] == 17
    g = m.gate.stats()
    assert g["pushbacks"] == 1 and g["max_in_flight"] <= 4
    # The client paused at t_p (when it read the 429; the server and the client share one monotonic clock).
    # A request granted after t_p waits until t_p + 0.4, so a request reaching the server inside the pause was
    # granted before t_p: one of the <= 4 in flight then. Ordering only: a slow box delays events, never advances
    # them. Without the pause the 16 other requests would all arrive within it.
    t_p = m.gate.paused_until - 0.4
    assert s.rejected_at[0] <= t_p
    during = [t for t in s.admitted_at if t_p < t < t_p + 0.4]
    assert len(during) <= 4, during


def test_a_step_encodes_its_frame_once_for_every_role_and_sends_original_jpeg(serve, tmp_path, monkeypatch):
    from tea.method.decide import DecisionMaker
    from tea.method.tea_module import TEAConfig, TEAModule
    from tea.core.types import Segment

    img = np.random.default_rng(1).integers(0, 255, (72, 128, 3), dtype=np.uint8)
    p = tmp_path / "f.jpg"
    cv2.imwrite(str(p), img)
    raw = p.read_bytes()
    seen = []

    def answer(messages):
        user = messages[1].content
        imgs = [x for x in user if not isinstance(x, str)]
        seen.append(len(imgs))
        if any(isinstance(x, str) and "Segment 1" in x for x in user):
            return "<traversable_seg></traversable_seg><non-traversable_seg>1</non-traversable_seg>"
        return "<thought>t</thought><action>[FORWARD]</action><subtask_state>Subtask NO.1 keeps state of pending</subtask_state>"

    s = serve(latency_s=0.0, answer=answer)

    class Zone:
        name = "z"

        def segment(self, image):
            m = np.zeros(image.shape[:2], bool)
            m[36:] = True
            return [Segment(m)]

        def config_key(self):
            return "z"

    encodes = []
    real = T.encode_array
    monkeypatch.setattr(T, "encode_array", lambda a, fmt="png", q=95: encodes.append(fmt) or real(a, fmt, q))
    from tea.core.types import Subtask

    subs = [Subtask(1, "walk", "always", "at the pots")]
    for fmt, original in (("png", False), ("jpeg", True)):
        encodes.clear()
        model = _model(s.base_url, image_format=fmt, original_bytes=original)
        tea = TEAModule(Zone(), model, TEAConfig())
        dm = DecisionMaker(model)
        frame = Frame.from_file(p, tick=0)
        d = dm.decide(subs, ["pending"], frame)
        res = tea.check(frame, d.action)
        assert res.alarm is True
        dm.decide(subs, ["pending"], frame, res.map_image)  # the rethink
        dm.decide(subs, ["pending"], frame)  # a retry of the same frame
        if fmt == "png":  # the frame once, its overlay once, the map once: 3 encodes for 4 requests with 5 images
            assert encodes == ["png", "png", "png"]
        else:  # the frame is sent as its file's bytes: only the overlay and the map are encoded
            assert encodes == ["jpeg", "jpeg"]
            url = model.to_openai_messages([Message("user", [frame])])[0]["content"][0]["image_url"]["url"]
            assert url.startswith("data:image/jpeg;base64,") and base64.b64decode(url.split(",", 1)[1]) == raw
    # 8 requests; the server answered 6 (its memo is by body bytes: each round's retry was a memo hit)
    assert s.stats["requests"] == 8 and s.stats["memo_hits"] == 2 and seen == [1, 2, 2, 1, 2, 2]


def test_memo_file_round_trip_and_a_damaged_memo_names_its_line(serve, tmp_path):
    import json
    import urllib.request

    from tests.support.mock_server import load_memo

    calls = []
    path = tmp_path / "memo.jsonl"
    s = serve(latency_s=0.0, answer=lambda m: calls.append(1) or f"reply {m[0].content[0]}", memo_path=path)
    m = _model(s.base_url)
    assert m.chat([Message.text("user", "a")]).text == "reply a"
    req = urllib.request.Request(s.base_url + "/memo/save", data=b"", method="POST")
    assert json.loads(urllib.request.urlopen(req).read()) == {"saved": 1}
    s2 = serve(latency_s=0.0, answer=lambda m: calls.append(2) or "fresh", memo_path=path)
    assert _model(s2.base_url).chat([Message.text("user", "a")]).text == "reply a"  # from the file, not recomputed
    assert calls == [1] and s2.stats["memo_hits"] == 1
    path.write_text(path.read_text() + "not json\n")
    with pytest.raises(ValueError, match=r"memo.jsonl:2"):
        load_memo(path)
