"""tea-serve over a real websocket: auth, limits, typed errors, sessions that never disturb each other."""

from __future__ import annotations

import json
import os
import threading
import urllib.error
import urllib.request

import msgpack
import pytest
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import connect as _connect

from tea.core.errors import FatalError
from tea.data.a2a import load_dataset
from tea.runtime.lock import RunLock
from tea.serve import protocol as P
from tea.serve.client import PolicyClient, PolicyError
from tea.serve.policy import Policy
from tea.serve.server import ServeSettings, bearer_ok, read_token
from tests.serve.conftest import Running, compose_serve_cfg

TOKEN = "tok-" + "s3cr3t-for-the-serve-tests-0123456789"
ENV = "TEA_TEST_SERVE_TOKEN"


@pytest.fixture(scope="module")
def episodes(synth_split):
    return load_dataset(synth_split).episodes


@pytest.fixture(scope="module")
def srv(synth_split, tmp_path_factory):
    os.environ[ENV] = TOKEN
    r = Running(compose_serve_cfg(synth_split, tmp_path_factory.mktemp("serve") / "srv", f"serve.token_env={ENV}",
                                  "serve.max_message_bytes=1048576", "serve.max_sessions=4"))
    yield r
    r.stop()
    os.environ.pop(ENV, None)


def connect(url, **kw):
    """A raw websocket (no PolicyClient), open until closed."""
    return _connect(url, **kw).__enter__()


def raw(srv, token=TOKEN):
    ws = connect(srv.url, additional_headers={"Authorization": f"Bearer {token}"}, max_size=2**26, compression=None)
    hello = P.unpack(ws.recv(timeout=30))
    assert hello["type"] == "hello" and hello["protocol"] == P.PROTOCOL
    return ws


def ask(ws, msg):
    ws.send(msg if isinstance(msg, (bytes, str)) else P.pack(msg))
    return P.unpack(ws.recv(timeout=60))


def frame(ep, k=0):
    return ep.frames[k].read_bytes()


def test_hello_names_the_agent_and_the_stand_in(srv):
    with PolicyClient(srv.url, token=TOKEN) as c:
        assert c.hello["agent"] == "tea-agrivln" and c.hello["stand_in"] is True
        assert c.hello["max_message_bytes"] == 1048576 and len(c.hello["config_hash"]) == 16


def test_healthz_answers_json(srv):
    with urllib.request.urlopen(f"http://127.0.0.1:{srv.port}/healthz", timeout=30) as r:
        assert r.status == 200 and r.headers["Content-Type"] == "application/json"
        body = json.loads(r.read())
    assert body["status"] == "ok" and body["protocol"] == P.PROTOCOL


@pytest.mark.parametrize("token", [None, "wrong-token", TOKEN + "x"])
def test_a_missing_or_wrong_token_is_refused_with_401(srv, token):
    headers = {"Authorization": f"Bearer {token}"} if token else None
    with pytest.raises(InvalidStatus) as e:
        connect(srv.url, additional_headers=headers)
    assert e.value.response.status_code == 401


def test_other_paths_are_404(srv):
    with pytest.raises(urllib.error.HTTPError) as e:
        urllib.request.urlopen(f"http://127.0.0.1:{srv.port}/v2/other", timeout=30)
    assert e.value.code == 404


def test_bearer_comparison():
    assert bearer_ok("Bearer abc", "abc") and not bearer_ok("Bearer abd", "abc") and not bearer_ok("abc", "abc")
    assert not bearer_ok(None, "abc") and not bearer_ok("Basic abc", "abc")


def test_without_a_token_only_loopback_may_be_bound():
    assert read_token(ServeSettings(host="127.0.0.1", token_env="NOPE_NOT_SET"), {}) is None
    with pytest.raises(FatalError, match="reachable from other machines"):
        read_token(ServeSettings(host="0.0.0.0", token_env="NOPE_NOT_SET"), {})
    assert read_token(ServeSettings(host="0.0.0.0", token_env="T"), {"T": "x" * 20}) == "x" * 20


def test_bad_settings_stop_before_anything_runs():
    with pytest.raises(FatalError, match="serve.step_timeout_s"):
        ServeSettings(step_timeout_s=0)
    with pytest.raises(FatalError, match="serve.max_sessions"):
        ServeSettings(max_sessions=0)


def test_typed_errors_and_the_session_goes_on(srv, episodes):
    ep = episodes[0]
    ws = raw(srv)
    other = raw(srv)  # a second session, answered between every bad message of the first
    assert ask(other, {"type": "episode_start", "id": 1, "episode_id": ep.episode_id,
                       "instruction": ep.instruction})["type"] == "episode_started"
    bad = [
        (b"\x00\xffnot msgpack at all", P.BAD_REQUEST),
        ("a text frame", P.BAD_REQUEST),
        ({"type": "step", "id": 1, "tick": 0, "image": frame(ep)}, P.NO_EPISODE),  # before episode_start
        ({"type": "episode_end", "id": 2}, P.NO_EPISODE),
        (P.pack({"type": "step", "id": 3, "tick": 0, "image": b"\0" * (20 * 2**20)}), P.TOO_LARGE),  # 20 MB
        ({"type": "launch", "id": 4}, P.BAD_REQUEST),
    ]
    for k, (msg, code) in enumerate(bad):
        r = ask(ws, msg)
        assert r["type"] == "error" and r["code"] == code, (msg if isinstance(msg, dict) else k, r)
        a = ask(other, {"type": "step", "id": 10 + k, "tick": k, "image": frame(ep, k)})
        assert a["type"] == "action" and a["id"] == 10 + k and a["tick"] == k
    # the first session still works
    assert ask(ws, {"type": "episode_start", "id": 5, "episode_id": ep.episode_id,
                    "instruction": ep.instruction})["type"] == "episode_started"
    assert ask(ws, {"type": "step", "id": 6, "tick": 0, "image": b"\xff\xd8 torn"})["code"] == P.BAD_REQUEST
    r = ask(ws, {"type": "step", "id": 7, "tick": 0, "image": frame(ep)})
    assert r["type"] == "action" and r["action"] in ("[FORWARD]", "[LEFT ROTATE]", "[RIGHT ROTATE]", "[STOP]")
    assert ask(ws, {"type": "step", "id": 8, "tick": 0, "image": frame(ep)})["code"] == P.BAD_REQUEST  # not after
    assert ask(ws, {"type": "episode_end", "id": 9}) == {"type": "episode_ended", "id": 9, "steps": 1}
    assert ask(other, {"type": "episode_end", "id": 99})["steps"] == len(bad)
    ws.close()
    other.close()


def test_the_action_message_carries_the_alarm_evidence(srv, episodes):
    ep = episodes[0]
    with PolicyClient(srv.url, token=TOKEN) as c:
        subtasks = c.start(ep.episode_id, ep.instruction)
        assert subtasks and {"step", "subtask", "start_condition", "end_condition"} <= set(subtasks[0])
        r = c.step(0, frame(ep))
        assert set(r) >= {"id", "tick", "action", "alarm", "s_plus", "s_minus", "rethought", "thoughts", "server_ms"}
        assert r["server_ms"] > 0 and r["thoughts"]["decision"]
        if r["action"] in ("[FORWARD]", "[STOP]"):  # TEA ran: its scores are fractions of the zone
            assert 0.0 <= r["s_plus"] <= 1.0 and 0.0 <= r["s_minus"] <= 1.0 and isinstance(r["alarm"], bool)
        c.end()


def test_max_sessions_then_busy(srv):
    open_ = [raw(srv) for _ in range(4)]
    ws = connect(srv.url, additional_headers={"Authorization": f"Bearer {TOKEN}"})
    r = P.unpack(ws.recv(timeout=30))
    assert r["type"] == "error" and r["code"] == P.BUSY
    for w in open_ + [ws]:
        w.close()


def test_the_token_reaches_no_file(srv):
    for p in srv.out.rglob("*"):
        if p.is_file() and p.suffix in (".json", ".yaml", ".jsonl", ".log", ""):
            assert TOKEN not in p.read_text(errors="replace"), p


def test_a_step_past_its_deadline_is_a_timeout_error_and_ends_the_episode(synth_split, tmp_path, episodes,
                                                                          start_server, monkeypatch):
    release = threading.Event()
    step = Policy.step

    def slow(self, s, tick, image):
        if tick == 1:
            release.wait(300)  # held until the test has seen the timeout
        return step(self, s, tick, image)

    monkeypatch.setattr(Policy, "step", slow)
    # the deadline far above a loaded box's step time: only the held step can miss it
    r = start_server(compose_serve_cfg(synth_split, tmp_path / "slow", "serve.step_timeout_s=30"))
    ep = episodes[0]
    with PolicyClient(r.url) as c:
        c.start(ep.episode_id, ep.instruction)
        c.step(0, frame(ep))
        with pytest.raises(PolicyError) as e:
            c.step(1, frame(ep, 1))
        assert e.value.code == P.TIMEOUT
        release.set()
        with pytest.raises(PolicyError) as e:
            c.step(2, frame(ep, 2))
        assert e.value.code == P.NO_EPISODE
        c.start(ep.episode_id, ep.instruction)  # a new episode starts fine
        assert c.step(0, frame(ep))["type"] == "action"
        c.end()
    r.stop()
    timed_out = json.loads((r.out / ep.episode_id / "episode.json").read_text())
    assert timed_out["ended"] == "timeout" and timed_out["steps"] == 1 and "30 s" in timed_out["error"]
    assert (r.out / f"{ep.episode_id}__2" / "predict.json").is_file()  # the second episode never overwrites it


def test_an_idle_session_is_closed_and_its_episode_recorded(synth_split, tmp_path, episodes, start_server):
    # idle far above the test's own gaps between messages on a loaded box
    r = start_server(compose_serve_cfg(synth_split, tmp_path / "idle", "serve.idle_s=3"))
    ep = episodes[0]
    ws = connect(r.url)
    ws.recv(timeout=30)
    ws.send(P.pack({"type": "episode_start", "id": 1, "episode_id": ep.episode_id, "instruction": ep.instruction}))
    ws.recv(timeout=60)
    ws.send(P.pack({"type": "step", "id": 2, "tick": 0, "image": frame(ep)}))
    ws.recv(timeout=60)
    with pytest.raises(ConnectionClosed) as e:
        ws.recv(timeout=60)
    assert "idle" in (e.value.rcvd.reason if e.value.rcvd else "")
    r.stop()
    info = json.loads((r.out / ep.episode_id / "episode.json").read_text())
    assert info["ended"] == "idle" and info["steps"] == 1


def test_stopping_records_open_episodes_and_releases_the_folder(synth_split, tmp_path, episodes, start_server):
    r = start_server(compose_serve_cfg(synth_split, tmp_path / "drain"))
    ep = episodes[0]
    c = PolicyClient(r.url)
    c.start(ep.episode_id, ep.instruction)
    c.step(0, frame(ep))
    r.stop()
    info = json.loads((r.out / ep.episode_id / "episode.json").read_text())
    assert info["steps"] == 1 and info["ended"] == "server_stopped"
    RunLock(r.out).acquire().release()  # the folder is free again (a held lock would refuse with the PID)
    assert (r.out / ep.episode_id / "frames" / "frame_0'0.jpg").read_bytes() == frame(ep)  # the camera's bytes


def test_msgpack_maps_with_non_string_keys_are_refused(srv):
    ws = raw(srv)
    r = ask(ws, msgpack.packb({1: "x", "type": "step"}))
    assert r["code"] == P.BAD_REQUEST
    ws.close()
