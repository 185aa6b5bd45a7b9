"""The segmenter protocol (stage one of TEA) and the mask (de)serialisation used by the per-frame cache.

A segmenter turns one BGR uint8 image (h, w, 3) into plain data: a list of ``Segment`` (bool (h, w) mask, score,
optional label). Segmenters are Hydra config leaves (``conf/segmenter/*.yaml``); ``config_key()`` is a stable string
of every setting that changes the output, so a disk cache keyed by (frame content, config key) never serves masks
made with other settings.
"""

from __future__ import annotations

import io
import json
import re
from typing import Any, Protocol, runtime_checkable

import numpy as np

from tea.types import LazySegment, PackedSegment, Segment


@runtime_checkable
class Segmenter(Protocol):
    name: str

    def segment(self, image: np.ndarray) -> list[Segment]:
        """BGR uint8 (h, w, 3) -> instance masks, each bool (h, w)."""
        ...

    def config_key(self) -> str:
        """A stable string of the settings that change the output (for caching)."""
        ...


class SegmenterBase:
    """Shared plumbing: input checking, the default batch loop and the config key format.

    Subclasses set ``name`` and ``version`` (bump ``version`` when the algorithm's output changes, so cached masks
    from the old code are not reused), implement ``_segment`` and ``_key_params``.
    """

    name: str = "base"
    version: int = 1

    def segment(self, image: np.ndarray) -> list[Segment]:
        return self._segment(check_image(image))

    def segment_batch(self, images: list[np.ndarray]) -> list[list[Segment]]:
        return [self.segment(im) for im in images]

    def config_key(self) -> str:
        return make_config_key(self.name, self.version, self._key_params())

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.config_key()})"

    # -- to implement
    def _segment(self, image: np.ndarray) -> list[Segment]:
        raise NotImplementedError

    def _key_params(self) -> dict[str, Any]:
        raise NotImplementedError


def make_config_key(name: str, version: int, params: dict[str, Any]) -> str:
    """``name/v<version>:<canonical JSON of params>`` (sorted keys, floats as repr), stable across runs."""
    return f"{name}/v{version}:" + json.dumps(params, sort_keys=True, separators=(",", ":"), default=str)


def check_image(image: np.ndarray) -> np.ndarray:
    if not isinstance(image, np.ndarray) or image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"expected a BGR image (h, w, 3), got {getattr(image, 'shape', type(image))}")
    if image.dtype != np.uint8:
        raise ValueError(f"expected a uint8 image, got {image.dtype}")
    if image.shape[0] == 0 or image.shape[1] == 0:
        raise ValueError(f"empty image {image.shape}")
    return image


def sort_segments(segs: list[Segment]) -> list[Segment]:
    """Area descending, then score descending (stable): numbering is reproducible and large regions come first."""
    return sorted(segs, key=lambda s: (-s.area, -s.score))


# --------------------------------------------------------------------------- cache serialisation

_FORMAT = 1  # a compressed .npz of all masks bit-packed (read, no longer written)
_FORMAT2 = 2
_MAGIC2 = b"TEASEG2\0"


def pack_segments(segs: list[Segment]) -> bytes:
    """Segments -> compact bytes. All masks must share one shape.

    Format 2: ``TEASEG2\\0``, a u32 length, a JSON header (shape, scores, labels, areas, the length and CRC-32 of
    each mask's stream), then one zlib stream per mask of its bit-packed rows *bottom-up*. So a reader gets areas
    without any mask, and stage three inflates only the prefix of each stream that holds the alarming zone's rows
    (the bottom of the frame): a TEA step no longer inflates every mask of its frame (~1.3 ms per frame here)."""
    import zlib

    if segs:
        shape = segs[0].mask.shape
        for s in segs:
            if s.mask.shape != shape or s.mask.ndim != 2:
                raise ValueError(f"all masks must be 2-D with one shape; got {s.mask.shape} and {shape}")
    else:
        shape = (0, 0)
    streams = [zlib.compress(np.packbits(np.asarray(s.mask, dtype=bool)[::-1].ravel()).tobytes(), 6) for s in segs]
    meta = {
        "format": _FORMAT2,
        "shape": list(shape),
        "scores": [float(s.score) for s in segs],
        "labels": [s.label for s in segs],
        "areas": [int(s.area) for s in segs],
        "sizes": [len(b) for b in streams],
        "crc32": [zlib.crc32(b) for b in streams],
    }
    head = json.dumps(meta, separators=(",", ":")).encode()
    return b"".join([_MAGIC2, len(head).to_bytes(4, "little"), head, *streams])


def stream_mask(stream: bytes, shape: tuple[int, int]) -> np.ndarray:
    """A format-2 mask stream -> its (h, w) mask as 0/1 uint8 (top-down rows, C-contiguous, writable)."""
    import zlib

    h, w = shape
    bits = np.frombuffer(zlib.decompress(stream), np.uint8)
    return np.ascontiguousarray(np.unpackbits(bits, count=h * w).reshape(h, w)[::-1])


class StoredSegment(LazySegment):
    """A segment of a format-2 cache entry: its compressed stream, inflated whole only when the mask is used;
    ``rows`` inflates just the stream's prefix down to the first row asked for (rows are stored bottom-up)."""

    def __init__(self, stream: bytes, shape: tuple[int, int], score: float = 1.0, label: str | None = None,
                 area: int | None = None):
        super().__init__(shape, score, label, area)
        self.stream = stream

    def _unpack(self) -> np.ndarray:
        return stream_mask(self.stream, self.shape).view(bool)

    def bottom_bits(self, y0: int) -> bytes:
        """The stream's first ``ceil((h - y0) * w / 8)`` bytes: rows h-1 down to y0, bit-packed in that order (what
        stage three ANDs with the zone packed the same way)."""
        import zlib

        h, w = self.shape
        return zlib.decompressobj().decompress(self.stream, ((h - y0) * w + 7) // 8)

    def _rows(self, y0: int, y1: int) -> np.ndarray:
        import zlib

        h, w = self.shape
        n = (h - y0) * w  # bits from the bottom row up to row y0
        raw = zlib.decompressobj().decompress(self.stream, (n + 7) // 8)
        up = np.unpackbits(np.frombuffer(raw, np.uint8), count=n).reshape(h - y0, w)[::-1]
        return np.ascontiguousarray(up[: y1 - y0]).view(bool)


def _unpack_v2(data: bytes) -> list[Segment]:
    import zlib

    n_head = int.from_bytes(data[8:12], "little")
    meta = json.loads(data[12 : 12 + n_head].decode())
    if meta.get("format") != _FORMAT2:
        raise ValueError(f"unknown segment pack format {meta.get('format')!r}")
    h, w = meta["shape"]
    sizes, crcs = meta["sizes"], meta["crc32"]
    n = len(meta["scores"])
    if not (len(sizes) == len(crcs) == len(meta["labels"]) == len(meta["areas"]) == n):
        raise ValueError("segment pack: header lists of different lengths")
    if 12 + n_head + sum(sizes) != len(data):
        raise ValueError(f"segment pack: {len(data)} bytes, the header describes {12 + n_head + sum(sizes)}")
    out: list[Segment] = []
    pos = 12 + n_head
    for i in range(n):
        stream = data[pos : pos + sizes[i]]
        pos += sizes[i]
        if zlib.crc32(stream) != crcs[i]:  # checked here: a mask inflated later must not fail mid-step
            raise ValueError(f"segment pack: mask {i} fails its CRC")
        out.append(StoredSegment(stream, (h, w), meta["scores"][i], meta["labels"][i], meta["areas"][i]))
    return out


def unpack_segments(data: bytes) -> list[Segment]:
    """Inverse of ``pack_segments``: segments whose masks are unpacked (as writable bool arrays) only when used.
    Format 2 gives ``StoredSegment``s; a format-1 entry (.npz) ``PackedSegment``s, areas counted from the bits
    when the entry has none."""
    if data[:8] == _MAGIC2:
        return _unpack_v2(data)
    try:
        meta, bits = _read_pack_fast(data)
    except Exception:  # anything unexpected: numpy's own reader (which raises a clear error on a broken entry)
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            meta = json.loads(z["meta"].tobytes().decode())
            bits = z["bits"]
    if meta.get("format") != _FORMAT:
        raise ValueError(f"unknown segment pack format {meta.get('format')!r}")
    h, w = meta["shape"]
    n = len(meta["scores"])
    if n == 0:
        return []
    if bits.shape != (n, (h * w + 7) // 8):
        raise ValueError(f"segment pack: bits {bits.shape} do not fit {n} masks of {h}x{w}")
    areas = meta.get("areas")
    if not isinstance(areas, list) or len(areas) != n:
        areas = [None] * n
    return [PackedSegment(bits[i], (h, w), meta["scores"][i], meta["labels"][i], areas[i]) for i in range(n)]


_NPY_SHAPE = re.compile(rb"'descr':\s*'\|u1',\s*'fortran_order':\s*False,\s*'shape':\s*\(([0-9, ]*)\)")


def _read_pack_fast(data: bytes) -> tuple[dict, np.ndarray]:
    """Our own two-member npz (uint8 arrays only) read without np.load's per-member header evaluation: ~4x
    faster, which matters because a TEA step reads one entry. Anything else raises, and np.load takes over."""
    import zipfile

    out = {}
    with zipfile.ZipFile(io.BytesIO(data)) as zf:
        for name in ("bits.npy", "meta.npy"):
            raw = zf.read(name)
            if raw[:6] != b"\x93NUMPY":
                raise ValueError("not an npy member")
            hlen = int.from_bytes(raw[8:10], "little") if raw[6] == 1 else int.from_bytes(raw[8:12], "little")
            start = 10 + hlen if raw[6] == 1 else 12 + hlen
            m = _NPY_SHAPE.search(raw[:start])
            if m is None:
                raise ValueError("unexpected npy header")
            shape = tuple(int(x) for x in m.group(1).replace(b" ", b"").split(b",") if x)
            out[name] = np.frombuffer(raw, np.uint8, offset=start).reshape(shape)
    return json.loads(out["meta.npy"].tobytes().decode()), out["bits.npy"]
