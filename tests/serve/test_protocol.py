"""tea-policy/1 messages: what is accepted, and the error each malformed request gets."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest

from tea.serve import protocol as P


def roundtrip(msg):
    return P.parse_request(P.unpack(P.pack(msg)))


def test_a_step_with_jpeg_bytes_and_one_with_a_typed_array():
    s = roundtrip({"type": "step", "id": 7, "tick": 3, "image": b"\xff\xd8jpeg"})
    assert isinstance(s, P.Step) and (s.id, s.tick, s.image) == (7, 3, b"\xff\xd8jpeg")
    img = np.arange(2 * 3 * 3, dtype=np.uint8).reshape(2, 3, 3)
    s = roundtrip({"type": "step", "id": "a", "tick": 0, "image": img})
    assert isinstance(s.image, np.ndarray) and s.image.dtype == np.uint8 and np.array_equal(s.image, img)


def test_episode_start_and_end():
    s = roundtrip({"type": "episode_start", "id": 1, "episode_id": "garden_1", "instruction": "Walk to the pots."})
    assert s == P.EpisodeStart(1, "garden_1", "Walk to the pots.")
    assert roundtrip({"type": "episode_end", "id": 2}) == P.EpisodeEnd(2)


@pytest.mark.parametrize("msg, code, words", [
    ({"type": "nope", "id": 1}, P.BAD_REQUEST, "unknown message type"),
    ({"type": "step", "tick": 1, "image": b"x"}, P.BAD_REQUEST, "'id'"),
    ({"type": "step", "id": True, "tick": 1, "image": b"x"}, P.BAD_REQUEST, "'id'"),
    ({"type": "step", "id": 1, "tick": -1, "image": b"x"}, P.BAD_REQUEST, "'tick'"),
    ({"type": "step", "id": 1, "tick": 1.5, "image": b"x"}, P.BAD_REQUEST, "'tick'"),
    ({"type": "step", "id": 1, "tick": 1, "image": "text"}, P.BAD_REQUEST, "'image'"),
    ({"type": "step", "id": 1, "tick": 1, "image": b""}, P.BAD_REQUEST, "'image'"),
    ({"type": "step", "id": 1, "tick": 1, "image": {"__ndarray__": True, "dtype": "<f8", "shape": [2, 2, 3],
                                                    "data": b"\0" * 96}}, P.BAD_REQUEST, "dtype"),
    ({"type": "step", "id": 1, "tick": 1, "image": {"__ndarray__": True, "dtype": "|u1", "shape": [2, 2, 3],
                                                    "data": b"\0" * 5}}, P.BAD_REQUEST, "does not match"),
    ({"type": "step", "id": 1, "tick": 1, "image": {"__ndarray__": True, "dtype": "|u1", "shape": [2, 2],
                                                    "data": b"\0" * 4}}, P.BAD_REQUEST, "shape"),
    ({"type": "episode_start", "id": 1, "episode_id": "../x", "instruction": "go"}, P.BAD_REQUEST, "plain name"),
    ({"type": "episode_start", "id": 1, "episode_id": "a", "instruction": ""}, P.BAD_REQUEST, "'instruction'"),
])
def test_malformed_requests_name_the_problem(msg, code, words):
    with pytest.raises(P.ProtocolError) as e:
        roundtrip(msg)
    assert e.value.code == code and words in e.value.message


def test_request_id_is_echoed_in_the_error_when_it_is_usable():
    with pytest.raises(P.ProtocolError) as e:
        roundtrip({"type": "step", "id": 42, "tick": -3, "image": b"x"})
    assert e.value.request_id == 42


@pytest.mark.parametrize("data, words", [
    (b"\xc1garbage", "not a msgpack"),
    (msgpack.packb([1, 2, 3]), "a message is a map"),
    (msgpack.packb(msgpack.ExtType(5, b"pickle?")), "extension type 5"),
    (b"\x91" * 100_000 + b"\xc0", "not a msgpack"),  # 100k-deep nesting: msgpack's own stack limit
    ("text frame", "binary frames"),
])
def test_garbage_is_a_bad_request(data, words):
    with pytest.raises(P.ProtocolError) as e:
        P.unpack(data)
    assert e.value.code == P.BAD_REQUEST and words in e.value.message


def test_a_message_past_the_cap_is_too_large():
    with pytest.raises(P.ProtocolError) as e:
        P.unpack(P.pack({"type": "step", "id": 1, "tick": 0, "image": b"\0" * 1000}), max_bytes=100)
    assert e.value.code == P.TOO_LARGE


def test_pack_refuses_what_msgpack_cannot_carry():
    with pytest.raises(TypeError, match="cannot send"):
        P.pack({"x": object()})
