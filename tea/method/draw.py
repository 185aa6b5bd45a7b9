"""The images of TEA (paper section "TEA Module"): the overlays O_i (a kept mask tinted in c_u on I, numbered) and the
traversability map O (G+ tinted c+, G- tinted c-), plus the alarming zone's outline for evidence images.

A tint is one affine colour transform, dst = round((1 - alpha) * px + alpha * colour), by ``cv2.transform`` (one
rounding, no solid-colour image to fill), or, with ``truncate`` (the authors' released code), the same sum cut to
its integer part. The paper gives the colours only; the released code's choices (a 2-px border in the tint's colour,
the map drawn mask by mask with each mask's outline, truncation) are ``DrawStyle`` fields (docs/fidelity.md). The
``*_job`` functions are the same work as pure functions of (frame bytes or pixels, masks as COCO RLE, settings), so
they run in worker processes (``tea.core.workers``) and give the bytes the main process would make.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from tea.core import masks
from tea.core.geometry import zone_polygon
from tea.core.types import Frame, Segment, data_url_ascii, encode_array

BGR = tuple[int, int, int]
LABELS = ("number", "segment")
MAP_STYLES = ("sequential", "union")
TINTS = ("truncate", "round")


@dataclass(frozen=True)
class DrawStyle:
    """How overlays and the map are drawn where the paper is silent. The defaults are tea's earlier drawing (what
    the drawing functions do when given no style); TEAConfig's defaults choose the released code's."""

    border_px: int = 0  # outline of each mask in its tint colour (0: none)
    label: str = "number"  # number: the digit in a white box | segment: "segment #n" on a half-transparent black box
    tint: str = "round"  # round | truncate
    map_style: str = "union"  # union: G+ \ G- in c+, G- in c- | sequential: mask by mask, G+ then G-, outlined

    def key(self) -> list:
        return [self.border_px, self.label, self.tint, self.map_style]


TEA_STYLE = DrawStyle()


def tint_all(image: np.ndarray, color: BGR, alpha: float = 0.5, truncate: bool = False) -> np.ndarray:
    """The whole frame blended with ``color``: round((1 - alpha) * px + alpha * color) per channel (``truncate``:
    the integer part of alpha * color + (1 - alpha) * px, in that order, as the released code computes it)."""
    import cv2

    if truncate:
        return (alpha * np.asarray(color, np.float64) + (1 - alpha) * np.asarray(image, np.float64)).astype(np.uint8)
    m = np.hstack([np.eye(3) * (1.0 - alpha), np.asarray(color, np.float64).reshape(3, 1) * alpha])  # [(1-a) E | a c]
    return cv2.transform(np.ascontiguousarray(image), m)


def tint(image: np.ndarray, mask: np.ndarray, color: BGR, alpha: float = 0.5) -> np.ndarray:
    """A copy of ``image`` with the masked pixels blended as ``tint_all`` blends them (on the mask's bounding box)."""
    import cv2

    out = np.array(image, copy=True)
    m8 = np.ascontiguousarray(mask, dtype=bool).view(np.uint8)
    x, y, w, h = cv2.boundingRect(m8)
    if w == 0 or h == 0:
        return out
    roi = out[y : y + h, x : x + w]
    cv2.copyTo(tint_all(roi, color, alpha), m8[y : y + h, x : x + w], roi)  # writes into the ROI view of ``out``
    return out


def paste(image: np.ndarray, blended: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """A copy of ``image`` with ``blended``'s pixels where ``mask`` (bool, or 0/1 uint8) is set."""
    import cv2

    out = np.array(image, copy=True)
    m8 = mask.view(np.uint8) if mask.dtype == bool else mask
    cv2.copyTo(blended, np.ascontiguousarray(m8), out)
    return out


def draw_number(image: np.ndarray, n: int) -> np.ndarray:
    """The segment number in a white box in the top-left corner (in place, returns the image)."""
    import cv2

    label = str(n)
    scale, thick = 0.9, 2
    (tw, th), base = cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, scale, thick)
    x0, y0 = 4, 4
    cv2.rectangle(image, (x0, y0), (x0 + max(tw + 16, 44), y0 + th + base + 12), (255, 255, 255), -1)
    cv2.putText(image, label, (x0 + 8, y0 + th + 6), cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), thick, cv2.LINE_AA)
    return image


def draw_segment_label(image: np.ndarray, n: int) -> np.ndarray:
    """``segment #n`` in white on a half-transparent black box, 10 px from the top-left corner (the label the
    released code draws; in place, returns the image)."""
    import cv2

    label, scale, thick, margin, pad = f"segment #{n}", 1.0, 2, 10, 10
    (tw, th), base = cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, scale, thick)
    box = image.copy()
    cv2.rectangle(box, (margin, margin), (margin + tw + 2 * pad, margin + th + base + 2 * pad), (0, 0, 0), -1)
    cv2.addWeighted(box, 0.5, image, 0.5, 0, dst=image)  # outside the box the two are equal: unchanged
    cv2.putText(image, label, (margin + pad, margin + th + pad), cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255),
                thick, cv2.LINE_AA)
    return image


def draw_border(image: np.ndarray, mask: np.ndarray, color: BGR, thickness: int) -> np.ndarray:
    """The mask's outer outlines (polygons within 1 px of the contour) in ``color`` (in place, returns the image)."""
    import cv2

    if thickness <= 0:
        return image
    contours, _ = cv2.findContours(np.ascontiguousarray(mask, dtype=np.uint8), cv2.RETR_EXTERNAL,
                                   cv2.CHAIN_APPROX_NONE)
    contours = [cv2.approxPolyDP(c, 1.0, True) for c in contours]
    cv2.drawContours(image, contours, -1, tuple(int(x) for x in color), thickness=int(thickness))
    return image


def draw_overlay(image: np.ndarray, blended: np.ndarray, mask: np.ndarray, n: int, color: BGR | None = None,
                 style: DrawStyle = TEA_STYLE) -> np.ndarray:
    """O_n: the mask's pixels from ``blended`` (``tint_all`` of the frame in c_u) on I, outlined in ``color`` (c_u)
    when the style has a border, numbered n."""
    out = paste(image, blended, mask)
    if style.border_px and color is not None:
        draw_border(out, mask, color, style.border_px)
    return draw_segment_label(out, n) if style.label == "segment" else draw_number(out, n)


def traversability_image(image: np.ndarray, segments: list[Segment], positive: list[int], negative: list[int],
                         c_plus: BGR, c_minus: BGR, alpha: float = 0.5, style: DrawStyle = TEA_STYLE) -> np.ndarray:
    """The map O: G+ masks tinted c+, G- masks tinted c- (G- drawn last: where masks overlap, caution shows).
    ``sequential`` (the released code): each mask in turn, G+ then G- in number order, blended onto the image as
    drawn so far (a pixel in two masks of a list is tinted twice) and outlined in its colour."""
    if style.map_style == "sequential":
        out = np.array(image, copy=True)
        for numbers, colour in ((positive, c_plus), (negative, c_minus)):
            col = np.asarray(colour, np.float64)
            for n in numbers:
                m = segments[n - 1].mask
                mixed = alpha * col + (1 - alpha) * out[m]
                out[m] = (mixed if style.tint == "truncate" else np.rint(mixed)).astype(np.uint8)
                draw_border(out, m, colour, style.border_px)
        return out
    shape = image.shape[:2]
    pos = masks.decode(masks.union([segments[n - 1].rle for n in positive], shape))
    neg = masks.decode(masks.union([segments[n - 1].rle for n in negative], shape))
    if style.tint == "truncate":
        out = paste(image, tint_all(image, c_plus, alpha, True), pos & ~neg)
        return paste(out, tint_all(image, c_minus, alpha, True), neg)
    return tint(tint(image, pos & ~neg, c_plus, alpha), neg, c_minus, alpha)


def draw_zone(image: "np.ndarray | Frame", t_z: float, b_z: float, h_z: float, color: BGR = (0, 200, 255)) -> np.ndarray:
    import cv2

    image = image.array if isinstance(image, Frame) else image
    h, w = image.shape[:2]
    poly = np.round(zone_polygon(h, w, t_z, b_z, h_z)).astype(np.int32)
    poly[:, 1] = np.minimum(poly[:, 1], h - 1)
    out = np.array(image, copy=True)
    cv2.polylines(out, [poly.reshape(-1, 1, 2)], True, color, 2, cv2.LINE_AA)
    return out


# ----------------------------------------------------------------------------- jobs for worker processes


def job_image(frame: Frame) -> Any:
    """What a job gets for a frame: the file's bytes when there are some (small; the job decodes them), else pixels."""
    return frame.source if frame.source is not None and frame.source_format is not None else np.asarray(frame.array)


def _pixels(image: Any) -> np.ndarray:
    if isinstance(image, (bytes, bytearray)):
        import cv2

        img = cv2.imdecode(np.frombuffer(image, np.uint8), cv2.IMREAD_COLOR)
        if img is None:
            raise OSError("worker job: the frame bytes do not decode")
        return img
    return image


def overlay_job(image: Any, rles: list, c_u: BGR, alpha: float, fmt: str, quality: int,
                as_data_url: bool = False, style: DrawStyle = TEA_STYLE) -> tuple[list[bytes], float]:
    """(frame bytes or pixels, the kept masks' RLEs) -> (O_1..O_m' encoded, or their data URLs' ASCII bytes with
    ``as_data_url``; CPU seconds)."""
    t0 = time.process_time()
    img = _pixels(image)
    blended = tint_all(img, tuple(c_u), alpha, style.tint == "truncate")
    out = []
    for i, rle in enumerate(rles, start=1):
        data = encode_array(draw_overlay(img, blended, masks.decode(rle), i, tuple(c_u), style), fmt, quality)
        out.append(data_url_ascii(data, fmt) if as_data_url else data)
    return out, time.process_time() - t0


def map_job(image: Any, rles: list, positive: list[int], negative: list[int], c_plus: BGR, c_minus: BGR, alpha: float,
            zone: tuple[float, float, float] | None, fmt: str, quality: int,
            style: DrawStyle = TEA_STYLE) -> tuple[bytes, float]:
    """The map O of a frame (the zone drawn when ``zone`` is (t_z, b_z, h_z)) -> (its data URL's ASCII bytes, CPU s)."""
    t0 = time.process_time()
    img = _pixels(image)
    out = traversability_image(img, [Segment(rle=r) for r in rles], positive, negative, tuple(c_plus),
                               tuple(c_minus), alpha, style)
    if zone is not None:
        out = draw_zone(out, *zone)
    return data_url_ascii(encode_array(out, fmt, quality), fmt), time.process_time() - t0


def segment_job(segmenter: Any, image: Any) -> tuple[list[tuple], float]:
    """(picklable segmenter, frame bytes or pixels) -> ([(RLE, score, label)] of its segments, CPU seconds)."""
    t0 = time.process_time()
    segs = segmenter.segment(_pixels(image))
    return [(s.rle, s.score, s.label) for s in segs], time.process_time() - t0
