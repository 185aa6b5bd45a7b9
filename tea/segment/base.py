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

from tea.types import Segment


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

_FORMAT = 1


def pack_segments(segs: list[Segment]) -> bytes:
    """Segments -> compact bytes (bit-packed masks in a compressed .npz). All masks must share one shape."""
    if segs:
        shape = segs[0].mask.shape
        for s in segs:
            if s.mask.shape != shape or s.mask.ndim != 2:
                raise ValueError(f"all masks must be 2-D with one shape; got {s.mask.shape} and {shape}")
        bits = np.packbits(np.stack([np.asarray(s.mask, dtype=bool) for s in segs]).reshape(len(segs), -1), axis=1)
    else:
        shape = (0, 0)
        bits = np.zeros((0, 0), dtype=np.uint8)
    meta = {
        "format": _FORMAT,
        "shape": list(shape),
        "scores": [float(s.score) for s in segs],
        "labels": [s.label for s in segs],
    }
    buf = io.BytesIO()
    np.savez_compressed(buf, bits=bits, meta=np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8))
    return buf.getvalue()


def unpack_segments(data: bytes) -> list[Segment]:
    """Inverse of ``pack_segments``; masks come back as writable bool arrays."""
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
    masks = np.unpackbits(bits, axis=1, count=h * w).reshape(n, h, w).view(bool)  # 0/1 bytes: a bool view, no copy
    return [Segment(mask=masks[i], score=meta["scores"][i], label=meta["labels"][i]) for i in range(n)]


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
