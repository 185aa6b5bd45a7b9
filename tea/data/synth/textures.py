"""Procedural, tileable ground textures (value noise) and their mip pyramids.

A tile covers ``TILE_PX * TEXEL_M`` metres and wraps seamlessly, so the renderer samples it with
``cv2.remap(..., borderMode=BORDER_WRAP)`` at world coordinates. Colours are BGR uint8 and deliberately
muted so no ground pixel resembles a landmark palette colour.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from .vocab import package_json

TILE_PX = 512
TEXEL_M = 0.008  # 8 mm per texel at level 0: a 4.1 m tile
MIP_LEVELS = 7


def periodic_noise(rng: np.random.Generator, size: int, cells: int) -> np.ndarray:
    """Smooth value noise in [0, 1] on a ``size``^2 tile that wraps, with ``cells`` lattice cells per side."""
    import cv2

    g = rng.random((cells, cells)).astype(np.float32)
    big = np.tile(g, (3, 3))  # wrap-around neighbours so the cubic upsampling is periodic
    up = cv2.resize(big, (3 * size, 3 * size), interpolation=cv2.INTER_CUBIC)
    return np.clip(up[size : 2 * size, size : 2 * size], 0.0, 1.0)


def fractal_noise(rng: np.random.Generator, size: int, base_cells: int, octaves: int, gain: float = 0.5) -> np.ndarray:
    out = np.zeros((size, size), np.float32)
    amp, total = 1.0, 0.0
    cells = base_cells
    for _ in range(octaves):
        out += amp * periodic_noise(rng, size, min(cells, size))
        total += amp
        amp *= gain
        cells *= 2
    return out / total


def _mix(a: np.ndarray, b: np.ndarray, t: np.ndarray) -> np.ndarray:
    t = t[..., None]
    return a * (1.0 - t) + b * t


def _col(bgr) -> np.ndarray:
    return np.asarray(bgr, np.float32)[None, None, :]


def _dots(rng, size: int, n: int, rmin: float, rmax: float, colours, img: np.ndarray) -> None:
    """Pebbles, flowers, leaves: small ellipses, wrapped at the tile edges."""
    import cv2

    for _ in range(n):
        x, y = rng.integers(0, size, 2)
        r = rng.uniform(rmin, rmax)
        c = colours[rng.integers(len(colours))]
        jitter = rng.uniform(0.8, 1.15)
        col = tuple(float(min(255, v * jitter)) for v in c)
        ax = (max(1, int(r)), max(1, int(r * rng.uniform(0.5, 1.0))))
        ang = float(rng.uniform(0, 180))
        for ox in (-size, 0, size):
            for oy in (-size, 0, size):
                cx, cy = int(x + ox), int(y + oy)
                if -rmax <= cx < size + rmax and -rmax <= cy < size + rmax:
                    cv2.ellipse(img, (cx, cy), ax, ang, 0, 360, col, -1, cv2.LINE_AA)


def _grass_blades(rng, size: int, n: int, colours, img: np.ndarray, length: tuple[float, float]) -> None:
    import cv2

    for _ in range(n):
        x, y = rng.uniform(0, size, 2)
        a = rng.uniform(0, 2 * np.pi)
        ln = rng.uniform(*length)
        c = colours[rng.integers(len(colours))]
        dx, dy = np.cos(a) * ln, np.sin(a) * ln
        for ox in (-size, 0, size):
            for oy in (-size, 0, size):
                p0 = (int(x + ox), int(y + oy))
                p1 = (int(x + ox + dx), int(y + oy + dy))
                if -ln <= p0[0] < size + ln and -ln <= p0[1] < size + ln:
                    cv2.line(img, p0, p1, c, 1, cv2.LINE_AA)


# Scene-specific tints of each ground class (base, second colour: village asphalt, greenhouse concrete, garden
# pavers, forest soil with leaf litter, mountain dry soil and alpine grass), and the world's other look tables
LOOK = package_json("look")


def palette(cls: str, scene: str):
    p = LOOK["ground_palettes"][cls]
    return p.get(scene, p["default"])


def make_tile(cls: str, scene: str, seed: int) -> np.ndarray:
    """One level-0 tile (TILE_PX^2, BGR uint8) for a ground class in a scene style."""
    import cv2

    rng = np.random.default_rng(seed)
    s = TILE_PX
    c0, c1 = (_col(c) for c in palette(cls, scene))
    n_lo = fractal_noise(rng, s, 4, 3)
    n_hi = fractal_noise(rng, s, 64, 3)
    if cls == "paved_road":
        img = _mix(c0, c1, n_lo * 0.6 + n_hi * 0.4)
        grain = rng.normal(0.0, 7.0, (s, s)).astype(np.float32)
        img += grain[..., None]
        if scene == "garden":  # paving slabs: joints every 0.5 m
            step = s // 8
            for k in range(0, s, step):
                img[k : k + 2, :, :] *= 0.62
                img[:, k : k + 2, :] *= 0.62
        elif scene == "greenhouse":  # expansion joints every ~1 m
            for k in range(0, s, s // 4):
                img[k : k + 2, :, :] *= 0.7
        else:  # asphalt/cement: a few dark cracks and light aggregate
            img8 = np.clip(img, 0, 255).astype(np.uint8)
            for _ in range(6):
                pts = np.cumsum(rng.normal(0, 9, (14, 2)), axis=0) + rng.uniform(0, s, 2)
                cv2.polylines(img8, [pts.astype(np.int32)], False, tuple(int(v * 0.55) for v in palette(cls, scene)[1]), 1, cv2.LINE_AA)
            _dots(rng, s, 900, 0.6, 1.6, [tuple(int(min(255, v * 1.25)) for v in palette(cls, scene)[0])], img8)
            img = img8.astype(np.float32)
    elif cls == "dirt":
        img = _mix(c0, c1, np.clip(n_lo * 0.7 + n_hi * 0.5 - 0.1, 0, 1))
        img += rng.normal(0.0, 6.0, (s, s, 1)).astype(np.float32)
        img8 = np.clip(img, 0, 255).astype(np.uint8)
        base = palette(cls, scene)[0]
        pebbles = [tuple(int(v * f) for v in base) for f in (0.55, 0.7, 1.25, 1.4)]
        _dots(rng, s, 700, 1.0, 4.0, pebbles, img8)
        if scene == "forest":  # fallen leaves: muted browns and olives
            leaves = [(40, 70, 105), (35, 80, 95), (50, 95, 120), (30, 55, 75), (45, 90, 90)]
            _dots(rng, s, 2600, 3.0, 7.0, leaves, img8)
        img = img8.astype(np.float32)
    elif cls == "meadow":
        img = _mix(c0, c1, n_lo * 0.5 + n_hi * 0.5)
        img8 = np.clip(img, 0, 255).astype(np.uint8)
        base = palette(cls, scene)[0]
        blades = [tuple(int(min(255, v * f)) for v in base) for f in (0.55, 0.75, 1.15, 1.3)]
        _grass_blades(rng, s, 9000, blades, img8, (4, 12))
        _dots(rng, s, 120, 1.0, 2.0, [(220, 225, 225), (150, 200, 215)], img8)  # small pale flowers
        img = img8.astype(np.float32)
    elif cls == "sparse_plant":
        img = _mix(c0, c1, n_lo * 0.6 + n_hi * 0.4)
        img += rng.normal(0.0, 6.0, (s, s, 1)).astype(np.float32)
        img8 = np.clip(img, 0, 255).astype(np.uint8)
        greens = [(40, 125, 75), (30, 100, 60), (55, 140, 95), (45, 115, 100)]
        # low plants in loose rows, every ~0.25 m
        for row in range(0, s, s // 16):
            for _ in range(14):
                x = int(rng.uniform(0, s))
                y = int(row + rng.normal(0, 4))
                for _ in range(int(rng.integers(3, 7))):
                    a = rng.uniform(0, 2 * np.pi)
                    ln = rng.uniform(5, 14)
                    p1 = (int(x + np.cos(a) * ln), int(y + np.sin(a) * ln))
                    cv2.line(img8, (x, y), p1, greens[rng.integers(len(greens))], int(rng.integers(2, 4)), cv2.LINE_AA)
        _dots(rng, s, 300, 1.0, 3.0, [(45, 70, 95), (95, 120, 140)], img8)
        img = img8.astype(np.float32)
    elif cls == "water":
        ripple = fractal_noise(rng, s, 16, 3)
        img = _mix(c0, c1, n_lo)
        img += ((ripple - 0.5) * 40.0)[..., None]
    else:
        raise ValueError(cls)
    tile = np.clip(img, 0, 255).astype(np.uint8)
    # soften: removes the aliasing of the drawn primitives at level 0
    return cv2.GaussianBlur(tile, (3, 3), 0.6)


def mip_pyramid(tile: np.ndarray, levels: int = MIP_LEVELS) -> list[np.ndarray]:
    """Level k has texel size TEXEL_M * 2**k. pyrDown keeps the tile periodic (sizes are powers of two)."""
    import cv2

    out = [tile]
    for _ in range(levels - 1):
        t = out[-1]
        padded = cv2.copyMakeBorder(t, 4, 4, 4, 4, cv2.BORDER_WRAP)
        down = cv2.pyrDown(padded)
        out.append(np.ascontiguousarray(down[2:-2, 2:-2]))
    return out


@lru_cache(maxsize=64)
def ground_pyramid(cls: str, scene: str, seed: int) -> tuple[np.ndarray, ...]:
    """Cached per (class, scene, seed): textures are shared by all episodes of a split and scene."""
    pyr = mip_pyramid(make_tile(cls, scene, seed))
    for p in pyr:
        p.setflags(write=False)
    return tuple(pyr)


def value_noise_grid(rng: np.random.Generator, shape: tuple[int, int], cells: tuple[int, int]) -> np.ndarray:
    """Non-periodic smooth noise in [0, 1] of ``shape`` with about ``cells`` lattice cells (world layouts)."""
    import cv2

    g = rng.random((max(2, cells[0]), max(2, cells[1]))).astype(np.float32)
    return np.clip(cv2.resize(g, (shape[1], shape[0]), interpolation=cv2.INTER_CUBIC), 0.0, 1.0)
