"""Collision geometry: the robot's footprint (a box) against the world's non-traversable objects and ground.

Objects: every part of an instance the robot cannot traverse (``tea.data.synth.gt.traversable``: the same rules
as the GT masks) that reaches below ``clearance_height`` becomes a convex 2-D polygon: the hull of its faces'
ground projection, or, for a camera-facing billboard (foliage, rocks, people), a disc of its half-width (the
outline turns with the viewer, so the disc covers it from every side). Ground: the world's class grid (0.1 m
cells); a footprint that touches a class the robot cannot walk on (water for a dog) or leaves the grid collides.
Overlap tests are exact for convex polygons (separating axes); motion is swept, so a thin fence cannot be
stepped through and a rotating body sweeps its whole arc.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

Pose = tuple[float, float, float]
_DISC_SIDES = 16
_ROT_STEP = math.radians(2.0)  # sweep sampling of rotations
_GROUND_SAMPLE_M = 0.05


@dataclass(frozen=True)
class Footprint:
    """A box around the pose (the camera position): ``front`` m ahead of it, ``back`` m behind, ``width`` wide.

    Default: a robot dog about 0.7 x 0.35 m (Unitree Go2-like) with the head camera 0.15 m behind its front."""

    front: float = 0.15
    back: float = 0.55
    width: float = 0.35

    def __post_init__(self):
        if self.front < 0 or self.back < 0 or self.width <= 0 or self.front + self.back <= 0:
            raise ValueError(f"sim.footprint: front, back >= 0 and width, length > 0 (m), got {self}")

    def corners(self, pose: Pose, extra_front: float = 0.0) -> np.ndarray:
        """(4, 2) world corners, counter-clockwise; ``extra_front`` lengthens the box forward (a swept step)."""
        x, y, h = pose
        c, s = math.cos(h), math.sin(h)
        f, b, w = self.front + extra_front, -self.back, self.width / 2
        body = np.array([[f, -w], [f, w], [b, w], [b, -w]])
        return np.column_stack([x + body[:, 0] * c - body[:, 1] * s, y + body[:, 0] * s + body[:, 1] * c])


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """z of the 2-D cross product (numpy 2 deprecates np.cross on 2-vectors)."""
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def convex_hull(pts: np.ndarray) -> np.ndarray:
    """Counter-clockwise hull (monotone chain) of (n, 2) points."""
    p = np.unique(np.round(np.asarray(pts, float), 9), axis=0)
    if len(p) <= 2:
        return p

    def half(points):
        out: list[np.ndarray] = []
        for q in points:
            while len(out) >= 2 and _cross(out[-1] - out[-2], q - out[-2]) <= 0:
                out.pop()
            out.append(q)
        return out

    lower, upper = half(p), half(p[::-1])
    return np.array(lower[:-1] + upper[:-1])


def _axes(poly: np.ndarray) -> np.ndarray:
    e = np.roll(poly, -1, axis=0) - poly
    return np.column_stack([-e[:, 1], e[:, 0]])


def convex_overlap(a: np.ndarray, b: np.ndarray, eps: float = 1e-9) -> bool:
    """Do two convex polygons (n, 2) overlap with positive area? (Separating axis theorem; touching is no overlap.)"""
    for axes in (_axes(a), _axes(b)):
        pa, pb = a @ axes.T, b @ axes.T
        if np.any((pa.max(0) <= pb.min(0) + eps) | (pb.max(0) <= pa.min(0) + eps)):
            return False
    return True


@dataclass
class Obstacle:
    inst: int
    cls: str
    poly: np.ndarray  # (n, 2) convex, counter-clockwise
    centre: np.ndarray
    radius: float


@dataclass
class Hit:
    """What a footprint touched: ``kind`` is "object", "ground" or "out_of_world"."""

    kind: str
    what: str  # class name (object or ground class)
    inst: int | None = None

    def to_json(self) -> dict:
        return {"kind": self.kind, "what": self.what, "inst": self.inst}


class CollisionMap:
    """Non-traversable geometry of one world for one robot identity."""

    def __init__(self, world, robot: str = "dog", clearance_height: float = 0.6):
        from tea.data.synth.gt import BLOCKED, traversable
        from tea.data.synth.vocab import GROUND_CLASSES

        self.world = world
        self.robot = robot
        self.clearance = float(clearance_height)
        blocked_ids = {i for i, inst in world.instances.items() if traversable(robot, inst.cls, inst.height) == BLOCKED}
        self.obstacles: list[Obstacle] = []
        for part in world.parts:
            if part.inst not in blocked_ids:
                continue
            inst = world.instances[part.inst]
            for poly in self._part_polygons(part):
                c = poly.mean(0)
                self.obstacles.append(Obstacle(part.inst, inst.cls, poly, c, float(np.hypot(*(poly - c).T).max())))
        self._centres = np.array([o.centre for o in self.obstacles]).reshape(-1, 2)
        self._radii = np.array([o.radius for o in self.obstacles])
        self.blocked_ground = np.array([traversable(robot, c) == BLOCKED for c in GROUND_CLASSES])

    def _part_polygons(self, part) -> list[np.ndarray]:
        out = []
        if part.faces:
            pts = np.vstack([f.pts for f in part.faces])
            if pts[:, 2].min() < self.clearance:
                out.append(convex_hull(pts[:, :2]))
        for bb in part.billboards:
            z = bb.anchor[2] + bb.outline[:, 1]
            if z.min() < self.clearance and z.max() > 0.0:
                r = float(np.abs(bb.outline[:, 0]).max())
                a = np.linspace(0, 2 * np.pi, _DISC_SIDES, endpoint=False)
                # circumscribed polygon: covers the disc
                rr = r / math.cos(math.pi / _DISC_SIDES)
                out.append(np.column_stack([bb.anchor[0] + rr * np.cos(a), bb.anchor[1] + rr * np.sin(a)]))
        return [p for p in out if len(p) >= 3]

    # ------------------------------------------------------------------ queries
    def hit(self, poly: np.ndarray) -> Hit | None:
        """The first thing a convex footprint polygon (n, 2) overlaps, or None."""
        g = self._ground_hit(poly)
        if g is not None:
            return g
        if len(self._radii):
            c = poly.mean(0)
            r = float(np.hypot(*(poly - c).T).max())
            near = np.flatnonzero(np.hypot(*(self._centres - c).T) < self._radii + r)
            for i in near:
                o = self.obstacles[i]
                if convex_overlap(poly, o.poly):
                    return Hit("object", o.cls, o.inst)
        return None

    def _ground_hit(self, poly: np.ndarray) -> Hit | None:
        from tea.data.synth.vocab import GROUND_CLASSES

        w = self.world
        lo, hi = poly.min(0), poly.max(0)
        xs = np.arange(lo[0], hi[0] + 1e-9, _GROUND_SAMPLE_M)
        ys = np.arange(lo[1], hi[1] + 1e-9, _GROUND_SAMPLE_M)
        P = np.stack(np.meshgrid(xs, ys), -1).reshape(-1, 2)
        P = np.vstack([P, poly])
        inside = np.ones(len(P), bool)
        for a, b in zip(poly, np.roll(poly, -1, 0)):  # counter-clockwise: inside is left of every edge
            inside &= _cross(b - a, P - a) >= -1e-9
        P = P[inside]
        j = np.floor((P[:, 0] - w.origin[0]) / w.cell).astype(int)
        i = np.floor((P[:, 1] - w.origin[1]) / w.cell).astype(int)
        gh, gw = w.labels.shape
        if np.any((i < 0) | (j < 0) | (i >= gh) | (j >= gw)):
            return Hit("out_of_world", "out_of_world")
        lab = w.labels[i, j]
        bad = self.blocked_ground[lab]
        if bad.any():
            return Hit("ground", GROUND_CLASSES[int(lab[np.argmax(bad)])])
        return None

    def footprint_hit(self, fp: Footprint, pose: Pose) -> Hit | None:
        return self.hit(fp.corners(pose))

    def forward_hit(self, fp: Footprint, pose: Pose, distance: float) -> Hit | None:
        """Sweep the footprint ``distance`` m straight ahead (the box lengthened forward)."""
        return self.hit(fp.corners(pose, extra_front=max(0.0, distance)))

    def rotation_hit(self, fp: Footprint, pose: Pose, dheading: float) -> Hit | None:
        """Sweep the footprint through a rotation about the pose (hulls of consecutive sampled headings)."""
        n = max(1, int(math.ceil(abs(dheading) / _ROT_STEP)))
        x, y, h = pose
        prev = fp.corners(pose)
        for k in range(1, n + 1):
            cur = fp.corners((x, y, h + dheading * k / n))
            hit = self.hit(convex_hull(np.vstack([prev, cur])))
            if hit is not None:
                return hit
            prev = cur
        return None
