"""Collision geometry (docs/closed_loop.md, "Collisions"): the robot's footprint (a box) against the world's
non-traversable objects (the GT masks' rules; parts reaching below ``clearance_height``, as convex polygons: the hull
of their faces, or a disc for a camera-facing billboard, which turns with the viewer) and ground (the class grid;
leaving it collides). Exact convex overlap (separating axes); motion is swept, so a thin fence cannot be stepped
through and a rotating body sweeps its whole arc.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated

import numpy as np

from tea.core.params import NONNEG, POS
from tea.data.synth.gt import BLOCKED, traversable
from tea.data.synth.vocab import GROUND_CLASSES

Pose = tuple[float, float, float]
_DISC_SIDES = 16
_ROT_STEP = math.radians(2.0)  # sweep sampling of rotations


@dataclass(frozen=True)
class Footprint:
    """A box around the pose (the camera position): ``front`` m ahead of it, ``back`` m behind, ``width`` wide.

    Default: a robot dog about 0.7 x 0.35 m (Unitree Go2-like) with the head camera 0.15 m behind its front."""

    front: Annotated[float, NONNEG] = 0.15
    back: Annotated[float, NONNEG] = 0.55  # front + back > 0: checked by tea.runtime.config
    width: Annotated[float, POS] = 0.35

    def corners(self, pose: Pose, extra_front: float = 0.0) -> np.ndarray:
        """(4, 2) world corners, counter-clockwise; ``extra_front`` lengthens the box forward (a swept step)."""
        x, y, h = pose
        c, s = math.cos(h), math.sin(h)
        f, b, w = self.front + extra_front, -self.back, self.width / 2
        body = np.array([[f, -w], [f, w], [b, w], [b, -w]])
        return np.column_stack([x + body[:, 0] * c - body[:, 1] * s, y + body[:, 0] * s + body[:, 1] * c])


def convex_hull(pts: np.ndarray) -> np.ndarray:
    """Counter-clockwise (y up) convex hull of (n, 2) points."""
    import cv2

    p = np.asarray(pts, np.float64)
    if len(p) <= 2:
        return p
    # float32 for OpenCV: ~4 um at 30 m from the origin, far below the 0.1 m world grid
    idx = cv2.convexHull(p.astype(np.float32), clockwise=False, returnPoints=False).ravel()
    return p[idx]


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
        """Rasterise the polygon on the ground-class grid (cells whose centre it covers) and look for a class the
        robot cannot walk on; a polygon reaching past the grid has left the world."""
        import cv2

        w = self.world
        g = (poly - np.array(w.origin)) / w.cell  # continuous cell coordinates (x = column, y = row)
        j0, i0 = np.floor(g.min(0)).astype(int)
        j1, i1 = np.floor(g.max(0)).astype(int)
        gh, gw = w.labels.shape
        if i0 < 0 or j0 < 0 or i1 >= gh or j1 >= gw:
            return Hit("out_of_world", "out_of_world")
        sub = w.labels[i0 : i1 + 1, j0 : j1 + 1]
        mask = np.zeros(sub.shape, np.uint8)
        q = np.round((g - [j0 + 0.5, i0 + 0.5]) * 16).astype(np.int32)  # cell centres at integer coordinates
        cv2.fillConvexPoly(mask, q, 1, cv2.LINE_8, 4)
        bad = self.blocked_ground[sub] & mask.astype(bool)
        if bad.any():
            return Hit("ground", GROUND_CLASSES[int(sub[bad][0])])
        return None

    def forward_hit(self, fp: Footprint, pose: Pose, distance: float) -> Hit | None:
        """Sweep the footprint ``distance`` m straight ahead (the box lengthened forward)."""
        return self.hit(fp.corners(pose, extra_front=max(0.0, distance)))

    def rotation_hit(self, fp: Footprint, pose: Pose, dheading: float) -> Hit | None:
        """Sweep the footprint through a rotation about the pose: the convex hull of the footprints sampled every
        2 degrees (for one 0.2 s step of at most ~10 degrees, the hull exceeds the swept area by a sliver)."""
        n = max(1, int(math.ceil(abs(dheading) / _ROT_STEP)))
        x, y, h = pose
        pts = np.vstack([fp.corners((x, y, h + dheading * k / n)) for k in range(n + 1)])
        return self.hit(convex_hull(pts))
