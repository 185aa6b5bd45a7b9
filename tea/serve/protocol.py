"""The wire protocol ``tea-policy/1`` (docs/serving.md has the message table): one msgpack map per websocket message,
checked here before anything acts on it. Only msgpack's own types cross the wire, never pickle; a numpy array is a
typed buffer (``{"__ndarray__": true, "dtype", "shape", "data"}``) rebuilt once its dtype, shape and size are checked.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import msgpack
import numpy as np

PROTOCOL = "tea-policy/1"
PATH = "/v1/policy"
HEALTH_PATH = "/healthz"

# error codes (``{"type": "error", "id", "code", "message"}``)
BAD_REQUEST = "bad_request"
TOO_LARGE = "too_large"
UNAUTHORIZED = "unauthorized"
NO_EPISODE = "no_episode"
BUSY = "busy"
TIMEOUT = "timeout"
INTERNAL = "internal"
ERROR_CODES = (BAD_REQUEST, TOO_LARGE, UNAUTHORIZED, NO_EPISODE, BUSY, TIMEOUT, INTERNAL)

REQUEST_TYPES = ("episode_start", "step", "episode_end")
MAX_TICK = 10 * 60 * 5  # ten minutes of 0.2 s ticks: far beyond any A2A episode
MAX_TEXT = 20_000  # characters of an instruction or an episode id
ARRAY_DTYPES = ("|u1",)  # frames as BGR uint8 only: what the agent's roles take


class ProtocolError(Exception):
    """A message that cannot be served: answered with an ``error`` of ``code``; the session goes on."""

    def __init__(self, code: str, message: str, request_id: Any = None):
        super().__init__(message)
        self.code, self.message, self.request_id = code, message, request_id


@dataclass(frozen=True)
class EpisodeStart:
    id: Any
    episode_id: str
    instruction: str


@dataclass(frozen=True)
class Step:
    id: Any
    tick: int
    image: bytes | np.ndarray  # encoded JPEG / PNG bytes as the camera sent them, or a BGR uint8 array


@dataclass(frozen=True)
class EpisodeEnd:
    id: Any


Request = EpisodeStart | Step | EpisodeEnd


# --------------------------------------------------------------------------- encoding

def _default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        a = np.ascontiguousarray(obj)
        return {"__ndarray__": True, "dtype": a.dtype.str, "shape": list(a.shape), "data": a.tobytes()}
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"cannot send {type(obj).__name__} in a {PROTOCOL} message")


def pack(msg: dict[str, Any]) -> bytes:
    return msgpack.packb(msg, default=_default, use_bin_type=True)


def unpack(data: bytes | str, max_bytes: int | None = None) -> dict[str, Any]:
    """One message as a map; anything else is a ``bad_request`` (``too_large`` past ``max_bytes``)."""
    if isinstance(data, str):
        raise ProtocolError(BAD_REQUEST, "text frames are not part of the protocol: send msgpack as binary frames")
    if max_bytes is not None and len(data) > max_bytes:
        raise ProtocolError(TOO_LARGE, f"message of {len(data)} bytes exceeds the server's {max_bytes}")
    try:
        # no ext types; msgpack bounds container sizes by the message's own length and nesting by its stack
        msg = msgpack.unpackb(data, raw=False, strict_map_key=True, use_list=True, ext_hook=_no_ext)
    except ProtocolError:
        raise
    except Exception as e:  # msgpack's ExtraData, FormatError, StackError, ValueError, UnicodeDecodeError...
        raise ProtocolError(BAD_REQUEST, f"not a msgpack message ({type(e).__name__})") from None
    if not isinstance(msg, dict):
        raise ProtocolError(BAD_REQUEST, f"a message is a map, got {type(msg).__name__}")
    return msg


def _no_ext(code: int, data: bytes) -> Any:
    raise ProtocolError(BAD_REQUEST, f"msgpack extension type {code} is not part of the protocol")


def array_from_wire(obj: dict[str, Any], rid: Any = None) -> np.ndarray:
    """A step's typed buffer back to an array, after its dtype, shape and size are checked."""
    dtype, shape, data = obj.get("dtype"), obj.get("shape"), obj.get("data")
    if dtype not in ARRAY_DTYPES:
        raise ProtocolError(BAD_REQUEST, f"step: image array dtype must be one of {ARRAY_DTYPES}, got {dtype!r}", rid)
    if (not isinstance(shape, list) or len(shape) != 3 or shape[2] != 3
            or not all(isinstance(s, int) and not isinstance(s, bool) and s > 0 for s in shape)):
        raise ProtocolError(BAD_REQUEST, f"step: image array shape must be [h, w, 3], got {shape!r}", rid)
    if not isinstance(data, bytes) or len(data) != shape[0] * shape[1] * 3:
        raise ProtocolError(BAD_REQUEST, "step: image array data does not match its shape", rid)
    return np.frombuffer(data, dtype=np.uint8).reshape(shape)


# --------------------------------------------------------------------------- requests

def _text(msg: dict, key: str, rid: Any) -> str:
    v = msg.get(key)
    if not isinstance(v, str) or not v.strip():
        raise ProtocolError(BAD_REQUEST, f"{msg.get('type')}: {key!r} must be a non-empty string", rid)
    if len(v) > MAX_TEXT:
        raise ProtocolError(BAD_REQUEST, f"{msg.get('type')}: {key!r} longer than {MAX_TEXT} characters", rid)
    return v


def parse_request(msg: dict[str, Any]) -> Request:
    """A checked request, or ``ProtocolError`` (``bad_request``) naming what is wrong."""
    kind = msg.get("type")
    if kind not in REQUEST_TYPES:
        raise ProtocolError(BAD_REQUEST, f"unknown message type {kind!r}: one of {', '.join(REQUEST_TYPES)}",
                            msg.get("id") if isinstance(msg.get("id"), (int, str)) else None)
    rid = msg.get("id")
    if rid is None or isinstance(rid, bool) or not isinstance(rid, (int, str)):
        raise ProtocolError(BAD_REQUEST, "a request needs an 'id' (an integer or a string) to echo")
    if isinstance(rid, str) and len(rid) > 256 or isinstance(rid, int) and abs(rid) >= 2**63:
        raise ProtocolError(BAD_REQUEST, "'id' too long")
    if kind == "episode_start":
        episode_id = _text(msg, "episode_id", rid)
        if "/" in episode_id or "\\" in episode_id or episode_id in (".", "..") or episode_id.startswith("."):
            raise ProtocolError(BAD_REQUEST, "episode_start: 'episode_id' must be a plain name (no path)", rid)
        return EpisodeStart(rid, episode_id, _text(msg, "instruction", rid))
    if kind == "step":
        tick = msg.get("tick")
        if not isinstance(tick, int) or isinstance(tick, bool) or not 0 <= tick <= MAX_TICK:
            raise ProtocolError(BAD_REQUEST, f"step: 'tick' must be an integer in [0, {MAX_TICK}], got {tick!r}", rid)
        image = msg.get("image")
        if isinstance(image, dict) and image.get("__ndarray__") is True:
            image = array_from_wire(image, rid)
        elif not isinstance(image, bytes) or not image:
            raise ProtocolError(BAD_REQUEST, "step: 'image' must be the frame's JPEG / PNG bytes or a typed array",
                                rid)
        return Step(rid, tick, image)
    return EpisodeEnd(rid)


# --------------------------------------------------------------------------- replies

def hello(agent: str, config_hash: str, stand_in: bool, max_message_bytes: int) -> dict[str, Any]:
    return {"type": "hello", "protocol": PROTOCOL, "agent": agent, "config_hash": config_hash,
            "stand_in": bool(stand_in), "max_message_bytes": int(max_message_bytes)}


def error(code: str, message: str, request_id: Any = None) -> dict[str, Any]:
    assert code in ERROR_CODES, code
    return {"type": "error", "id": request_id, "code": code, "message": str(message)}
