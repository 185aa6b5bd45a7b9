"""Pure image-plane geometry of the TEA module: the trapezoidal alarming zone and mask statistics."""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from tea.core import masks

# The paper's alarming zone Z: top width t_z, bottom width b_z (shares of the frame's width), height h_z (of its
# height). Every default of the zone (the TEA config, the zone segmenter, the heuristic stand-in) refers to these.
T_Z, B_Z, H_Z = 0.32, 0.4, 0.1

def zone_polygon(h: int, w: int, t_z: float = T_Z, b_z: float = B_Z, h_z: float = H_Z) -> np.ndarray:
    """Corners (x, y) of the alarming zone Z = (t_z, b_z, h_z) in pixel-edge coordinates.

    The paper gives only the three ratios; we centre the trapezoid horizontally and rest it on the bottom edge
    (the ground just in front of the robot). Order: bottom-left, bottom-right, top-right, top-left.
    """
    cx = w / 2.0
    y_bot = float(h)
    y_top = h - h_z * h
    return np.array(
        [
            [cx - b_z * w / 2.0, y_bot],
            [cx + b_z * w / 2.0, y_bot],
            [cx + t_z * w / 2.0, y_top],
            [cx - t_z * w / 2.0, y_top],
        ],
        dtype=np.float64,
    )


ZONE_RASTERS = ("released", "exact")


@lru_cache(maxsize=64)
def _zone(h: int, w: int, t_z: float, b_z: float, h_z: float, raster: str) -> np.ndarray:
    m = np.zeros((h, w), dtype=bool)
    if raster == "released":
        rows = int(h * h_z)  # the zone's height in whole rows (truncated)
        for i in range(rows):  # row i counted from the bottom; width interpolated from b_z*w (bottom) to t_z*w (top)
            r = i / max(rows - 1, 1)
            half = (b_z * w * (1 - r) + t_z * w * r) / 2.0
            left, right = max(int(w / 2.0 - half), 0), min(int(w / 2.0 + half), w)
            m[h - 1 - i, left:right] = True
    elif raster == "exact":
        y_top = zone_polygon(h, w, t_z, b_z, h_z)[3, 1]
        ys = np.arange(h, dtype=np.float64)[:, None] + 0.5  # pixel centres
        xs = np.arange(w, dtype=np.float64)[None, :] + 0.5
        # half-width grows linearly from t_z*w/2 at the top edge to b_z*w/2 at the bottom edge
        frac = np.clip((ys - y_top) / max(h - y_top, 1e-9), 0.0, 1.0)
        half = (t_z * w + (b_z - t_z) * w * frac) / 2.0
        m = (ys >= y_top) & (np.abs(xs - w / 2.0) <= half)
    else:
        raise ValueError(f"zone raster must be 'exact' or 'released', got {raster!r}")
    m.setflags(write=False)
    return m


def zone_mask(h: int, w: int, t_z: float = T_Z, b_z: float = B_Z, h_z: float = H_Z) -> np.ndarray:
    """Boolean (h, w) mask of the alarming zone; a pixel is inside when its centre is. Read-only, cached."""
    return _zone(int(h), int(w), float(t_z), float(b_z), float(h_z), "exact")


def zone_mask_rows(h: int, w: int, t_z: float = T_Z, b_z: float = B_Z, h_z: float = H_Z) -> np.ndarray:
    """The alarming zone as the authors' released code rasterises it: int(h_z * h) rows up from the bottom edge, row
    i spanning int(centre - width_i / 2) .. int(centre + width_i / 2) (end excluded), width_i linear from b_z*w on
    the bottom row to t_z*w on the top row. Read-only, cached."""
    return _zone(int(h), int(w), float(t_z), float(b_z), float(h_z), "released")


@lru_cache(maxsize=64)
def zone_rle(h: int, w: int, t_z: float = T_Z, b_z: float = B_Z, h_z: float = H_Z,
             raster: str = "exact") -> "masks.RLE":
    """``zone_mask`` (``raster="exact"``) or ``zone_mask_rows`` (``"released"``) as COCO RLE (stage three intersects
    it with the unions of G+ / G-). Cached: do not change it."""
    return masks.encode(_zone(int(h), int(w), float(t_z), float(b_z), float(h_z), raster))


def keep_by_area(areas: list[int], h: int, w: int, tau_a: float = 0.02, strict: bool = False) -> list[int]:
    """Indices of masks kept by stage one: area >= tau_a * h * w (the paper drops areas *less than* it); with
    ``strict``, area > tau_a * h * w (the released code)."""
    thr = tau_a * h * w
    return [i for i, a in enumerate(areas) if (a > thr if strict else a >= thr)]


def zone_fraction(mask: np.ndarray, zone: np.ndarray) -> float:
    """|mask ∩ Z| / |Z|."""
    z = int(np.count_nonzero(zone))
    if z == 0:
        return 0.0
    return float(np.count_nonzero(mask & zone)) / z
