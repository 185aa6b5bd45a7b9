"""Pixel helpers of the ``heuristic`` backend: palette colour finding, overlay decoding, coarse region classes.

Everything works on a shrunken copy of the image (``shrink``), because the rules need blobs and region statistics,
not detail; that keeps a decision under a few milliseconds on one CPU core. cv2 is imported inside functions so
``import tea`` stays fast.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tea.data.synth.vocab import LANDMARK_COLOURS

# Coarse pixel classes of ``categorise`` (values of the uint8 map).
OTHER, SKY, WATER, GREEN, BROWN, GREY, LANDMARK, DARK = range(8)
N_CATEGORIES = 8


def load_palette() -> dict[str, tuple[int, int, int]]:
    """The landmark palette (name -> BGR), shared with the synthetic generator."""
    return {str(k).lower(): tuple(int(c) for c in v) for k, v in LANDMARK_COLOURS.items()}


def shrink(img: np.ndarray, width: int) -> np.ndarray:
    """Area-averaged copy at most ``width`` wide (a view of the input when it is already small enough)."""
    import cv2

    h, w = img.shape[:2]
    if w <= width:
        return img
    nh = max(1, int(round(h * width / w)))
    return cv2.resize(img, (width, nh), interpolation=cv2.INTER_AREA)


def to_lab(img: np.ndarray) -> np.ndarray:
    """BGR uint8 -> CIE Lab float32 (L 0..100, a/b about -128..127)."""
    import cv2

    return cv2.cvtColor(img.astype(np.float32) * (1.0 / 255.0), cv2.COLOR_BGR2Lab)


class Palette:
    """Nearest-palette-colour labelling in Lab, with a lightness weight so shading does not break a match."""

    def __init__(self, colours: dict[str, tuple[int, int, int]], max_dist: float = 40.0, l_weight: float = 0.5):
        self.names = list(colours)
        self.bgr = np.array([colours[n] for n in self.names], dtype=np.uint8).reshape(-1, 1, 3)
        self.lab = to_lab(self.bgr).reshape(-1, 3)
        chroma = np.hypot(self.lab[:, 1], self.lab[:, 2])
        self.achromatic = chroma < 12.0  # white (or grey) landmarks need their own test: see ``label``
        self.max_dist = float(max_dist)
        self.l_weight = float(l_weight)

    def index(self, name: str) -> int | None:
        return self.names.index(name) if name in self.names else None

    def label_lab(self, lab: np.ndarray) -> np.ndarray:
        """Per Lab pixel: index of the matching palette colour, or -1 (int16, same shape minus the channel)."""
        L, a, b = lab[..., 0], lab[..., 1], lab[..., 2]
        chroma = np.hypot(a, b)
        best = np.full(L.shape, np.inf, dtype=np.float32)
        idx = np.full(L.shape, -1, dtype=np.int16)
        for k, (pl, pa, pb) in enumerate(self.lab):
            if self.achromatic[k]:
                # white/grey only by lightness with little colour: dull road grey must not match
                d = np.abs(L - pl) * 1.0 + chroma * 1.5
                ok = (d < 18.0) & (L > 80.0)
            else:
                d = np.sqrt((self.l_weight * (L - pl)) ** 2 + (a - pa) ** 2 + (b - pb) ** 2)
                ok = (d < self.max_dist) & (chroma > 20.0)
            better = ok & (d < best)
            best = np.where(better, d, best)
            idx = np.where(better, np.int16(k), idx)
        return idx

    def label(self, img: np.ndarray) -> np.ndarray:
        """Per BGR pixel: index of the matching palette colour, or -1. A 64^3 lookup table, built once, makes
        this a single gather (the 2-level quantisation is far below the match tolerance)."""
        if self._lut is None:
            key = (self.bgr.tobytes(), tuple(self.names), self.max_dist, self.l_weight)
            if key not in _LUT_CACHE:  # ~0.3 s to build; shared by every instance with the same palette
                _LUT_CACHE[key] = self.label_lab(to_lab(_lut_grid())).reshape(-1).astype(np.int8)
            self._lut = _LUT_CACHE[key]
        return self._lut[lut_index(img)]

    _lut: np.ndarray | None = None


_LUT_CACHE: dict[tuple, np.ndarray] = {}


def _lut_grid() -> np.ndarray:
    """Every 64^3 bin centre as a (4096, 64, 3) BGR image, in ``lut_index`` order."""
    q = np.arange(64, dtype=np.uint8) * 4 + 2
    b, g, r = np.meshgrid(q, q, q, indexing="ij")
    return np.stack([b, g, r], axis=-1).reshape(64 * 64, 64, 3)


def lut_index(img: np.ndarray) -> np.ndarray:
    """BGR uint8 image -> flat index into a 64^3 colour table (b major, r minor)."""
    q = (img >> 2).astype(np.int32)
    return (q[..., 0] << 12) | (q[..., 1] << 6) | q[..., 2]


@dataclass
class Blob:
    """The largest connected blob of a colour: its area share, centroid x (fraction of the width) and lowest row
    (fraction of the height, top = 0 .. bottom = 1)."""

    area: float
    cx: float
    bottom: float

    @property
    def offset(self) -> float:
        """Signed horizontal offset from the image centre: -0.5 (left edge) .. +0.5 (right edge)."""
        return self.cx - 0.5


def largest_blob(mask: np.ndarray, min_area: float, skip_top_touching: bool = False) -> Blob | None:
    """Largest 8-connected component of ``mask`` with area >= ``min_area`` (fraction), else None."""
    import cv2

    h, w = mask.shape
    if not mask.any():
        return None
    n, _, stats, cents = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    best = None
    best_area = min_area * h * w
    for i in range(1, n):
        _, y, _, bh, area = stats[i]
        if skip_top_touching and y == 0:
            continue  # a white "landmark" glued to the top edge is sky
        if area >= best_area:
            best_area = area
            best = Blob(area=float(area) / (h * w), cx=float(cents[i][0] + 0.5) / w, bottom=float(y + bh) / h)
    return best


def hsv_of(img: np.ndarray) -> np.ndarray:
    import cv2

    return cv2.cvtColor(img, cv2.COLOR_BGR2HSV)  # OpenCV: H 0..179, S/V 0..255


def sky_like(hsv: np.ndarray) -> np.ndarray:
    """Bright blue-ish or bright nearly colourless pixels (clear or overcast sky)."""
    H, S, V = hsv[..., 0], hsv[..., 1], hsv[..., 2]
    blue = (H >= 85) & (H <= 130) & (S >= 15) & (S <= 200) & (V >= 150)
    pale = (S < 35) & (V >= 190)
    return blue | pale


def estimate_horizon(hsv: np.ndarray, default: float = 0.4) -> float:
    """Row fraction of the horizon. The camera prior ``default`` first (a level camera on a robot: the synthetic
    one, 0.38 m high and pitched down 8 degrees, puts it at 0.395); a sky that reaches lower than that moves it
    down to the sky's lowest mostly-sky row. Distant trees, hills and roofs cut the sky above the real horizon,
    so the sky alone would put it too high."""
    h = hsv.shape[0]
    upper = int(0.7 * h)
    frac = sky_like(hsv[:upper]).mean(axis=1)
    y = int(default * h)
    while y < upper and frac[y] > 0.5:
        y += 1
    return float(y / h) if y > int(default * h) else float(default)


def categorise(img: np.ndarray, palette: Palette) -> tuple[np.ndarray, float]:
    """Per-pixel coarse class (see the constants above) and the horizon row fraction used."""
    hsv = hsv_of(img)
    h = img.shape[0]
    horizon = estimate_horizon(hsv)
    H, S, V = np.moveaxis(hsv.astype(np.int16), -1, 0)
    above = (np.arange(h) < horizon * h)[:, None]
    cat = np.full(img.shape[:2], OTHER, dtype=np.uint8)
    cat[(S < 45) & (V >= 45) & (V <= 215)] = GREY
    cat[(H >= 5) & (H <= 30) & (S >= 45) & (V >= 40) & (V <= 215)] = BROWN
    cat[(H > 30) & (H <= 90) & (S >= 40) & (V >= 30)] = GREEN
    blue = (H > 90) & (H <= 135) & (S >= 45) & (V >= 40)
    cat[blue & ~above] = WATER
    cat[V < 30] = DARK
    sky = sky_like(hsv) & above
    cat[sky] = SKY
    lab_idx = palette.label(img)
    lm = lab_idx >= 0
    # a pale landmark colour above the horizon is far more likely sky than a white object
    ach = palette.achromatic[np.clip(lab_idx, 0, None)]
    lm &= ~(ach & above)
    cat[lm] = LANDMARK
    return cat, float(horizon)


def _tinted(base: np.ndarray, overlay: np.ndarray, thr: int) -> tuple[np.ndarray, np.ndarray]:
    """(``overlay`` at ``base``'s size, mask of the pixels whose summed |O - I| exceeds ``thr``)."""
    import cv2

    if overlay.shape != base.shape:
        overlay = cv2.resize(overlay, (base.shape[1], base.shape[0]), interpolation=cv2.INTER_AREA)
    diff = cv2.absdiff(base, overlay)
    return overlay, (diff[..., 0].astype(np.int16) + diff[..., 1] + diff[..., 2]) > thr


def recover_mask(base: np.ndarray, overlay: np.ndarray, box: tuple[int, int], thr: int = 12) -> np.ndarray:
    """Where ``overlay`` differs from ``base``: the tinted segment. The number label box (top-left, ``box`` =
    (width, height) in pixels of these images) is ignored because it differs everywhere it is drawn."""
    _, m = _tinted(base, overlay, thr)
    bw, bh = box
    m[:bh, :bw] = False
    return m


def shrink_mask(mask: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Boolean mask resized to ``shape`` (h, w) by area coverage >= 1/2."""
    import cv2

    if mask.shape == tuple(shape):
        return mask
    cov = cv2.resize(mask.astype(np.uint8) * 255, (shape[1], shape[0]), interpolation=cv2.INTER_AREA)
    return cov >= 128


def read_map(base: np.ndarray, overlay: np.ndarray, c_plus: tuple[int, int, int], c_minus: tuple[int, int, int],
             thr: int = 12) -> tuple[np.ndarray, np.ndarray]:
    """Split a traversability map into (traversable, non-traversable) masks.

    A tinted pixel is O = (1-a) I + a c. For each candidate tint c the change O - I must lie along c - I; the
    tint whose direction leaves the smaller residual wins. This needs no knowledge of alpha. Only changed pixels
    are examined, channel by channel (numpy reductions over a last axis of 3 are slow).
    """
    overlay, tinted = _tinted(base, overlay, thr)
    plus = np.zeros(tinted.shape, bool)
    if not tinted.any():
        return plus, plus.copy()
    I = np.ascontiguousarray(base[tinted].T, dtype=np.float32)  # (3, n): contiguous rows are fast
    d = overlay[tinted].T.astype(np.float32) - I
    res = []
    for c in (c_plus, c_minus):
        v = np.asarray(c, dtype=np.float32)[:, None] - I
        vv = np.maximum(np.einsum("ij,ij->j", v, v), 1e-3)
        a = np.einsum("ij,ij->j", d, v) / vv
        e = d - a * v
        r = np.einsum("ij,ij->j", e, e)
        res.append(np.where((a > 0.05) & (a < 1.2), r, np.inf))  # the change must point toward the tint
    plus[tinted] = res[0] < res[1]
    minus = tinted & ~plus
    return plus, minus
