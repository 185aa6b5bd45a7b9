"""Procedural worlds: a ground-class grid around the episode's path plus 3-D objects and landmarks.

The path corridor gets the episode's ground category; the rest of the grid is a noise-driven mix that fits
the scene class. Obstacles keep clear of the corridor; each FORWARD leg ends in front of a named landmark
("the <colour> <noun>") standing straight ahead, so a vision agent can see where each subtask ends.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from tea.core.types import GROUND_CATEGORIES

from .objects import Part, billboard_part, blob, box, cylinder, strip_row
from .textures import LOOK, value_noise_grid
from .trajectory import Trajectory, path_distance
from .vocab import GROUND_CLASSES, LANDMARK_COLOURS, LANDMARK_NOUNS, SCENE_LANDMARKS, landmark_phrase

# Fixed instance ids of "stuff"; objects get ids from FIRST_OBJECT_ID up, unique within an episode.
STUFF_IDS: dict[str, int] = {"sky": 0, "ceiling": 1, "far_background": 2}
STUFF_IDS.update({c: 3 + i for i, c in enumerate(GROUND_CLASSES)})
FIRST_OBJECT_ID = 10
CELL_M = 0.1  # ground-class grid resolution
MARGIN_M = 28.0  # grid extends this far beyond the path

# Muted colours for everything that is not a landmark (BGR, look.json).
GREENS, DARK_GREENS, BARK, GREYS, WOOD, CLOTHES, SKIN, WALLS, ROOFS, TERRACOTTA = (
    [tuple(c) for c in LOOK["colours"][k]]
    for k in ("greens", "dark_greens", "bark", "greys", "wood", "clothes", "skin", "walls", "roofs", "terracotta"))


@dataclass
class Instance:
    id: int
    cls: str
    height: float = 0.0
    name: str | None = None  # landmark phrase, e.g. "the red sunflower pots"

    def to_dict(self) -> dict:
        d = {"class": self.cls, "height": round(self.height, 3)}
        if self.name:
            d["name"] = self.name
        return d


@dataclass
class Landmark:
    colour: str
    noun: str
    inst: int
    position: tuple[float, float]
    leg: int  # the FORWARD leg it ends (0-based)
    role: str  # "waypoint" or "target"

    @property
    def phrase(self) -> str:
        return landmark_phrase(self.colour, self.noun)

    def to_dict(self) -> dict:
        return {
            "name": self.phrase,
            "colour": self.colour,
            "noun": self.noun,
            "instance_id": self.inst,
            "position": [round(self.position[0], 3), round(self.position[1], 3)],
            "leg": self.leg,
            "role": self.role,
        }


@dataclass
class World:
    scene: str
    ground: str  # the episode's ground category (the corridor)
    origin: tuple[float, float]  # world (x, y) of grid cell (0, 0)'s corner
    cell: float
    classes: tuple[str, ...]  # ground classes present, channel order of ``weights``
    weights: np.ndarray  # (gh, gw, C) float32 soft class weights
    macro: np.ndarray  # (gh, gw) float32 brightness variation in [0, 1]
    labels: np.ndarray  # (gh, gw) uint8 index into GROUND_CLASSES (hard)
    dither: np.ndarray  # (gh, gw) float32 in [0, 1): per-cell threshold for the ragged class transitions
    corridor_half_width: float
    parts: list[Part] = field(default_factory=list)
    instances: dict[int, Instance] = field(default_factory=dict)
    landmarks: list[Landmark] = field(default_factory=list)


class _Builder:
    """Mutable state while a world is built: instance ids, parts, and the keep-out test."""

    def __init__(self, rng: np.random.Generator, poly: np.ndarray, hw: float):
        self.rng = rng
        self.poly = poly
        self.hw = hw
        self.parts: list[Part] = []
        self.instances: dict[int, Instance] = {}
        self.next_id = FIRST_OBJECT_ID
        self.keepout: list[tuple[float, float, float]] = []  # (x, y, r) discs other objects avoid

    def new(self, cls: str, height: float, name: str | None = None) -> int:
        i = self.next_id
        self.next_id += 1
        self.instances[i] = Instance(i, cls, height, name)
        return i

    def clear(self, x: float, y: float, r: float, extra: float = 0.35) -> bool:
        if path_distance(np.array([[x, y]]), self.poly)[0] < self.hw + extra + r:
            return False
        for kx, ky, kr in self.keepout:
            if math.hypot(x - kx, y - ky) < kr + r:
                return False
        return True

    def pick(self, seq):
        return seq[int(self.rng.integers(len(seq)))]


# --------------------------------------------------------------------------- object factories (non-landmark)


def _tree(b: _Builder, x: float, y: float, conifer: bool = False) -> None:
    rng = b.rng
    h = float(rng.uniform(3.0, 7.0))
    tr = float(rng.uniform(0.1, 0.3))
    inst = b.new("tree", h)
    b.parts.append(cylinder(inst, x, y, tr, h * 0.75, b.pick(BARK), sides=7, top_radius=tr * 0.7))
    if conifer:
        w = float(rng.uniform(0.9, 1.6))
        boards = []
        for k in range(3):
            z = h * (0.3 + 0.22 * k)
            ww = w * (1.0 - 0.25 * k)
            boards.append((np.array([[-ww, z], [ww, z], [0.0, z + h * 0.38]]), b.pick(DARK_GREENS)))
        b.parts.append(billboard_part(inst, x, y, boards))
    else:
        boards = []
        rc = float(rng.uniform(1.0, 2.2))
        for k in range(4):
            ox = float(rng.uniform(-0.5, 0.5)) * rc
            oz = h * 0.72 + float(rng.uniform(-0.3, 0.4)) * rc
            o = blob(rng, rc * rng.uniform(0.6, 0.9), rc * rng.uniform(0.5, 0.8), 16, 0.25, oz)
            o[:, 0] += ox
            boards.append((o, b.pick(GREENS if k % 2 else DARK_GREENS)))
        b.parts.append(billboard_part(inst, x, y, boards))


def _bush(b: _Builder, x: float, y: float, h: float, flowers: bool = False) -> None:
    rng = b.rng
    inst = b.new("plant_clump", h)
    w = h * float(rng.uniform(0.7, 1.3))
    boards = [(blob(rng, w, h / 2, 14, 0.3, h / 2), b.pick(DARK_GREENS))]
    o = blob(rng, w * 0.75, h * 0.4, 12, 0.3, h * 0.55)
    boards.append((o, b.pick(GREENS)))
    if flowers:
        for _ in range(6):
            fx, fz = rng.uniform(-w * 0.6, w * 0.6), rng.uniform(h * 0.3, h * 0.9)
            boards.append((blob(rng, 0.03, 0.03, 6, 0.2, fz) + [fx, 0], (215, 220, 225)))
    b.parts.append(billboard_part(inst, x, y, boards))


def _rock(b: _Builder, x: float, y: float) -> None:
    rng = b.rng
    h = float(rng.uniform(0.15, 0.9))
    inst = b.new("rock", h)
    w = h * float(rng.uniform(0.8, 1.8))
    o = blob(rng, w, h / 2, 12, 0.25, h / 2)
    o[:, 1] = np.maximum(o[:, 1], 0.0)
    g = b.pick(GREYS)
    hi = tuple(int(min(255, c * 1.15)) for c in g)
    o2 = blob(rng, w * 0.6, h * 0.3, 10, 0.2, h * 0.62)
    b.parts.append(billboard_part(inst, x, y, [(o, g), (o2, hi)]))


def _person(b: _Builder, x: float, y: float) -> None:
    rng = b.rng
    h = float(rng.uniform(1.55, 1.85))
    inst = b.new("person", h)
    shirt, trousers, skin = b.pick(CLOTHES), b.pick(CLOTHES[:3]), b.pick(SKIN)
    leg = np.array([[-0.06, 0], [0.06, 0], [0.07, 0.47], [-0.07, 0.47]]) * [1, h / 0.9 / 1.9]
    boards = [
        (leg + [-0.09, 0], trousers),
        (leg + [0.09, 0], trousers),
        (np.array([[-0.2, 0.45 * h], [0.2, 0.45 * h], [0.22, 0.8 * h], [-0.22, 0.8 * h]]), shirt),
        (np.array([[-0.3, 0.5 * h], [-0.2, 0.5 * h], [-0.2, 0.8 * h], [-0.27, 0.79 * h]]), shirt),
        (np.array([[0.2, 0.5 * h], [0.3, 0.5 * h], [0.27, 0.79 * h], [0.2, 0.8 * h]]), shirt),
        (blob(rng, 0.1, 0.12, 10, 0.05, 0.88 * h), skin),
    ]
    b.parts.append(billboard_part(inst, x, y, boards))


def _building(b: _Builder, x: float, y: float, yaw: float) -> None:
    rng = b.rng
    ln, wd, h = float(rng.uniform(4, 9)), float(rng.uniform(3, 6)), float(rng.uniform(2.6, 5.5))
    inst = b.new("building", h + 0.4)
    b.parts.append(box(inst, x, y, yaw, ln, wd, h, b.pick(WALLS)))
    b.parts.append(box(inst, x, y, yaw, ln + 0.4, wd + 0.4, 0.4, b.pick(ROOFS), z0=h))


def _fence(b: _Builder, p0: np.ndarray, p1: np.ndarray) -> None:
    ln = float(np.hypot(*(p1 - p0)))
    if ln < 1.0:
        return
    inst = b.new("fence", 1.0)
    col = b.pick(WOOD + GREYS[:1])
    yaw = math.atan2(*(p1 - p0)[::-1])
    n = max(1, int(ln / 2.0))
    for k in range(n):
        a = p0 + (p1 - p0) * (k / n)
        c = p0 + (p1 - p0) * ((k + 0.5) / n)
        b.parts.append(box(inst, float(a[0]), float(a[1]), yaw, 0.1, 0.1, 1.0, col))
        for z in (0.35, 0.8):
            b.parts.append(box(inst, float(c[0]), float(c[1]), yaw, ln / n, 0.04, 0.1, col, z0=z))


def _pot(b: _Builder, x: float, y: float, colour, inst: int, plant: str = "bush") -> None:
    rng = b.rng
    r = float(rng.uniform(0.14, 0.2))
    h = float(rng.uniform(0.28, 0.38))
    b.parts.append(cylinder(inst, x, y, r * 0.78, h, colour, sides=9, top_radius=r, top_colour=(35, 50, 60), ambient=0.72))
    if plant == "sunflower":
        stem_h = float(rng.uniform(0.3, 0.5))
        boards = [
            (np.array([[-0.015, h], [0.015, h], [0.015, h + stem_h], [-0.015, h + stem_h]]), (40, 110, 60)),
            (blob(rng, 0.09, 0.04, 8, 0.2, h + stem_h * 0.5) + [0.06, 0], (45, 120, 65)),
            (blob(rng, 0.12, 0.12, 12, 0.25, h + stem_h + 0.05), (30, 200, 235)),
            (blob(rng, 0.05, 0.05, 8, 0.1, h + stem_h + 0.05), (30, 45, 70)),
        ]
    else:
        bw = r * float(rng.uniform(1.0, 1.6))
        boards = [(blob(rng, bw, 0.14, 12, 0.3, h + 0.1), b.pick(GREENS))]
        for _ in range(4):
            boards.append((blob(rng, 0.025, 0.025, 6, 0.2, h + rng.uniform(0.08, 0.2)) + [rng.uniform(-bw, bw) * 0.7, 0], (215, 220, 228)))
    b.parts.append(billboard_part(inst, x, y, boards))


# --------------------------------------------------------------------------- landmarks


def _landmark_geometry(b: _Builder, noun: str, colour: str, x: float, y: float, yaw: float) -> tuple[int, float]:
    """Build a landmark facing ``yaw`` (its long side across the view). Returns (instance id, footprint r)."""
    col = LANDMARK_COLOURS[colour]
    dark = (40, 40, 45)
    rng = b.rng
    cls = LANDMARK_NOUNS[noun]
    c, s = math.cos(yaw), math.sin(yaw)

    def at(u: float, v: float = 0.0) -> tuple[float, float]:  # u along the long side, v across
        return (x + u * c - v * s, y + u * s + v * c)

    if noun == "bench":
        inst = b.new(cls, 0.9, landmark_phrase(colour, noun))
        for u in (-0.6, 0.6):
            for v in (-0.18, 0.18):
                px, py = at(u, v)
                b.parts.append(box(inst, px, py, yaw, 0.06, 0.06, 0.42, dark))
        b.parts.append(box(inst, x, y, yaw, 1.5, 0.45, 0.07, col, z0=0.42, ambient=0.75))
        px, py = at(0, 0.22)
        b.parts.append(box(inst, px, py, yaw, 1.5, 0.06, 0.42, col, z0=0.5, ambient=0.75))
        return inst, 0.8
    if noun in ("sunflower pots", "flower pots"):
        inst = b.new(cls, 0.8 if noun == "sunflower pots" else 0.5, landmark_phrase(colour, noun))
        n = int(rng.integers(3, 5))
        for k in range(n):
            px, py = at((k - (n - 1) / 2) * 0.42, float(rng.uniform(-0.05, 0.05)))
            _pot(b, px, py, col, inst, "sunflower" if noun == "sunflower pots" else "bush")
        return inst, 0.21 * n + 0.2
    if noun == "barrel":
        inst = b.new(cls, 0.9, landmark_phrase(colour, noun))
        b.parts.append(cylinder(inst, x, y, 0.3, 0.9, col, sides=12, ambient=0.75))
        return inst, 0.35
    if noun == "water tank":
        r = float(rng.uniform(0.6, 0.8))
        h = float(rng.uniform(1.4, 2.0))
        inst = b.new(cls, h, landmark_phrase(colour, noun))
        b.parts.append(cylinder(inst, x, y, r, h, col, sides=14, ambient=0.75))
        return inst, r + 0.05
    if noun == "shed":
        inst = b.new(cls, 2.3, landmark_phrase(colour, noun))
        b.parts.append(box(inst, x, y, yaw, 2.2, 1.8, 2.0, col, ambient=0.75))
        b.parts.append(box(inst, x, y, yaw, 2.5, 2.1, 0.25, b.pick(ROOFS), z0=2.0))
        return inst, 1.45
    if noun == "cart":
        inst = b.new(cls, 0.8, landmark_phrase(colour, noun))
        b.parts.append(box(inst, x, y, yaw, 1.3, 0.75, 0.45, col, z0=0.3, ambient=0.75))
        for u in (-0.45, 0.45):
            for v in (-0.42, 0.42):
                px, py = at(u, v)
                b.parts.append(billboard_part(inst, px, py, [(blob(rng, 0.17, 0.17, 12, 0.0, 0.17), dark)]))
        return inst, 0.8
    if noun == "signboard":
        inst = b.new(cls, 0.95, landmark_phrase(colour, noun))
        for u in (-0.33, 0.33):
            px, py = at(u)
            b.parts.append(box(inst, px, py, yaw, 0.05, 0.05, 0.25, dark))
        b.parts.append(box(inst, x, y, yaw, 0.8, 0.1, 0.7, col, z0=0.25, ambient=0.78))
        return inst, 0.45
    if noun == "car":
        inst = b.new(cls, 1.45, landmark_phrase(colour, noun))
        b.parts.append(box(inst, x, y, yaw, 3.8, 1.7, 0.65, col, z0=0.28, ambient=0.75))
        cab = tuple(int(v * 0.85) for v in col)
        b.parts.append(box(inst, x, y, yaw, 2.0, 1.5, 0.5, cab, z0=0.93, ambient=0.75))
        for u in (-1.25, 1.25):
            for v in (-0.86, 0.86):
                px, py = at(u, v)
                b.parts.append(billboard_part(inst, px, py, [(blob(rng, 0.3, 0.3, 12, 0.0, 0.3), (30, 30, 32))]))
        return inst, 1.95
    if noun == "gate":
        inst = b.new(cls, 1.3, landmark_phrase(colour, noun))
        for u in (-0.95, 0.95):
            px, py = at(u)
            b.parts.append(box(inst, px, py, yaw, 0.14, 0.14, 1.3, col, ambient=0.75))
        b.parts.append(box(inst, x, y, yaw, 1.75, 0.05, 1.0, col, z0=0.12, ambient=0.8))
        return inst, 1.05
    raise ValueError(f"unknown landmark noun {noun!r}")


def _choose_landmarks(rng: np.random.Generator, scene: str, n: int) -> list[tuple[str, str]]:
    colours = list(LANDMARK_COLOURS)
    rng.shuffle(colours)
    nouns = list(SCENE_LANDMARKS[scene])
    rng.shuffle(nouns)
    out = []
    for i in range(n):
        noun = nouns[i % len(nouns)]
        colour = colours[i % len(colours)]
        if noun == "sunflower pots" and colour == "yellow":  # the flower heads are yellow: keep it unambiguous
            colour = colours[(i + n) % len(colours)] if colours[(i + n) % len(colours)] != "yellow" else "red"
        out.append((colour, noun))
    return out


def _place_landmarks(b: _Builder, traj: Trajectory, scene: str) -> list[Landmark]:
    rng = b.rng
    poly = traj.polyline()
    n = len(traj.legs)
    chosen = _choose_landmarks(rng, scene, n)
    out = []
    for i, ((colour, noun), (_, end)) in enumerate(zip(chosen, traj.legs)):
        ex, ey, hd = end
        f = np.array([math.cos(hd), math.sin(hd)])
        r_ = np.array([math.sin(hd), -math.cos(hd)])  # to the right
        last = i == n - 1
        # depth of the object along the view: assume its footprint radius, refined after building
        probe = {"car": 0.9, "shed": 1.0, "water tank": 0.75, "gate": 0.1, "bench": 0.25}.get(noun, 0.25)
        big = noun in ("car", "shed", "water tank", "gate")
        if last:  # near enough to fill a good part of the view, not so near that it is all the robot sees;
            # 40 % of the small targets end inside the alarming zone (ground 0.43-0.52 m ahead), as
            # when a robot dog stops right in front of the pots: there a FORWARD should alarm, a STOP should not
            if big:
                gap = float(rng.uniform(1.2, 1.9))
            else:
                gap = float(rng.uniform(0.3, 0.42)) if rng.random() < 0.4 else float(rng.uniform(0.6, 1.1))
        else:
            gap = float(rng.uniform(1.0, 1.6))
        lat = float(rng.uniform(-0.2, 0.2))
        if not last:
            turn = traj.turns[i][0]
            out_side = 1.0 if turn == "left" else -1.0  # away from where the path goes next
            lat = out_side * float(rng.uniform(0.3, 0.7))
            # slide outward until the next legs keep clear of the landmark
            for _ in range(30):
                p = np.array([ex, ey]) + f * (gap + probe) + r_ * lat
                rest = poly[i + 1 :]
                if len(rest) < 2 or path_distance(p[None], rest)[0] > 0.5 + {"car": 1.9, "shed": 1.4}.get(noun, 0.8):
                    break
                lat += out_side * 0.15
        p = np.array([ex, ey]) + f * (gap + probe) + r_ * lat
        yaw = hd + math.pi / 2  # across the view (a car too: its long side faces us)
        inst, rad = _landmark_geometry(b, noun, colour, float(p[0]), float(p[1]), yaw)
        b.keepout.append((float(p[0]), float(p[1]), rad + 0.6))
        out.append(Landmark(colour, noun, inst, (float(p[0]), float(p[1])), i, "target" if last else "waypoint"))
    return out


# --------------------------------------------------------------------------- ground grid


def _background_labels(rng, scene: str, shape: tuple[int, int]) -> np.ndarray:
    gi = {c: i for i, c in enumerate(GROUND_CLASSES)}
    cells = (max(2, shape[0] // 60), max(2, shape[1] // 60))
    n1 = value_noise_grid(rng, shape, cells)
    n2 = value_noise_grid(rng, shape, (cells[0] * 2, cells[1] * 2))
    base, first, second, t1, t2 = LOOK["background"][scene]  # first where n1 > t1, second where n2 > t2
    lab = np.full(shape, gi[base], np.uint8)
    lab[n1 > t1] = gi[first]
    lab[n2 > t2] = gi[second]
    return lab


def _paint_corridor(rng, lab: np.ndarray, poly_px: np.ndarray, width_px: float, cls: int, scale: float) -> None:
    import cv2

    m = np.zeros(lab.shape, np.uint8)
    cv2.polylines(m, [np.round(poly_px).astype(np.int32)], False, 255, max(1, int(round(width_px))), cv2.LINE_AA)
    # round caps so the corridor also covers a little beyond the start/end
    for p in poly_px[[0, -1]]:
        cv2.circle(m, tuple(int(v) for v in np.round(p)), int(width_px / 2), 255, -1)
    f = cv2.GaussianBlur(m.astype(np.float32) / 255.0, (0, 0), max(1.0, width_px * 0.12))
    wobble = value_noise_grid(rng, lab.shape, (max(2, lab.shape[0] // 8), max(2, lab.shape[1] // 8)))
    lab[(f + (wobble - 0.5) * 0.45) > 0.5] = cls


def _paint_ponds(b: _Builder, lab: np.ndarray, origin, scene: str) -> None:
    import cv2

    rng = b.rng
    if scene not in ("farm", "garden", "village", "mountain") or rng.random() < 0.5:
        return
    gi = GROUND_CLASSES.index("water")
    lo = b.poly.min(0) - 12
    hi = b.poly.max(0) + 12
    for _ in range(int(rng.integers(1, 3))):
        for _try in range(20):
            x, y = rng.uniform(lo, hi)
            rx, ry = rng.uniform(1.5, 4.0, 2)
            if b.clear(float(x), float(y), float(max(rx, ry)), extra=1.0):
                break
        else:
            continue
        c = (int((x - origin[0]) / CELL_M), int((y - origin[1]) / CELL_M))
        cv2.ellipse(lab, c, (int(rx / CELL_M), int(ry / CELL_M)), float(rng.uniform(0, 180)), 0, 360, int(gi), -1)
        b.keepout.append((float(x), float(y), float(max(rx, ry)) + 0.3))


def _soft_weights(lab: np.ndarray, classes: list[int]) -> np.ndarray:
    import cv2

    chans = [cv2.GaussianBlur((lab == k).astype(np.float32), (0, 0), 1.6) for k in classes]
    w = np.stack(chans, axis=-1)
    w /= np.maximum(w.sum(-1, keepdims=True), 1e-6)
    return w.astype(np.float32)


# --------------------------------------------------------------------------- scene dressing


def _scatter_points(b: _Builder, n: int, band: float, r: float, extra: float = 0.35, tries: int = 6):
    """Up to ``n`` points within ``band`` m of the path that are clear of it and of the keep-out discs."""
    rng = b.rng
    lo = b.poly.min(0) - band
    hi = b.poly.max(0) + band
    out = []
    for _ in range(n * tries):
        if len(out) >= n:
            break
        x, y = rng.uniform(lo, hi)
        d = path_distance(np.array([[x, y]]), b.poly)[0]
        if d > band:
            continue
        if b.clear(float(x), float(y), r, extra):
            out.append((float(x), float(y)))
    return out


def _scatter(b: _Builder, count: tuple[int, int], band: float, r: float, extra: float, make) -> None:
    """``make(b, x, y)`` at each of ``rng.integers(*count)`` scattered points (``_scatter_points``)."""
    for x, y in _scatter_points(b, int(b.rng.integers(*count)), band, r, extra=extra):
        make(b, x, y)


def _random_fence(b: _Builder, x: float, y: float, lengths: tuple[float, float]) -> None:
    a = np.array([x, y])
    d = b.rng.normal(size=2)
    d /= np.linalg.norm(d)
    _fence(b, a, a + d * float(b.rng.uniform(*lengths)))


def _rows_along_legs(b: _Builder, traj: Trajectory, spacing: float, n_rows: tuple[int, int], make_row,
                     lab: np.ndarray, origin: np.ndarray, start_gap: float = 0.5, prob: float = 0.85) -> None:
    """Parallel rows beside each leg, cut into ~1 m chunks; chunks too close to the path are dropped. Each chunk
    lies on a dirt bed painted into the ground grid ``lab``."""
    import cv2

    rng = b.rng
    for (p0, p1) in traj.legs:
        a = np.array(p0[:2])
        e = np.array(p1[:2])
        hd = p0[2]
        f = np.array([math.cos(hd), math.sin(hd)])
        rt = np.array([math.sin(hd), -math.cos(hd)])
        ln = float(np.hypot(*(e - a)))
        for side in (1.0, -1.0):
            if rng.random() > prob:
                continue
            rows = int(rng.integers(*n_rows))
            kind = make_row(None)  # a field's crop kind is drawn once per field
            for k in range(rows):
                lat = side * (b.hw + start_gap + k * spacing)
                inst = None
                s = -4.0
                while s < ln + 6.0:
                    c0 = a + f * s + rt * lat
                    c1 = a + f * (s + 1.0) + rt * lat
                    s += 1.0
                    mid = (c0 + c1) / 2
                    if not all(b.clear(float(q[0]), float(q[1]), 0.2, extra=0.1) for q in (c0, mid, c1)):
                        continue
                    if inst is None:
                        inst = make_row(kind, new=True)
                    make_row(kind, inst=inst, p0=c0, p1=c1)
                    q0 = ((c0 - origin) / CELL_M).astype(int)
                    q1 = ((c1 - origin) / CELL_M).astype(int)
                    cv2.line(lab, tuple(int(v) for v in q0), tuple(int(v) for v in q1), GROUND_CLASSES.index("dirt"),
                             max(1, int(0.45 / CELL_M)))


def _dress(b: _Builder, traj: Trajectory, scene: str, lab: np.ndarray, origin: np.ndarray) -> None:
    rng = b.rng
    if scene == "farm":
        def crop_row(kind, new=False, inst=None, p0=None, p1=None):
            if kind is None and not new and inst is None:
                return rng.choice(["maize", "low", "medium", "maize"])
            h_rng = {"maize": (0.9, 1.7), "low": (0.12, 0.28), "medium": (0.35, 0.6)}[kind]
            if new:
                return b.new("crop", float(rng.uniform(*h_rng)))
            h = b.instances[inst].height
            hs = h * (1.0 + 0.4 * (rng.random(11) - 0.5) * 2)  # ragged tops read as plants, not hedges
            hs[::2] *= 0.8
            hs[[0, -1]] = h * 0.6
            col = b.pick(GREENS if kind != "maize" else [(45, 125, 95), (40, 115, 80), (55, 135, 105)])
            b.parts.append(strip_row(inst, p0, p1, 0.22 if kind == "low" else 0.3, hs, col))
        _rows_along_legs(b, traj, float(rng.uniform(0.6, 0.85)), (5, 12), crop_row, lab, origin)
        _scatter(b, (4, 12), 25.0, 1.5, 4.0, _tree)
        _scatter(b, (0, 3), 18.0, 4.0, 6.0, lambda b, x, y: _building(b, x, y, float(rng.uniform(0, np.pi))))
        _scatter(b, (0, 3), 8.0, 0.4, 1.0, _person)
        if rng.random() < 0.5:
            for x, y in _scatter_points(b, 2, 12.0, 3.0, extra=2.0):
                _random_fence(b, x, y, (4, 10))
    elif scene == "greenhouse":
        def bench_row(kind, new=False, inst=None, p0=None, p1=None):
            if kind is None and not new and inst is None:
                return rng.choice(["table", "tomato", "table"])
            if new:
                return b.new("table" if kind == "table" else "crop", 0.72 if kind == "table" else float(rng.uniform(1.3, 2.0)))
            if kind == "table":
                d = p1 - p0
                yaw = math.atan2(d[1], d[0])
                mid = (p0 + p1) / 2
                b.parts.append(box(inst, float(mid[0]), float(mid[1]), yaw, 1.0, 0.9, 0.08, (150, 150, 145), z0=0.42))
                for u in (-0.42, 0.42):
                    for v in (-0.38, 0.38):
                        lx = mid[0] + u * math.cos(yaw) - v * math.sin(yaw)
                        ly = mid[1] + u * math.sin(yaw) + v * math.cos(yaw)
                        b.parts.append(box(inst, float(lx), float(ly), yaw, 0.05, 0.05, 0.42, (110, 112, 115)))
                hs = 0.64 + 0.12 * rng.random(9)
                # seedlings on the bench belong to the bench instance: together they block the way
                b.parts.append(strip_row(inst, p0, p1, 0.8, hs, b.pick(GREENS)))
                # the strip starts on the table: lift it
                part = b.parts[-1]
                for fc in part.faces:
                    fc.pts[:, 2] = np.where(fc.pts[:, 2] < 0.01, 0.5, fc.pts[:, 2])
                part.centre[2] = 0.6
            else:
                h = b.instances[inst].height
                hs = h * (1.0 + 0.2 * (rng.random(7) - 0.5) * 2)
                b.parts.append(strip_row(inst, p0, p1, 0.35, hs, b.pick(GREENS[:2] + DARK_GREENS)))
        _rows_along_legs(b, traj, float(rng.uniform(1.4, 1.9)), (3, 7), bench_row, lab, origin, start_gap=0.6, prob=1.0)
        _scatter(b, (0, 3), 6.0, 0.4, 0.8, _person)
        _scatter(b, (4, 12), 4.0, 0.25, 0.25, lambda b, x, y: _pot(b, x, y, (40, 40, 45), b.new("flower_pot", 0.5)))
    elif scene == "village":
        for (p0, p1) in traj.legs:
            a = np.array(p0[:2])
            hd = p0[2]
            f = np.array([math.cos(hd), math.sin(hd)])
            rt = np.array([math.sin(hd), -math.cos(hd)])
            ln = float(np.hypot(p1[0] - p0[0], p1[1] - p0[1]))
            for side in (1.0, -1.0):
                s = float(rng.uniform(-4, 2))
                while s < ln + 6:
                    lat = side * (b.hw + float(rng.uniform(4.0, 7.0)))
                    c = a + f * (s + 3) + rt * lat
                    if b.clear(float(c[0]), float(c[1]), 3.5, extra=1.0):
                        _building(b, float(c[0]), float(c[1]), hd)
                        b.keepout.append((float(c[0]), float(c[1]), 4.0))
                    s += float(rng.uniform(7, 12))
        _scatter(b, (4, 10), 15.0, 1.2, 1.5, _tree)
        _scatter(b, (1, 4), 8.0, 0.4, 0.8, _person)
        _scatter(b, (2, 6), 5.0, 0.4, 0.3, lambda b, x, y: _bush(b, x, y, float(rng.uniform(0.3, 0.9))))
        _scatter(b, (0, 3), 6.0, 2.5, 0.5, lambda b, x, y: _random_fence(b, x, y, (3, 7)))
    elif scene == "mountain":
        _scatter(b, (25, 50), 14.0, 0.6, 0.4, _rock)
        _scatter(b, (8, 20), 20.0, 1.2, 1.0, lambda b, x, y: _tree(b, x, y, conifer=True))
        _scatter(b, (6, 16), 10.0, 0.4, 0.3, lambda b, x, y: _bush(b, x, y, float(rng.uniform(0.2, 0.7))))
        _scatter(b, (0, 2), 8.0, 0.4, 1.0, _person)
    elif scene == "forest":
        _scatter(b, (70, 120), 20.0, 0.4, 0.6, lambda b, x, y: _tree(b, x, y, conifer=bool(rng.random() < 0.25)))
        _scatter(b, (10, 25), 10.0, 0.4, 0.3, lambda b, x, y: _bush(b, x, y, float(rng.uniform(0.25, 0.9))))
        _scatter(b, (0, 2), 8.0, 0.4, 1.0, _person)
    elif scene == "garden":
        def hedge(kind, new=False, inst=None, p0=None, p1=None):
            if kind is None and not new and inst is None:
                return "hedge"
            if new:
                return b.new("plant_clump", float(rng.uniform(0.5, 1.0)))
            h = b.instances[inst].height
            hs = h * (1.0 + 0.06 * (rng.random(7) - 0.5) * 2)
            b.parts.append(strip_row(inst, p0, p1, 0.5, hs, DARK_GREENS[0], top_colour=GREENS[1]))
        _rows_along_legs(b, traj, 1.0, (1, 2), hedge, lab, origin, start_gap=float(rng.uniform(0.6, 1.5)), prob=0.5)
        _scatter(b, (6, 16), 8.0, 0.5, 0.4,
                 lambda b, x, y: _bush(b, x, y, float(rng.uniform(0.3, 1.0)), flowers=bool(rng.random() < 0.5)))
        _scatter(b, (3, 8), 15.0, 1.2, 1.2, _tree)
        _scatter(b, (2, 7), 5.0, 0.25, 0.3,
                 lambda b, x, y: _pot(b, x, y, b.pick(TERRACOTTA), b.new("flower_pot", 0.55)))

        def bench(b: _Builder, x: float, y: float) -> None:
            inst = b.new("bench", 0.9)
            yaw = float(rng.uniform(0, np.pi))
            b.parts.append(box(inst, x, y, yaw, 1.4, 0.45, 0.45, b.pick(WOOD)))
        _scatter(b, (0, 3), 6.0, 0.8, 0.5, bench)
        _scatter(b, (0, 3), 8.0, 0.4, 0.8, _person)
    else:
        raise ValueError(scene)


# --------------------------------------------------------------------------- entry point


def build_world(rng: np.random.Generator, scene: str, ground: str, traj: Trajectory) -> World:
    if ground not in GROUND_CATEGORIES:
        raise ValueError(f"ground category must be one of {GROUND_CATEGORIES}, got {ground!r}")
    poly = traj.polyline()
    lo = poly.min(0) - MARGIN_M
    hi = poly.max(0) + MARGIN_M
    gw = int(math.ceil((hi[0] - lo[0]) / CELL_M))
    gh = int(math.ceil((hi[1] - lo[1]) / CELL_M))
    hw = float(rng.uniform(*LOOK["corridor_width"][ground])) / 2
    b = _Builder(rng, poly, hw)
    lab = _background_labels(rng, scene, (gh, gw))
    landmarks = _place_landmarks(b, traj, scene)
    _paint_ponds(b, lab, lo, scene)
    _dress(b, traj, scene, lab, lo)
    _paint_corridor(rng, lab, (poly - lo) / CELL_M, 2 * hw / CELL_M, GROUND_CLASSES.index(ground), CELL_M)
    present = sorted(int(k) for k in np.unique(lab))
    weights = _soft_weights(lab, present)
    macro = value_noise_grid(rng, (gh, gw), (max(2, gh // 25), max(2, gw // 25)))
    return World(
        scene=scene,
        ground=ground,
        origin=(float(lo[0]), float(lo[1])),
        cell=CELL_M,
        classes=tuple(GROUND_CLASSES[k] for k in present),
        weights=weights,
        macro=macro.astype(np.float32),
        labels=lab,
        dither=rng.random((gh, gw), dtype=np.float32) * np.float32(0.999),
        corridor_half_width=hw,
        parts=b.parts,
        instances=b.instances,
        landmarks=landmarks,
    )
