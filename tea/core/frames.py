"""Frame files as bytes: whole-file checks and the size limit, read from the header, before anything is decoded;
strict decoding. Shared by the reader (``tea.data.a2a``), ``tea.core.types.Frame`` and the validator.

The size limit (``dataset.max_frame_pixels``, default ``DEFAULT_MAX_FRAME_PIXELS``) keeps a huge image from being
decoded at all: a 10,000 x 10,000 JPEG costs minutes and gigabytes to decode, and A2A frames are 640 x 360. It is
process-wide (``set_max_frame_pixels``, called by the runner at start-up with the configured value), because a
frame is read deep inside an episode, far from the config.

Decoding has a work bound too: a progressive JPEG is decoded scan by scan, each scan a pass over the whole image,
so one scan repeated thousands of times (a "scan bomb", a few hundred kB) costs seconds to minutes. A camera writes
one scan (baseline) and encoders at most about 10 (libjpeg's progressive script) to 20 (mozjpeg): a file with more
than ``MAX_JPEG_SCANS`` start-of-scan markers, or whose scans times pixels exceed ``MAX_SCAN_PIXEL_FACTOR`` times
the pixel limit, is refused before decoding. Counting ``FF DA`` in the bytes is exact: inside entropy-coded data a
0xFF byte is always followed by 0x00 (stuffing) or a restart marker.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from tea.core.errors import EpisodeError

DEFAULT_MAX_FRAME_PIXELS = 16_000_000  # 16 MP: 70x an A2A frame, far below what hurts
LIMIT_KEY = "dataset.max_frame_pixels"
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
MAX_JPEG_SCANS = 32  # start-of-scan markers in one frame; libjpeg's progressive script writes 10, mozjpeg up to ~20
MAX_SCAN_PIXEL_FACTOR = 12  # scans x pixels <= 12 x the pixel limit: a 16 MP progressive photo (10 scans) passes

_max_pixels = DEFAULT_MAX_FRAME_PIXELS
# Start-of-frame markers (baseline, progressive, lossless, arithmetic...); 0xC4 (DHT), 0xC8 (JPG), 0xCC (DAC) are not.
_SOF = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}
_STANDALONE = frozenset(range(0xD0, 0xD8)) | {0x01}  # RSTn, TEM: no length field


def set_max_frame_pixels(pixels: int | None) -> None:
    """The largest width x height a frame may have (None: the default). Raises ValueError for a value < 1."""
    global _max_pixels
    if pixels is None:
        pixels = DEFAULT_MAX_FRAME_PIXELS
    if isinstance(pixels, bool) or int(pixels) != pixels or int(pixels) < 1:
        raise ValueError(f"{LIMIT_KEY} must be a positive integer, got {pixels!r}")
    _max_pixels = int(pixels)


def max_frame_pixels() -> int:
    return _max_pixels


def jpeg_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) from a JPEG's start-of-frame header, without decoding; None when there is none before the
    image data (or the header is cut short)."""
    i, n = 2, len(data)
    while i + 4 <= n:
        if data[i] != 0xFF:
            return None  # not at a marker: a damaged header
        marker = data[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker in _STANDALONE:
            i += 2
            continue
        if marker in (0xD9, 0xDA):  # end of image, start of scan: no frame header came first
            return None
        (length,) = struct.unpack_from(">H", data, i + 2)
        if marker in _SOF:
            if i + 9 > n:
                return None
            h, w = struct.unpack_from(">HH", data, i + 5)
            return (w, h) if w and h else None  # height 0: defined later by a DNL marker, not supported
        i += 2 + length
    return None


def png_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) from a PNG's IHDR chunk, or None."""
    if len(data) < 24 or data[:8] != PNG_SIGNATURE or data[12:16] != b"IHDR":
        return None
    return struct.unpack_from(">II", data, 16)


def header_size(path: Path | str, max_bytes: int = 1 << 18) -> tuple[int, int] | None:
    """(width, height) of a JPEG or PNG file from its header (the first ``max_bytes``), or None when unreadable."""
    try:
        with open(path, "rb") as f:  # a FIFO never gets here: the listing takes regular files only
            data = f.read(max_bytes)
    except OSError:
        return None
    return png_size(data) if data[:8] == PNG_SIGNATURE else jpeg_size(data) if data[:2] == b"\xff\xd8" else None


def size_problem(size: tuple[int, int], max_pixels: int | None = None) -> str | None:
    """Why a frame of this size is refused (over the limit), or None."""
    limit = _max_pixels if max_pixels is None else int(max_pixels)
    w, h = size
    if w * h <= limit:
        return None
    return (f"frame {w}x{h} ({w * h / 1e6:.1f} MP) is larger than the limit of {limit / 1e6:g} MP "
            f"({LIMIT_KEY}={limit}); not decoded")


def jpeg_problem(data: bytes, max_pixels: int | None = None) -> str | None:
    """Why these bytes are not a whole JPEG of an allowed size, or None. libjpeg "decodes" a truncated file into a
    grey-padded image (with only a warning on stderr), so the end-of-image marker is checked before decoding; the
    size comes from the frame header, so an oversized frame is never decoded."""
    if not data:
        return "empty file"
    if data[:2] != b"\xff\xd8":
        return "not JPEG data (no start-of-image marker)"
    if b"\xff\xd9" not in data[-64:]:
        return "truncated JPEG (no end-of-image marker)"
    size = jpeg_size(data)
    if size is None:
        return "damaged JPEG (no frame header before the image data)"
    return size_problem(size, max_pixels) or scan_problem(data, size, max_pixels)


def scan_problem(data: bytes, size: tuple[int, int], max_pixels: int | None = None) -> str | None:
    """Why decoding these JPEG bytes would cost more work than a real frame does (too many scans), or None."""
    scans = data.count(b"\xff\xda")
    limit = _max_pixels if max_pixels is None else int(max_pixels)
    if scans > MAX_JPEG_SCANS:
        return (f"JPEG with {scans} scans, more than the {MAX_JPEG_SCANS} any camera or encoder writes "
                "(a scan bomb?); not decoded")
    if scans * size[0] * size[1] > MAX_SCAN_PIXEL_FACTOR * limit:
        return (f"JPEG of {size[0]}x{size[1]} with {scans} scans: more decoding work than "
                f"{MAX_SCAN_PIXEL_FACTOR} x {LIMIT_KEY}={limit} pixels; not decoded")
    return None


def frame_problem(data: bytes, max_pixels: int | None = None) -> str | None:
    """``jpeg_problem`` for a JPEG; for a PNG only the size (cv2 refuses a torn PNG itself)."""
    if data[:8] == PNG_SIGNATURE:
        size = png_size(data)
        return "damaged PNG (no IHDR header)" if size is None else size_problem(size, max_pixels)
    return jpeg_problem(data, max_pixels)


def decode_frame(path: Path | str):
    """A frame as a BGR uint8 array, decoded strictly: an unreadable, empty, truncated, oversized or undecodable
    file raises ``EpisodeError`` naming it (a data error for that episode, never a silently padded image)."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise EpisodeError(path, f"unreadable frame: {e.strerror or e}") from None
    return decode_frame_bytes(data, path)


def decode_frame_bytes(data: bytes, path: Path | str | None = None):
    """``decode_frame`` for bytes already read (``tea.core.types.Frame`` reads each file once)."""
    import cv2

    path = Path(path) if path is not None else Path("<image bytes>")
    problem = frame_problem(data)
    if problem:
        raise EpisodeError(path, problem)
    img = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_COLOR)
    if img is None:
        raise EpisodeError(path, "unreadable JPEG (cv2 could not decode it)")
    return img
