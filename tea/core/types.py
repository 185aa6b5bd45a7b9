"""The project's vocabulary: plain dataclasses and constants shared by every module.

Times: the A2A benchmark runs at 5 FPS. Internally every moment of the agent's clock is an integer
*tick* k (t = 0.2 k seconds). Label times are hand-annotated floats; they are compared against ticks in
integer milliseconds (``to_ms``), so 0.6 s or 12.4 s never miss because of float rounding.
"""

from __future__ import annotations

import base64
import math
import hashlib
import re
import threading
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from tea.core import masks
from tea.core.frames import PNG_SIGNATURE, decode_frame_bytes, jpeg_problem, jpeg_size, png_size
from tea.core.errors import EpisodeError

# --------------------------------------------------------------------------- actions


# The agent's action space: the exact strings of the A2A files.
AGENT_ACTIONS: tuple[str, ...] = ("[FORWARD]", "[LEFT ROTATE]", "[RIGHT ROTATE]", "[STOP]")
FORWARD, LEFT, RIGHT, STOP = AGENT_ACTIONS
WAIT = "[WAIT]"  # appears in labels only: either neighbouring action is right
LABEL_ACTIONS: tuple[str, ...] = AGENT_ACTIONS + (WAIT,)

SCENES: tuple[str, ...] = ("farm", "greenhouse", "forest", "mountain", "garden", "village")
GROUND_CATEGORIES: tuple[str, ...] = ("paved_road", "dirt", "meadow", "sparse_plant")

# --------------------------------------------------------------------------- time

FPS = 5
STEP_S = 0.2
STEP_MS = 200
LABEL_END_SENTINEL = 999.0  # the last [STOP] segment ends here


def to_ms(t: float) -> int:
    """Seconds -> integer milliseconds (labels are compared rounded to 3 decimals)."""
    return int(round(float(t) * 1000.0))


def tick_ms(k: int) -> int:
    return STEP_MS * int(k)


def tick_time(k: int) -> float:
    """Tick -> seconds. ``k / 5`` is the correctly rounded double of the decimal, equal to the JSON literal."""
    return int(k) / FPS


def time_to_tick(t: float) -> int:
    """Seconds on the 0.2 s grid -> tick. Raises if ``t`` is not on the grid (within 1 ms)."""
    k, rem = divmod(to_ms(t) + 1, STEP_MS)  # +1: 1 ms below a tick rounds up to it
    if rem > 2:
        raise ValueError(f"time {t!r} s is not on the 0.2 s grid")
    return k


def ticks_until(t: float) -> int:
    """The last tick whose time is <= t (float-safe)."""
    return to_ms(t) // STEP_MS


REFERENCE_TAIL_S = 0.4  # the reference loop runs to label stop + 0.4 s (FPS 5 x safe_redundancy 2 in the released code)
HORIZONS = ("released", "exact")


def horizon_tick(label_stop_s: float, horizon: str = "released") -> int:
    """``exact``: the last tick <= label stop + 0.4 s. ``released``: the last tick of the last integer second that
    is < label stop + 0.4 s (the released ``while t_a < max_time`` over integer seconds t_a)."""
    end = label_stop_s + REFERENCE_TAIL_S
    if horizon == "exact":
        return ticks_until(end)
    if horizon != "released":
        raise ValueError(f"loop.horizon must be one of {HORIZONS}, got {horizon!r}")
    return math.ceil(round(end, 6)) * FPS - 1


_TIME_STR = re.compile(r"^(\d+)'(\d)$")


def format_time(k: int) -> str:
    """Tick -> the A2A time string ``S'D``: tick 62 -> ``12'4``."""
    tenths = 2 * int(k)
    return f"{tenths // 10}'{tenths % 10}"


def parse_time(s: str) -> int:
    """The A2A time string ``S'D`` (also the file stem part of ``frame_S'D.jpg``) -> tick."""
    m = _TIME_STR.match(s.strip())
    if not m:
        raise ValueError(f"not an A2A time string (S'D): {s!r}")
    tenths = int(m.group(1)) * 10 + int(m.group(2))
    if tenths % 2:
        raise ValueError(f"A2A time {s!r} is not on the 0.2 s grid (tenths must be even)")
    return tenths // 2


def frame_name(k: int) -> str:
    return f"frame_{format_time(k)}.jpg"


# --------------------------------------------------------------------------- episodes


@dataclass(frozen=True)
class LabelSpan:
    """One segment of ``label.json``: ``action`` holds on [start, end)."""

    start: float
    end: float
    action: str

    @property
    def start_ms(self) -> int:
        return to_ms(self.start)

    @property
    def end_ms(self) -> int:
        return to_ms(self.end)


@dataclass
class Episode:
    """One A2A episode. Frames load lazily from ``frames``: tick -> file path."""

    episode_id: str
    scene: str
    instruction: str
    length: float  # metres; <= 0 means unknown
    labels: tuple[LabelSpan, ...]
    frames: dict[int, Path] = field(default_factory=dict, repr=False)
    path: Path | None = None
    ground: str | None = None  # optional annotation: one of GROUND_CATEGORIES
    extra: dict[str, Any] = field(default_factory=dict, repr=False)  # unknown info.json keys, kept
    frame_size: tuple[int, int] | None = None  # (w, h) every frame is resized to when read; None: as it is

    @property
    def label_stop_time(self) -> float:
        return self.labels[-1].start

    @property
    def label_stop_tick(self) -> int:
        """The last tick at or before the label stop time."""
        return ticks_until(self.label_stop_time)

    @property
    def last_frame_tick(self) -> int:
        return max(self.frames) if self.frames else -1

    def frame_path(self, k: int) -> Path:
        try:
            return self.frames[k]
        except KeyError:
            raise KeyError(f"{self.episode_id}: no frame for t={format_time(k)} ({frame_name(k)})") from None

    def load_frame(self, k: int) -> np.ndarray:
        """The frame at tick k as a BGR uint8 array (h, w, 3), decoded strictly: a truncated or unreadable file
        raises ``tea.core.errors.EpisodeError`` naming it (``tea.core.frames.decode_frame_bytes``)."""
        return self.frame(k).array

    def frame(self, k: int) -> "Frame":
        """The frame at tick k: its file's bytes, decoded only when some consumer needs pixels."""
        return Frame.from_file(self.frame_path(k), tick=k, size=self.frame_size)


# --------------------------------------------------------------------------- images of a step

_MIME = {"jpeg": "image/jpeg", "png": "image/png"}


def _norm_format(fmt: str) -> str:
    f = str(fmt).lower().lstrip(".")
    f = "jpeg" if f == "jpg" else f
    if f not in _MIME:
        raise ValueError(f"image format must be png or jpeg, got {fmt!r}")
    return f


def _key(kind: str, fmt: str, quality: int) -> tuple:
    return kind, fmt, int(quality) if fmt == "jpeg" else None


class Frame:
    """One image of a step, shared by every role and retry (thread-safe): its file's bytes (``source``: an A2A JPEG
    is sent unchanged), its pixels (``array``: read-only, so no consumer changes what another one sees; decoded or
    drawn at most once) and its ``digest`` (hashed at most once), with one cache of what is derived from them: each
    encoding and data URL per (format, quality), and ``memo``.

    Sources: a file (``from_file``), an array (``from_array``) or a maker (``lazy``: derived images such as the
    overlays O_i and the map O, drawn only when some consumer needs pixels or bytes; their digest is given, computed
    from what they are made of, so cache keys never need the pixels). A data URL can be ``promise``d: made elsewhere
    (a worker process) and collected on first use.
    """

    __slots__ = ("tick", "path", "source", "source_format", "_array", "_make", "_digest", "_cache", "_lock")

    def __init__(self, array: np.ndarray | None = None, *, source: bytes | None = None, source_format: str | None = None,
                 make: Callable[[], np.ndarray] | None = None, digest: str | None = None, tick: int | None = None,
                 path: Path | None = None):
        if array is None and source is None and make is None:
            raise ValueError("a Frame needs an array, encoded bytes or a maker")
        if array is not None:  # a read-only view: consumers cannot change what the others see (the caller's stays)
            array = array.view()
            array.flags.writeable = False
        self._array = array
        self.source = source
        self.source_format = _norm_format(source_format) if source_format else None
        self._make = make
        self._digest = digest
        self.tick = tick
        self.path = path
        self._cache: dict[Any, Any] = {}
        self._lock = threading.Lock()

    # -- constructors
    @classmethod
    def from_file(cls, path: Path | str, tick: int | None = None, size: tuple[int, int] | None = None) -> "Frame":
        """The file's frame; with ``size`` (w, h), a frame of another size is resized to it (INTER_AREA), its pixels
        then made on first use and its bytes re-encoded (the source is not sent)."""
        p = path if isinstance(path, Path) else Path(path)
        try:
            with open(p, "rb", buffering=0) as f:  # unbuffered: one read, no BufferedReader (half Path.read_bytes' CPU)
                data = f.readall()
        except OSError as e:
            raise EpisodeError(p, f"unreadable frame: {e.strerror or e}") from None
        fmt = "png" if data[:8] == PNG_SIGNATURE else "jpeg" if data[:2] == b"\xff\xd8" else None
        if fmt == "jpeg":  # checked on read, not on decode: an agent that never needs pixels still meets a torn file
            problem = jpeg_problem(data)
            if problem:
                raise EpisodeError(p, problem)
        elif not data:
            raise EpisodeError(p, "empty file")
        if fmt is None:
            return cls(make=lambda: _imread(p), tick=tick, path=p)
        if size is not None:
            have = jpeg_size(data) if fmt == "jpeg" else png_size(data)
            if have is not None and tuple(have) != tuple(size):
                digest = hashlib.sha256(f"resized:{size[0]}x{size[1]}:".encode() + data).hexdigest()
                return cls(make=lambda: _resized(data, p, size), digest=digest, tick=tick, path=p)
        return cls(source=data, source_format=fmt, tick=tick, path=p)

    @classmethod
    def from_array(cls, array: np.ndarray, digest: str | None = None, tick: int | None = None) -> "Frame":
        return cls(np.asarray(array), digest=digest, tick=tick)

    @classmethod
    def lazy(cls, make: Callable[[], np.ndarray], digest: str) -> "Frame":
        return cls(make=make, digest=digest)

    @classmethod
    def of(cls, image: "Frame | np.ndarray", tick: int | None = None) -> "Frame":
        """A frame as is; an array wrapped (once: wrap it yourself to share it between calls)."""
        return image if isinstance(image, Frame) else cls.from_array(image, tick=tick)

    # -- pixels and identity
    @property
    def decoded(self) -> bool:
        return self._array is not None

    @property
    def array(self) -> np.ndarray:
        """BGR uint8 (h, w, 3), read-only; decoded (or drawn) on first use, once."""
        a = self._array
        if a is not None:
            return a
        with self._lock:
            if self._array is None:
                a = self._make() if self._make is not None else decode_frame_bytes(self.source, self.path)
                a.flags.writeable = False
                self._array = a
                self._make = None  # drop the closure (and what it holds) once drawn
            return self._array

    @property
    def shape(self) -> tuple[int, ...]:
        return self.array.shape

    @property
    def digest(self) -> str:
        """One content hash, reused by every cache key: of the file bytes, else given, else of the pixels."""
        if self._digest is None:
            src = self.source
            self._digest = hashlib.sha256(b"encoded:" + src).hexdigest() if src is not None else array_digest(self.array)
        return self._digest

    # -- bytes
    def _own_bytes(self, fmt: str, original: bool) -> bool:
        return original and self.source is not None and self.source_format == fmt

    def encoded(self, fmt: str = "png", quality: int = 95, original: bool = True) -> tuple[bytes, str]:
        """(bytes, format). With ``original`` and a source in ``fmt`` (an unmodified A2A JPEG), the source bytes
        unchanged; otherwise the pixels encoded once per (format, quality) and kept (or the bytes of a promised data
        URL, without pixels)."""
        fmt = _norm_format(fmt)
        if self._own_bytes(fmt, original):
            return self.source, fmt
        key = _key("enc", fmt, quality)
        if key not in self._cache and _key("url", fmt, quality) in self._cache:
            url = self.data_url(fmt, quality, original=False)
            return self.memo(key, lambda: (base64.b64decode(url.as_bytes().split(b",", 1)[1]), fmt))
        return self.memo(key, lambda: (encode_array(self.array, fmt, quality), fmt))

    def data_url(self, fmt: str = "png", quality: int = 95, original: bool = True) -> "DataURL":
        """``encoded(...)`` as a data URL, made once and kept (every role and retry sends the same string); a
        promised one is collected once from its ``result()`` (the URL's text or ASCII bytes, base64 made there)."""
        fmt = _norm_format(fmt)
        if self._own_bytes(fmt, original):
            return self.memo(("url-source", fmt), lambda: make_data_url(self.source, fmt))
        key = _key("url", fmt, quality)
        v = self._cache.get(key)
        if v is not None and not isinstance(v, DataURL):  # promised
            url = DataURL.of(v.result())
            with self._lock:
                if self._cache[key] is v:
                    self._cache[key] = url
                return self._cache[key]
        return self.memo(key, lambda: make_data_url(self.encoded(fmt, quality, original=False)[0], fmt))

    def promise(self, fmt: str, quality: int, pending: Any) -> None:
        """The data URL for (``fmt``, ``quality``) will come from ``pending.result()`` (made elsewhere, e.g. in a worker
        process), unless one is made already."""
        with self._lock:
            self._cache.setdefault(_key("url", _norm_format(fmt), quality), pending)

    def has_data_url(self, fmt: str, quality: int = 95) -> bool:
        """Is a data URL for (fmt, quality) made or promised already (not counting the source's own bytes)?"""
        return _key("url", _norm_format(fmt), quality) in self._cache

    def existing_encoding(self, fmt: str) -> tuple[bytes, str] | None:
        """Bytes in ``fmt`` that exist already (the source, an encoding or data URL made or promised), else None."""
        fmt = _norm_format(fmt)
        if self._own_bytes(fmt, True):
            return self.source, fmt
        for key in list(self._cache):
            if key[:1] in (("enc",), ("url",)) and key[1] == fmt:
                return self.encoded(fmt, key[2] or 95, original=False)
        return None

    def memo(self, key: Any, fn: Callable[[], Any]) -> Any:
        """The frame's cache for derived values (encodings, data URLs, blends): kept once made (two threads that
        race may both compute it; the first result is kept and returned to both)."""
        try:
            return self._cache[key]
        except KeyError:
            pass
        v = fn()
        with self._lock:
            return self._cache.setdefault(key, v)

    def __repr__(self) -> str:
        src = f"{self.source_format}:{len(self.source)}B" if self.source is not None \
            else "array" if self._array is not None else "lazy"
        return f"Frame(tick={self.tick}, {src}, decoded={self.decoded})"


def _resized(data: bytes, path: Path, size: tuple[int, int]) -> np.ndarray:
    import cv2

    img = decode_frame_bytes(data, path)
    return cv2.resize(img, (int(size[0]), int(size[1])), interpolation=cv2.INTER_AREA)


def _imread(p: Path) -> np.ndarray:
    import cv2

    img = cv2.imread(str(p), cv2.IMREAD_COLOR)
    if img is None:
        raise EpisodeError(p, "unreadable image (neither JPEG nor PNG, and cv2 could not decode it)")
    return img


class DataURL(str):
    """A data URL: ASCII base64 after a fixed prefix, so JSON-safe by construction; request bodies splice it in as is
    (``tea.vlm.openai_backend.dumps_body``). ``ascii`` keeps its bytes when it was made from them."""

    ascii: bytes | None = None

    @classmethod
    def of(cls, value: "str | bytes") -> "DataURL":
        """From a data URL's text or its ASCII bytes (what a worker process sends)."""
        if isinstance(value, (bytes, bytearray)):
            d = cls(value.decode("ascii"))
            d.ascii = bytes(value)
            return d
        return cls(value)

    def as_bytes(self) -> bytes:
        return self.ascii if self.ascii is not None else self.encode("ascii")


def data_url_ascii(data: bytes, fmt: str) -> bytes:
    """The data URL of ``data`` as ASCII bytes (``make_data_url`` without the text)."""
    return b"".join((b"data:", _MIME[_norm_format(fmt)].encode("ascii"), b";base64,", base64.b64encode(data)))


def make_data_url(data: bytes, fmt: str) -> DataURL:
    return DataURL.of(data_url_ascii(data, fmt))


def array_digest(img: np.ndarray) -> str:
    """Content hash of an image array (shape, dtype and bytes)."""
    h = hashlib.sha256()
    h.update(str((img.shape, str(img.dtype))).encode())
    h.update(np.ascontiguousarray(img).data)
    return h.hexdigest()


def encode_array(img: np.ndarray, fmt: str = "png", quality: int = 95) -> bytes:
    """BGR array -> encoded bytes (PNG: lossless, so overlays keep their exact colours)."""
    import cv2

    fmt = _norm_format(fmt)
    params = [cv2.IMWRITE_JPEG_QUALITY, int(quality)] if fmt == "jpeg" else []
    ok, buf = cv2.imencode(".jpg" if fmt == "jpeg" else ".png", img, params)
    if not ok:
        raise ValueError("could not encode image")
    return buf.tobytes()


# --------------------------------------------------------------------------- plans and decisions


@dataclass
class Subtask:
    step: int
    subtask: str
    start_condition: str
    end_condition: str

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class Decision:
    """One decision-maker reply, parsed. ``action`` is None when no action tag could be read."""

    action: str | None
    thought: str = ""
    state_statement: str = ""
    raw: str = ""
    attempts: int = 1  # model calls spent, repair retries included
    fallback: bool = False  # True when the action is the configured fallback, not the model's
    error: str | None = None  # parse problem, if any
    prompt_tokens: int = 0
    completion_tokens: int = 0
    latency_s: float = 0.0


# --------------------------------------------------------------------------- segmentation and traversability


class Segment:
    """One instance mask from a segmenter, carried as COCO RLE (``tea.core.masks``): a segmenter may give the pixels
    (encoded on first need), a cache entry or a worker gives the RLE (decoded only where pixels are needed:
    drawing, GT metrics). Area and the zone scores come from the runs."""

    __slots__ = ("_mask", "_rle", "_area", "score", "label")

    def __init__(self, mask: np.ndarray | None = None, score: float = 1.0, label: str | None = None, *,
                 rle: "masks.RLE | None" = None, area: int | None = None):
        if (mask is None) == (rle is None):
            raise ValueError("a Segment needs exactly one of a mask or an RLE")
        if mask is not None:
            mask = np.asarray(mask, dtype=bool)
            if mask.ndim != 2:
                raise ValueError(f"a mask must be 2-D, got shape {mask.shape}")
        self._mask, self._rle, self._area, self.score, self.label = mask, rle, area, float(score), label

    @property
    def rle(self) -> "masks.RLE":
        r = self._rle
        if r is None:  # two threads may both encode: the same runs, so the race is benign
            r = self._rle = masks.encode(self._mask)
        return r

    @property
    def mask(self) -> np.ndarray:
        """bool (h, w); decoded from the RLE on first use and kept."""
        m = self._mask
        if m is None:
            m = self._mask = masks.decode(self._rle)
        return m

    @property
    def decoded(self) -> bool:
        """Whether the pixels exist (given, or decoded)."""
        return self._mask is not None

    @property
    def area(self) -> int:
        """Pixels in the mask (``area``: the RLE's area, given by a reader that counted a list of them at once)."""
        a = self._area
        if a is None:
            a = self._area = masks.area(self._rle) if self._rle is not None else int(np.count_nonzero(self._mask))
        return a

    @property
    def shape(self) -> tuple[int, int]:
        return masks.size(self._rle) if self._rle is not None else self._mask.shape  # type: ignore[return-value]

    def __repr__(self) -> str:
        return f"Segment(shape={self.shape}, area={self.area}, score={self.score}, label={self.label!r})"


@dataclass
class TraversabilityMap:
    """Stage-two output: masks split into traversable (G+) and non-traversable (G-), 1-based numbers."""

    segments: list[Segment]
    positive: list[int]  # G+
    negative: list[int]  # G-
    thought: str = ""
    raw: str = ""
    image: Any = field(default=None, repr=False)  # the map O: a lazy Frame (drawn on first use) or a BGR array

    def union_rle(self, numbers: list[int], shape: tuple[int, int]) -> "masks.RLE":
        """The union of segments ``numbers`` (1-based) as RLE (a pixel in overlapping masks counts once)."""
        return masks.union([self.segments[n - 1].rle for n in numbers], shape)

    def union(self, numbers: list[int], shape: tuple[int, int]) -> np.ndarray:
        """The union of segments ``numbers`` as a bool (h, w) mask (merged as RLE, decoded once)."""
        return masks.decode(self.union_rle(numbers, shape))


@dataclass
class StepRecord:
    """Everything that happened at one tick; serialised into the run folder's step records."""

    tick: int
    action: str | None  # the final action (after rethinking)
    decision: Decision
    rethink: Decision | None = None
    alarm: bool | None = None  # None: TEA did not run (rotation, or TEA off)
    s_plus: float | None = None
    s_minus: float | None = None
    tea_thought: str = ""
    positive: list[int] | None = None  # G+ / G- / m' of this step's traversability map (TEA steps only)
    negative: list[int] | None = None
    n_segments: int | None = None
    states: list[str] = field(default_factory=list)  # subtask states after this step
    timings: dict[str, float] = field(default_factory=dict)
    tea_result: Any = field(default=None, repr=False)  # the TEAResult: in memory for one step only (evidence)

    @property
    def time(self) -> str:
        return format_time(self.tick)


# --------------------------------------------------------------------------- a scored episode

EVALUATE_KEYS: tuple[str, ...] = (
    "episode_id", "SR", "NE", "ISR", "stop_t", "type", "path_length", "label_stop_time",
)


@dataclass
class EpisodeResult:
    """One scored episode. ``to_json`` gives exactly the keys of the published ``evaluate.json``."""

    episode_id: str
    SR: int
    NE: float
    ISR: tuple[int, int]
    stop_t: float  # the stop; for no_stop the label stop time (as published)
    type: str
    path_length: float
    label_stop_time: float
    scene: str | None = None
    ground: str | None = None
    n_subtasks: int | None = None
    scan_tick: int | None = field(default=None, compare=False)

    def to_json(self) -> dict[str, Any]:
        return {
            "episode_id": self.episode_id,
            "SR": int(self.SR),
            "NE": float(self.NE),
            "ISR": [int(self.ISR[0]), int(self.ISR[1])],
            "stop_t": float(self.stop_t),
            "type": self.type,
            "path_length": float(self.path_length),
            "label_stop_time": float(self.label_stop_time),
        }

    @classmethod
    def from_json(
        cls, d: Mapping[str, Any], scene: str | None = None, ground: str | None = None,
        n_subtasks: int | None = None,
    ) -> "EpisodeResult":
        """Rebuild from an ``evaluate.json`` (the breakdown fields come from the dataset)."""
        missing = [k for k in EVALUATE_KEYS if k not in d]
        if missing:
            raise ValueError(f"evaluate record lacks {missing}")
        done, total = d["ISR"]
        eid = str(d["episode_id"])
        if scene is None:
            scene = eid.rsplit("_", 1)[0]
        return cls(
            episode_id=eid, SR=int(d["SR"]), NE=float(d["NE"]), ISR=(int(done), int(total)),
            stop_t=float(d["stop_t"]), type=str(d["type"]), path_length=float(d["path_length"] or 0.0),
            label_stop_time=float(d["label_stop_time"]), scene=scene, ground=ground,
            n_subtasks=n_subtasks if n_subtasks is not None else (int(total) if total else None),
        )
