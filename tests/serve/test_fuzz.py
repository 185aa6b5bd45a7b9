"""1,000 randomly mutated messages never crash the server or stall another session."""

from __future__ import annotations

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from websockets.sync.client import connect

from tea.data.a2a import load_dataset
from tea.serve import protocol as P
from tests.serve.conftest import Running, compose_serve_cfg


@pytest.fixture(scope="module")
def fuzz_env(synth_split, tmp_path_factory):
    r = Running(compose_serve_cfg(synth_split, tmp_path_factory.mktemp("fuzz") / "srv"))
    ep = load_dataset(synth_split).episodes[0]
    ws = connect(r.url, max_size=2**26).__enter__()
    other = connect(r.url, max_size=2**26).__enter__()
    for w in (ws, other):
        assert P.unpack(w.recv(timeout=30))["type"] == "hello"
    other.send(P.pack({"type": "episode_start", "id": 0, "episode_id": ep.episode_id, "instruction": ep.instruction}))
    assert P.unpack(other.recv(timeout=60))["type"] == "episode_started"
    state = {"tick": 0, "n": 0}
    yield r, ws, other, ep, state
    ws.close()
    other.close()
    r.stop()


VALID = [
    {"type": "episode_start", "id": 1, "episode_id": "farm_1", "instruction": "Walk to the pots."},
    {"type": "step", "id": 2, "tick": 0, "image": b"\xff\xd8\xff\xe0 not really a jpeg"},
    {"type": "episode_end", "id": 3},
]
scalars = st.one_of(st.none(), st.booleans(), st.integers(-2**70, 2**70), st.floats(allow_nan=True),
                    st.text(max_size=30), st.binary(max_size=64))
values = st.recursive(scalars, lambda c: st.one_of(st.lists(c, max_size=4),
                                                   st.dictionaries(st.text(max_size=8), c, max_size=4)), max_leaves=12)


def _encode(obj):
    try:
        return P.pack(obj)
    except (TypeError, OverflowError, ValueError):  # an integer msgpack cannot carry: send its text
        return repr(obj).encode()


@st.composite
def mutated(draw):
    base = dict(draw(st.sampled_from(VALID)))
    how = draw(st.sampled_from(["field", "drop", "bytes", "random"]))
    if how == "field":
        base[draw(st.sampled_from(["type", "id", "tick", "image", "episode_id", "instruction", "extra"]))] = draw(values)
        return _encode(base)
    if how == "drop":
        base.pop(draw(st.sampled_from(sorted(base))), None)
        return _encode(base)
    if how == "bytes":  # flip, cut and splice the encoded message
        data = bytearray(_encode(base))
        for _ in range(draw(st.integers(1, 4))):
            i = draw(st.integers(0, len(data) - 1))
            data[i] = draw(st.integers(0, 255))
        return bytes(data[: draw(st.integers(0, len(data)))]) or b"\xc1"
    return _encode(draw(values))


@settings(max_examples=1000, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
@given(msg=mutated())
def test_mutated_messages_get_typed_replies_and_never_stall_another_session(fuzz_env, msg):
    r, ws, other, ep, state = fuzz_env
    ws.send(msg)
    reply = P.unpack(ws.recv(timeout=60))
    assert reply["type"] in ("error", "episode_started", "episode_ended", "action")
    if reply["type"] == "error":
        assert reply["code"] in P.ERROR_CODES
    state["n"] += 1
    if state["n"] % 50 == 0:  # the other session keeps stepping through the fuzzing
        k = state["tick"]
        other.send(P.pack({"type": "step", "id": 1000 + k, "tick": k, "image": ep.frames[k].read_bytes()}))
        a = P.unpack(other.recv(timeout=60))
        assert a["type"] == "action" and a["tick"] == k
        state["tick"] += 1
